//! Controller configuration: gains, period, geometry and limits, all SI, with a
//! `validate()` that names every bad value.

use nalgebra::Vector3;

use crate::estimator::EstimatorConfig;
use crate::incision::IncisionConfig;
use crate::path::PathShape;

/// Which control laws the controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// The paper's laws with the errata fixed and nothing added: `τ = τ1 + P τ2`, the
    /// insertion twist of eq. 18–19 from Algorithm 2's tip velocity, held for a period.
    Paper,
    /// Ours (default). The approach is the paper's; in insertion the controller computes
    /// the pose it wants one period ahead — tip on the path at `s + α·Ts` (following the
    /// polyline through its vertices) plus the offset shrunk by `1 + β·Ts`, tool axis
    /// exactly through R — and commands the twist whose exponential is that increment.
    /// What holding a velocity for a period leaves (RCM drift of second order, overshoot
    /// at vertices) is gone; what remains is f32 round-off.
    #[default]
    Precise,
}

/// The field a [`ConfigError`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    /// [`Config::lambda_per_s`].
    Lambda,
    /// [`Config::gamma`].
    Gamma,
    /// [`Config::beta_per_s`].
    Beta,
    /// [`Config::v_tissue_m_s`].
    VTissue,
    /// [`Config::period_s`].
    Period,
    /// [`Config::tool_length_m`].
    ToolLength,
    /// [`Config::incision_point_world_m`].
    IncisionPoint,
    /// [`Config::phase_switch_tolerance_m`].
    PhaseSwitchTolerance,
    /// [`Config::max_linear_speed_m_s`].
    MaxLinearSpeed,
    /// [`Config::max_angular_speed_rad_s`].
    MaxAngularSpeed,
    /// [`Config::min_lever_arm_m`].
    MinLeverArm,
    /// [`EstimatorConfig::gain`].
    EstimatorGain,
    /// [`EstimatorConfig::gate_position_m`].
    EstimatorGatePosition,
    /// [`EstimatorConfig::gate_rotation_rad`].
    EstimatorGateRotation,
    /// [`EstimatorConfig::max_prediction_s`].
    EstimatorMaxPrediction,
    /// [`EstimatorConfig::robot_latency_s`].
    EstimatorRobotLatency,
    /// [`EstimatorConfig::robot_lag_s`].
    EstimatorRobotLag,
    /// [`IncisionConfig::observation_noise_m`].
    IncisionNoise,
    /// [`IncisionConfig::jerk_rms_m_s3`].
    IncisionJerk,
    /// [`IncisionConfig::max_prediction_s`].
    IncisionMaxPrediction,
    /// [`Config::retract_speed_m_s`].
    RetractSpeed,
    /// [`Config::retract_clearance_m`].
    RetractClearance,
    /// [`Config::resume_tolerance_m`].
    ResumeTolerance,
}

/// Why a configuration was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ConfigError {
    /// The value is NaN or infinite.
    NonFinite {
        /// Which field.
        field: Field,
    },
    /// The value must be strictly positive.
    NotPositive {
        /// Which field.
        field: Field,
    },
    /// The value must not be negative.
    Negative {
        /// Which field.
        field: Field,
    },
    /// β must lie in (−2/Ts, 0): outside, the sampled path-distance loop diverges
    /// (erratum 10).
    BetaOutOfRange {
        /// The β given, 1/s.
        beta_per_s: f32,
        /// The bound −2/Ts, 1/s.
        min_per_s: f32,
    },
    /// A rate times the period must stay below 2 or the sampled loop diverges:
    /// `λ·Ts < 2` and `λγ·Ts < 2`.
    GainTooLarge {
        /// Which field.
        field: Field,
        /// The largest value accepted for this period.
        max: f32,
    },
    /// The tolerance must be below the tool length.
    ToleranceTooLarge {
        /// Which field.
        field: Field,
    },
    /// The estimator gain must lie in (0, 1].
    GainOutOfRange {
        /// Which field.
        field: Field,
    },
    /// The estimator must be allowed to predict for at least one period.
    ShorterThanPeriod {
        /// Which field.
        field: Field,
    },
    /// Outside the physically meaningful range [`Field::range`] (which also keeps
    /// subnormal and absurdly large values out: a 3e38 m/s speed limit is no limit).
    OutOfRange {
        /// Which field.
        field: Field,
        /// The smallest value accepted.
        min: f32,
        /// The largest value accepted.
        max: f32,
    },
}

impl Field {
    /// The range a value of this field must lie in, inclusive, SI units. For the
    /// incision point, the range of each coordinate.
    ///
    /// | field | range |
    /// |---|---|
    /// | λ, 1/s | [1e-3, 100] (and λ·Ts < 2) |
    /// | γ | [1e-3, 100] (and λγ·Ts < 2) |
    /// | β, 1/s | [−1e4, −1e-3] (and > −2/Ts) |
    /// | v_tissue, m/s | [1e-6, 0.1] |
    /// | Ts, s | [1e-4, 1] |
    /// | tool length, m | [1e-3, 2] |
    /// | incision point, each coordinate, m | [−10, 10] |
    /// | phase switch tolerance, m | [1e-7, 0.01] (and below the tool length) |
    /// | max linear speed, m/s | [1e-6, 1] |
    /// | max angular speed, rad/s | [1e-6, 10] |
    /// | min lever arm, m | [0, 0.05] (and below the tool length) |
    /// | estimator gain | (0, 1] |
    /// | estimator position gate, m | [1e-6, 0.1] |
    /// | estimator rotation gate, rad | [1e-6, 1] |
    /// | estimator prediction limit, s | [Ts, 10] |
    /// | estimator robot latency, s | [0, 1] |
    /// | estimator robot lag time constant, s | [0, 1] |
    /// | incision observation noise, m | [1e-7, 0.01] |
    /// | incision jerk RMS, m/s³ | [1e-6, 100] |
    /// | incision prediction limit, s | [Ts, 10] |
    /// | retraction speed, m/s | [1e-6, 0.1] |
    /// | retraction clearance, m | [0, 0.1] (and below the tool length) |
    /// | resume tolerance, m | [1e-6, 0.01] |
    #[must_use]
    pub fn range(self) -> (f32, f32) {
        match self {
            Self::Lambda | Self::Gamma => (1e-3, 100.0),
            Self::Beta => (-1e4, -1e-3),
            Self::VTissue => (1e-6, 0.1),
            Self::Period => (1e-4, 1.0),
            Self::ToolLength => (1e-3, 2.0),
            Self::IncisionPoint => (-10.0, 10.0),
            Self::PhaseSwitchTolerance => (1e-7, 0.01),
            Self::MaxLinearSpeed => (1e-6, 1.0),
            Self::MaxAngularSpeed => (1e-6, 10.0),
            Self::MinLeverArm => (0.0, 0.05),
            Self::EstimatorGain => (f32::MIN_POSITIVE, 1.0),
            Self::EstimatorGatePosition => (1e-6, 0.1),
            Self::EstimatorGateRotation => (1e-6, 1.0),
            Self::EstimatorMaxPrediction => (1e-4, 10.0),
            Self::EstimatorRobotLatency | Self::EstimatorRobotLag => (0.0, 1.0),
            Self::IncisionNoise => (1e-7, 0.01),
            Self::IncisionJerk => (1e-6, 100.0),
            Self::IncisionMaxPrediction => (1e-4, 10.0),
            Self::RetractSpeed => (1e-6, 0.1),
            Self::RetractClearance => (0.0, 0.1),
            Self::ResumeTolerance => (1e-6, 0.01),
        }
    }

    /// `Err(OutOfRange)` unless `value` lies in [`Field::range`].
    #[inline] // compiled with the checks that call it (`Config::checked`)
    fn check_range(self, value: f32) -> Result<(), ConfigError> {
        let (min, max) = self.range();
        if value >= min && value <= max { Ok(()) } else { Err(ConfigError::OutOfRange { field: self, min, max }) }
    }

    /// The field's name in [`Config`].
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Lambda => "lambda_per_s",
            Self::Gamma => "gamma",
            Self::Beta => "beta_per_s",
            Self::VTissue => "v_tissue_m_s",
            Self::Period => "period_s",
            Self::ToolLength => "tool_length_m",
            Self::IncisionPoint => "incision_point_world_m",
            Self::PhaseSwitchTolerance => "phase_switch_tolerance_m",
            Self::MaxLinearSpeed => "max_linear_speed_m_s",
            Self::MaxAngularSpeed => "max_angular_speed_rad_s",
            Self::MinLeverArm => "min_lever_arm_m",
            Self::EstimatorGain => "estimator.gain",
            Self::EstimatorGatePosition => "estimator.gate_position_m",
            Self::EstimatorGateRotation => "estimator.gate_rotation_rad",
            Self::EstimatorMaxPrediction => "estimator.max_prediction_s",
            Self::EstimatorRobotLatency => "estimator.robot_latency_s",
            Self::EstimatorRobotLag => "estimator.robot_lag_s",
            Self::IncisionNoise => "incision.observation_noise_m",
            Self::IncisionJerk => "incision.jerk_rms_m_s3",
            Self::IncisionMaxPrediction => "incision.max_prediction_s",
            Self::RetractSpeed => "retract_speed_m_s",
            Self::RetractClearance => "retract_clearance_m",
            Self::ResumeTolerance => "resume_tolerance_m",
        }
    }
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite { field } => write!(f, "{} is NaN or infinite", field.name()),
            Self::NotPositive { field } => write!(f, "{} must be > 0", field.name()),
            Self::Negative { field } => write!(f, "{} must be >= 0", field.name()),
            Self::BetaOutOfRange { beta_per_s, min_per_s } => {
                write!(f, "beta_per_s = {beta_per_s} must lie in ({min_per_s}, 0) (-2/Ts < beta < 0)")
            }
            Self::GainTooLarge { field, max } => {
                write!(f, "{} must be below {max} for this period", field.name())
            }
            Self::ToleranceTooLarge { field } => {
                write!(f, "{} must be below tool_length_m", field.name())
            }
            Self::GainOutOfRange { field } => write!(f, "{} must lie in (0, 1]", field.name()),
            Self::ShorterThanPeriod { field } => write!(f, "{} must be at least period_s", field.name()),
            Self::OutOfRange { field, min, max } => write!(f, "{} must lie in [{min}, {max}]", field.name()),
        }
    }
}

/// Controller configuration. Units in every name; world frame = robot base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    /// Control laws.
    pub method: Method,
    /// λ, alignment gain, 1/s (paper: 0.3).
    pub lambda_per_s: f32,
    /// γ, approach gain, dimensionless; the approach rate is λγ (paper: 0.3).
    pub gamma: f32,
    /// β, path-distance gain, 1/s, in (−2/Ts, 0) (paper: −10).
    pub beta_per_s: f32,
    /// Tip speed along the tissue, m/s (paper: 0.001).
    pub v_tissue_m_s: f32,
    /// Control period Ts, s (paper: 0.1).
    pub period_s: f32,
    /// Tool length from E to the tip T along +y of E, m.
    pub tool_length_m: f32,
    /// Incision point R, world frame, m.
    pub incision_point_world_m: Vector3<f32>,
    /// Approach ends when ‖TR‖ is below this; insertion ends within this of the path's
    /// end, m (paper: 1e-4).
    pub phase_switch_tolerance_m: f32,
    /// Commanded ‖v_ee‖ is scaled down to this, m/s.
    pub max_linear_speed_m_s: f32,
    /// Commanded ‖ω_ee‖ is scaled down to this, rad/s.
    pub max_angular_speed_rad_s: f32,
    /// While ‖TR‖ is below this the tool is not rotated (erratum 9), m.
    pub min_lever_arm_m: f32,
    /// The pose estimator ([`crate::estimator`]); `None` (default) uses each measured
    /// pose as it is, which is right for an exact pose and wrong for a noisy tracker.
    pub estimator: Option<EstimatorConfig>,
    /// How the precise method joins the path's points: a smooth curve through them
    /// (default) or straight segments. The paper's method always follows the polyline
    /// (Algorithm 2 as written), so its figures stay comparable with the paper's.
    pub path_shape: PathShape,
    /// A moving incision point ([`crate::incision`]): R is observed with each pose and
    /// [`Config::incision_point_world_m`] is only its nominal place. `None` (default):
    /// R is fixed at [`Config::incision_point_world_m`].
    pub incision: Option<IncisionConfig>,
    /// Retraction ([`crate::Controller::retract`]): the tip's speed back along the
    /// path, and E's along the tool axis after it, m/s.
    pub retract_speed_m_s: f32,
    /// Retraction ends with the tip this far outside R along the tool axis, m.
    pub retract_clearance_m: f32,
    /// A paused insertion resumes only with the tip within this of the path and the
    /// tool axis within this of R, m ([`crate::Controller::hold_still`]).
    pub resume_tolerance_m: f32,
}

impl Default for Config {
    /// [`Config::DEFAULT`].
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl Config {
    /// The paper's scenario (Section 3.2): λ = γ = 0.3, β = −10 s⁻¹, 1 mm/s, Ts = 0.1 s,
    /// a 0.2 m tool, R = (0.45, 0.05, 0.10) m, the precise method.
    pub const DEFAULT: Self = Self {
        method: Method::Precise,
        lambda_per_s: 0.3,
        gamma: 0.3,
        beta_per_s: -10.0,
        v_tissue_m_s: 0.001,
        period_s: 0.1,
        tool_length_m: 0.2,
        incision_point_world_m: Vector3::new(0.45, 0.05, 0.10),
        phase_switch_tolerance_m: 1e-4,
        max_linear_speed_m_s: 0.1,
        max_angular_speed_rad_s: 1.0,
        min_lever_arm_m: 1e-4,
        estimator: None,
        path_shape: PathShape::Smooth,
        incision: None,
        retract_speed_m_s: 0.002,
        retract_clearance_m: 0.005,
        resume_tolerance_m: 5e-4,
    };
}

impl Config {
    /// Checks every field.
    ///
    /// # Errors
    /// The first [`ConfigError`] found, in field order.
    #[inline] // compiled where it is called: see `checked`
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.checked::<true>()
    }

    /// [`Config::validate`]. Run once per configuration, so compiled for size in the
    /// firmware: generic (in nothing), it is compiled in the crate that instantiates it
    /// (the caller of the `#[inline]` [`Config::validate`]) at that crate's optimisation
    /// level, and not inlined, so that there is one copy for all its callers.
    #[inline(never)]
    fn checked<const AT_CALLER: bool>(&self) -> Result<(), ConfigError> {
        let scalars = [
            (Field::Lambda, self.lambda_per_s),
            (Field::Gamma, self.gamma),
            (Field::Beta, self.beta_per_s),
            (Field::VTissue, self.v_tissue_m_s),
            (Field::Period, self.period_s),
            (Field::ToolLength, self.tool_length_m),
            (Field::PhaseSwitchTolerance, self.phase_switch_tolerance_m),
            (Field::MaxLinearSpeed, self.max_linear_speed_m_s),
            (Field::MaxAngularSpeed, self.max_angular_speed_rad_s),
            (Field::MinLeverArm, self.min_lever_arm_m),
            (Field::RetractSpeed, self.retract_speed_m_s),
            (Field::RetractClearance, self.retract_clearance_m),
            (Field::ResumeTolerance, self.resume_tolerance_m),
        ];
        for &(field, value) in &scalars {
            if !value.is_finite() {
                return Err(ConfigError::NonFinite { field });
            }
        }
        let r = &self.incision_point_world_m;
        let incision_point = [r.x, r.y, r.z];
        if !incision_point.iter().all(|c| c.is_finite()) {
            return Err(ConfigError::NonFinite { field: Field::IncisionPoint });
        }
        for &(field, value) in &scalars {
            match field {
                Field::Beta => {}
                Field::MinLeverArm | Field::RetractClearance if value < 0.0 => {
                    return Err(ConfigError::Negative { field });
                }
                Field::MinLeverArm | Field::RetractClearance => {}
                _ if value <= 0.0 => return Err(ConfigError::NotPositive { field }),
                _ => {}
            }
        }
        // Each field's own range first (β's after its bound by the period, which says
        // more), then the bounds that tie the gains to the period.
        for (field, value) in scalars.iter().filter(|(f, _)| *f != Field::Beta) {
            field.check_range(*value)?;
        }
        for &c in &incision_point {
            Field::IncisionPoint.check_range(c)?;
        }
        let limit = 2.0 / self.period_s;
        if !(self.beta_per_s < 0.0 && self.beta_per_s > -limit) {
            return Err(ConfigError::BetaOutOfRange { beta_per_s: self.beta_per_s, min_per_s: -limit });
        }
        Field::Beta.check_range(self.beta_per_s)?;
        if self.lambda_per_s >= limit {
            return Err(ConfigError::GainTooLarge { field: Field::Lambda, max: limit });
        }
        if self.lambda_per_s * self.gamma >= limit {
            return Err(ConfigError::GainTooLarge { field: Field::Gamma, max: limit / self.lambda_per_s });
        }
        for field in [Field::PhaseSwitchTolerance, Field::MinLeverArm, Field::RetractClearance] {
            let value = match field {
                Field::MinLeverArm => self.min_lever_arm_m,
                Field::RetractClearance => self.retract_clearance_m,
                _ => self.phase_switch_tolerance_m,
            };
            if value >= self.tool_length_m {
                return Err(ConfigError::ToleranceTooLarge { field });
            }
        }
        if let Some(e) = &self.estimator {
            e.validate(self.period_s)?;
        }
        if let Some(i) = &self.incision {
            i.validate(self.period_s)?;
        }
        Ok(())
    }
}

impl IncisionConfig {
    /// Checks every field against the control period `period_s`.
    ///
    /// # Errors
    /// The first [`ConfigError`] found, in field order.
    #[inline] // compiled where it is called, as [`Config::validate`]
    pub fn validate(&self, period_s: f32) -> Result<(), ConfigError> {
        self.checked::<true>(period_s)
    }

    /// [`IncisionConfig::validate`], compiled where it is called, as [`Config::validate`].
    fn checked<const AT_CALLER: bool>(&self, period_s: f32) -> Result<(), ConfigError> {
        let fields = [
            (Field::IncisionNoise, self.observation_noise_m),
            (Field::IncisionJerk, self.jerk_rms_m_s3),
            (Field::IncisionMaxPrediction, self.max_prediction_s),
        ];
        for &(field, value) in &fields {
            if !value.is_finite() {
                return Err(ConfigError::NonFinite { field });
            }
            if !(value > 0.0) {
                return Err(ConfigError::NotPositive { field });
            }
        }
        if self.max_prediction_s < period_s {
            return Err(ConfigError::ShorterThanPeriod { field: Field::IncisionMaxPrediction });
        }
        for &(field, value) in &fields {
            field.check_range(value)?;
        }
        Ok(())
    }
}

impl EstimatorConfig {
    /// Checks every field against the control period `period_s`.
    ///
    /// # Errors
    /// The first [`ConfigError`] found, in field order.
    #[inline] // compiled where it is called, as [`Config::validate`]
    pub fn validate(&self, period_s: f32) -> Result<(), ConfigError> {
        self.checked::<true>(period_s)
    }

    /// [`EstimatorConfig::validate`], compiled where it is called, as [`Config::validate`].
    fn checked<const AT_CALLER: bool>(&self, period_s: f32) -> Result<(), ConfigError> {
        let fields = [
            (Field::EstimatorGain, self.gain),
            (Field::EstimatorGatePosition, self.gate_position_m),
            (Field::EstimatorGateRotation, self.gate_rotation_rad),
            (Field::EstimatorMaxPrediction, self.max_prediction_s),
            (Field::EstimatorRobotLatency, self.robot_latency_s),
            (Field::EstimatorRobotLag, self.robot_lag_s),
        ];
        for &(field, value) in &fields {
            if !value.is_finite() {
                return Err(ConfigError::NonFinite { field });
            }
        }
        if !(self.gain > 0.0 && self.gain <= 1.0) {
            return Err(ConfigError::GainOutOfRange { field: Field::EstimatorGain });
        }
        for (field, value) in fields.iter().skip(1) {
            let robot = matches!(field, Field::EstimatorRobotLatency | Field::EstimatorRobotLag);
            if robot && *value < 0.0 {
                return Err(ConfigError::Negative { field: *field });
            }
            if !robot && !(*value > 0.0) {
                return Err(ConfigError::NotPositive { field: *field });
            }
        }
        if self.max_prediction_s < period_s {
            return Err(ConfigError::ShorterThanPeriod { field: Field::EstimatorMaxPrediction });
        }
        for (field, value) in fields.iter().skip(1) {
            field.check_range(*value)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(f: impl FnOnce(&mut Config)) -> Result<(), ConfigError> {
        let mut c = Config::default();
        f(&mut c);
        c.validate()
    }

    #[test]
    fn default_is_valid() {
        assert_eq!(Config::default().validate(), Ok(()));
    }

    #[test]
    fn every_error() {
        use ConfigError as E;
        use Field as F;
        assert_eq!(with(|c| c.lambda_per_s = f32::NAN), Err(E::NonFinite { field: F::Lambda }));
        assert_eq!(with(|c| c.gamma = f32::INFINITY), Err(E::NonFinite { field: F::Gamma }));
        assert_eq!(with(|c| c.beta_per_s = f32::NEG_INFINITY), Err(E::NonFinite { field: F::Beta }));
        assert_eq!(with(|c| c.v_tissue_m_s = f32::NAN), Err(E::NonFinite { field: F::VTissue }));
        assert_eq!(with(|c| c.period_s = f32::NAN), Err(E::NonFinite { field: F::Period }));
        assert_eq!(with(|c| c.tool_length_m = f32::NAN), Err(E::NonFinite { field: F::ToolLength }));
        assert_eq!(with(|c| c.incision_point_world_m.y = f32::NAN), Err(E::NonFinite { field: F::IncisionPoint }));
        assert_eq!(
            with(|c| c.phase_switch_tolerance_m = f32::NAN),
            Err(E::NonFinite { field: F::PhaseSwitchTolerance })
        );
        assert_eq!(with(|c| c.max_linear_speed_m_s = f32::NAN), Err(E::NonFinite { field: F::MaxLinearSpeed }));
        assert_eq!(with(|c| c.max_angular_speed_rad_s = f32::NAN), Err(E::NonFinite { field: F::MaxAngularSpeed }));
        assert_eq!(with(|c| c.min_lever_arm_m = f32::NAN), Err(E::NonFinite { field: F::MinLeverArm }));

        assert_eq!(with(|c| c.lambda_per_s = 0.0), Err(E::NotPositive { field: F::Lambda }));
        assert_eq!(with(|c| c.gamma = -0.3), Err(E::NotPositive { field: F::Gamma }));
        assert_eq!(with(|c| c.v_tissue_m_s = 0.0), Err(E::NotPositive { field: F::VTissue }));
        assert_eq!(with(|c| c.period_s = 0.0), Err(E::NotPositive { field: F::Period }));
        assert_eq!(with(|c| c.tool_length_m = -0.2), Err(E::NotPositive { field: F::ToolLength }));
        assert_eq!(with(|c| c.phase_switch_tolerance_m = 0.0), Err(E::NotPositive { field: F::PhaseSwitchTolerance }));
        assert_eq!(with(|c| c.max_linear_speed_m_s = 0.0), Err(E::NotPositive { field: F::MaxLinearSpeed }));
        assert_eq!(with(|c| c.max_angular_speed_rad_s = -1.0), Err(E::NotPositive { field: F::MaxAngularSpeed }));
        assert_eq!(with(|c| c.min_lever_arm_m = -1e-6), Err(E::Negative { field: F::MinLeverArm }));
        assert_eq!(with(|c| c.min_lever_arm_m = 0.0), Ok(()));

        // Erratum 10: β in (−2/Ts, 0).
        assert_eq!(with(|c| c.beta_per_s = 0.0), Err(E::BetaOutOfRange { beta_per_s: 0.0, min_per_s: -20.0 }));
        assert_eq!(with(|c| c.beta_per_s = 1.0), Err(E::BetaOutOfRange { beta_per_s: 1.0, min_per_s: -20.0 }));
        assert_eq!(with(|c| c.beta_per_s = -21.0), Err(E::BetaOutOfRange { beta_per_s: -21.0, min_per_s: -20.0 }));
        assert_eq!(with(|c| c.beta_per_s = -19.9), Ok(()));

        assert_eq!(with(|c| c.lambda_per_s = 20.0), Err(E::GainTooLarge { field: F::Lambda, max: 20.0 }));
        assert_eq!(
            with(|c| {
                c.lambda_per_s = 10.0;
                c.gamma = 2.0
            }),
            Err(E::GainTooLarge { field: F::Gamma, max: 2.0 })
        );
        assert_eq!(
            with(|c| {
                c.tool_length_m = 0.005;
                c.phase_switch_tolerance_m = 0.006
            }),
            Err(E::ToleranceTooLarge { field: F::PhaseSwitchTolerance })
        );
        assert_eq!(
            with(|c| {
                c.tool_length_m = 0.01;
                c.min_lever_arm_m = 0.02
            }),
            Err(E::ToleranceTooLarge { field: F::MinLeverArm })
        );
        // Physical ranges: no 3e38 limits, no subnormals.
        let range = |field: F| {
            let (min, max) = field.range();
            Err(E::OutOfRange { field, min, max })
        };
        assert_eq!(with(|c| c.max_linear_speed_m_s = 3e38), range(F::MaxLinearSpeed));
        assert_eq!(with(|c| c.max_angular_speed_rad_s = 1e-40), range(F::MaxAngularSpeed));
        assert_eq!(with(|c| c.phase_switch_tolerance_m = 0.5), range(F::PhaseSwitchTolerance));
        assert_eq!(with(|c| c.period_s = 2.0), range(F::Period));
        assert_eq!(with(|c| c.beta_per_s = -1e-4), range(F::Beta));
        assert_eq!(with(|c| c.incision_point_world_m.z = -11.0), range(F::IncisionPoint));
    }

    #[test]
    fn every_estimator_error() {
        use ConfigError as E;
        use Field as F;
        let est = |f: fn(&mut EstimatorConfig)| {
            with(|c| {
                let mut e = EstimatorConfig::OPTICAL_TRACKER;
                f(&mut e);
                c.estimator = Some(e);
            })
        };
        assert_eq!(est(|_| {}), Ok(()));
        assert_eq!(est(|e| e.gain = 1.0), Ok(()));
        assert_eq!(est(|e| e.gain = f32::NAN), Err(E::NonFinite { field: F::EstimatorGain }));
        assert_eq!(est(|e| e.gain = 0.0), Err(E::GainOutOfRange { field: F::EstimatorGain }));
        assert_eq!(est(|e| e.gain = 1.5), Err(E::GainOutOfRange { field: F::EstimatorGain }));
        assert_eq!(est(|e| e.gate_position_m = 0.0), Err(E::NotPositive { field: F::EstimatorGatePosition }));
        assert_eq!(est(|e| e.gate_rotation_rad = f32::INFINITY), Err(E::NonFinite { field: F::EstimatorGateRotation }));
        assert_eq!(est(|e| e.max_prediction_s = 0.05), Err(E::ShorterThanPeriod { field: F::EstimatorMaxPrediction }));
        assert_eq!(format!("{}", est(|e| e.gain = 0.0).unwrap_err()), "estimator.gain must lie in (0, 1]");
    }
}
