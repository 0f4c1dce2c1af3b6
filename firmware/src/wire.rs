//! Mapping between the wire messages and the controller's types: checks once, at the
//! boundary, and names what is wrong in a `Nack` a user can act on.

use controller_core::{
    Config, ConfigError, ControllerError, EstimatorConfig, Field, IncisionConfig, IncisionObservation, Method,
    PathError, PathShape, Phase,
};
use nalgebra::Vector3;
use protocol::{ConfigField, ConfigProblem, Configure, EstimatorMsg, Mode, NackReason, PathProblem};

/// The range of `rcm_fault_limit_m`, m: 1 µm to 10 mm (past that it is no limit).
pub const RCM_FAULT_LIMIT_M: (f32, f32) = (1e-6, 0.01);
/// The range of `pose_timeout_us` and `link_timeout_us`, µs: 1 ms to 10 s.
pub const TIMEOUT_US: (u32, u32) = (1_000, 10_000_000);

/// The supervisor's own limits, from `Configure`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supervision {
    /// `failsafe.rcm_error_limit` above this measured RCM error with the tip inside, m.
    pub rcm_fault_limit_m: f32,
    /// Pose older than this: Hold, µs.
    pub pose_timeout_us: u32,
    /// Silent link while running: Hold, then `failsafe.link_silent` after `failsafe.link_escalate_after_us` more, µs.
    pub link_timeout_us: u32,
    /// Lockstep or free-running.
    pub mode: Mode,
    /// Telemetry every this many steps (0: never).
    pub telemetry_every: u16,
    /// The failsafe ladder: an action per trigger.
    pub failsafe: protocol::Failsafe,
}

impl Default for Supervision {
    /// RCM fault at 1 mm, lockstep, telemetry every step, pose and link timeouts of 1 s.
    fn default() -> Self {
        Self {
            rcm_fault_limit_m: 1e-3,
            pose_timeout_us: 1_000_000,
            link_timeout_us: 1_000_000,
            mode: Mode::Lockstep,
            telemetry_every: 1,
            failsafe: protocol::Failsafe::DEFAULT,
        }
    }
}

fn field(f: Field) -> ConfigField {
    match f {
        Field::Lambda => ConfigField::Lambda,
        Field::Gamma => ConfigField::Gamma,
        Field::Beta => ConfigField::Beta,
        Field::VTissue => ConfigField::VTissue,
        Field::Period => ConfigField::Period,
        Field::ToolLength => ConfigField::ToolLength,
        Field::IncisionPoint => ConfigField::IncisionPoint,
        Field::PhaseSwitchTolerance => ConfigField::PhaseSwitchTolerance,
        Field::MaxLinearSpeed => ConfigField::MaxLinearSpeed,
        Field::MaxAngularSpeed => ConfigField::MaxAngularSpeed,
        Field::MinLeverArm => ConfigField::MinLeverArm,
        Field::EstimatorGain => ConfigField::EstimatorGain,
        Field::EstimatorGatePosition => ConfigField::EstimatorGatePosition,
        Field::EstimatorGateRotation => ConfigField::EstimatorGateRotation,
        Field::EstimatorMaxPrediction => ConfigField::EstimatorMaxPrediction,
        Field::EstimatorRobotLatency => ConfigField::EstimatorRobotLatency,
        Field::EstimatorRobotLag => ConfigField::EstimatorRobotLag,
        Field::IncisionNoise => ConfigField::IncisionNoise,
        Field::IncisionJerk => ConfigField::IncisionJerk,
        Field::IncisionMaxPrediction => ConfigField::IncisionMaxPrediction,
        Field::RetractSpeed => ConfigField::RetractSpeed,
        Field::RetractClearance => ConfigField::RetractClearance,
        Field::ResumeTolerance => ConfigField::ResumeTolerance,
    }
}

/// The `Nack` reason for a configuration error.
#[must_use]
pub fn config_error(e: ConfigError) -> NackReason {
    let (f, problem) = match e {
        ConfigError::NonFinite { field } => (field, ConfigProblem::NonFinite),
        ConfigError::NotPositive { field } => (field, ConfigProblem::NotPositive),
        ConfigError::Negative { field } => (field, ConfigProblem::Negative),
        ConfigError::BetaOutOfRange { .. } => (Field::Beta, ConfigProblem::OutOfRange),
        ConfigError::GainTooLarge { field, .. } => (field, ConfigProblem::OutOfRange),
        ConfigError::ToleranceTooLarge { field } => (field, ConfigProblem::TooLarge),
        ConfigError::GainOutOfRange { field }
        | ConfigError::ShorterThanPeriod { field }
        | ConfigError::OutOfRange { field, .. } => (field, ConfigProblem::OutOfRange),
    };
    NackReason::InvalidConfig { field: field(f), problem }
}

/// The `Nack` reason for a controller refusal.
#[must_use]
pub fn controller_error(e: ControllerError, points: usize) -> NackReason {
    match e {
        ControllerError::Config(c) => config_error(c),
        ControllerError::Path(p) => path_error(p),
        ControllerError::StepTooLongForPath { .. } => NackReason::InvalidPath {
            index: u16::try_from(points).unwrap_or(u16::MAX),
            problem: PathProblem::TooDenseForSpeed,
        },
    }
}

/// The `Nack` reason for a path error.
#[must_use]
pub fn path_error(e: PathError) -> NackReason {
    let (index, problem) = match e {
        PathError::TooFewPoints { len } => (len, PathProblem::TooFewPoints),
        PathError::CapacityExceeded { len, .. } => (len, PathProblem::TooManyPoints),
        PathError::NonFinitePoint { index } => (index, PathProblem::NonFinitePoint),
        PathError::PointOutOfRange { index } => (index, PathProblem::PointOutOfRange),
        PathError::ZeroLengthSegment { index } => (index, PathProblem::ZeroLengthSegment),
    };
    NackReason::InvalidPath { index: u16::try_from(index).unwrap_or(u16::MAX), problem }
}

/// Checks a `Configure` and splits it into the controller's [`Config`] and the
/// supervisor's limits.
///
/// # Errors
/// The `Nack` reason naming the first bad field.
#[inline(never)] // inlined into `App::on_configure`, 76 B more there (copies of the `Config`)
pub fn configure(c: &Configure) -> Result<(Config, Supervision), NackReason> {
    let config = Config {
        method: match c.method {
            protocol::Method::Paper => Method::Paper,
            protocol::Method::Precise => Method::Precise,
        },
        lambda_per_s: c.lambda_per_s,
        gamma: c.gamma,
        beta_per_s: c.beta_per_s,
        v_tissue_m_s: c.v_tissue_m_s,
        period_s: c.period_s,
        tool_length_m: c.tool_length_m,
        incision_point_world_m: Vector3::from(c.incision_point_world_m),
        phase_switch_tolerance_m: c.phase_switch_tolerance_m,
        max_linear_speed_m_s: c.max_linear_speed_m_s,
        max_angular_speed_rad_s: c.max_angular_speed_rad_s,
        min_lever_arm_m: c.min_lever_arm_m,
        estimator: c.estimator.map(|e| estimator_config(&e)),
        path_shape: match c.path_shape {
            protocol::PathShape::Polyline => PathShape::Polyline,
            protocol::PathShape::Smooth => PathShape::Smooth,
        },
        incision: c.incision.map(|i| IncisionConfig {
            observation_noise_m: i.observation_noise_m,
            jerk_rms_m_s3: i.jerk_rms_m_s3,
            max_prediction_s: i.max_prediction_s,
            predict: i.predict,
        }),
        retract_speed_m_s: c.retract_speed_m_s,
        retract_clearance_m: c.retract_clearance_m,
        resume_tolerance_m: c.resume_tolerance_m,
    };
    config.validate().map_err(config_error)?;
    let bad = |field, problem| NackReason::InvalidConfig { field, problem };
    if !c.rcm_fault_limit_m.is_finite() {
        return Err(bad(ConfigField::RcmFaultLimit, ConfigProblem::NonFinite));
    }
    if !(c.rcm_fault_limit_m > 0.0) {
        return Err(bad(ConfigField::RcmFaultLimit, ConfigProblem::NotPositive));
    }
    if !(RCM_FAULT_LIMIT_M.0..=RCM_FAULT_LIMIT_M.1).contains(&c.rcm_fault_limit_m) {
        return Err(bad(ConfigField::RcmFaultLimit, ConfigProblem::OutOfRange));
    }
    for (field, value) in [(ConfigField::PoseTimeout, c.pose_timeout_us), (ConfigField::LinkTimeout, c.link_timeout_us)]
    {
        if value == 0 {
            return Err(bad(field, ConfigProblem::NotPositive));
        }
        if !(TIMEOUT_US.0..=TIMEOUT_US.1).contains(&value) {
            return Err(bad(field, ConfigProblem::OutOfRange));
        }
    }
    let f = &c.failsafe;
    if !(TIMEOUT_US.0..=TIMEOUT_US.1).contains(&f.tracking_lost_after_us) {
        return Err(bad(ConfigField::FailsafeTrackingLostAfter, ConfigProblem::OutOfRange));
    }
    if f.link_escalate_after_us > TIMEOUT_US.1 {
        return Err(bad(ConfigField::FailsafeLinkEscalateAfter, ConfigProblem::OutOfRange));
    }
    let supervision = Supervision {
        rcm_fault_limit_m: c.rcm_fault_limit_m,
        pose_timeout_us: c.pose_timeout_us,
        link_timeout_us: c.link_timeout_us,
        mode: c.mode,
        telemetry_every: c.telemetry_every,
        failsafe: c.failsafe,
    };
    Ok((config, supervision))
}

/// The `Configure` message a host sends for a controller configuration and supervisor
/// limits: the inverse of [`configure`].
#[must_use]
pub fn configure_message(c: &Config, s: &Supervision) -> Configure {
    Configure {
        method: match c.method {
            controller_core::Method::Paper => protocol::Method::Paper,
            controller_core::Method::Precise => protocol::Method::Precise,
        },
        lambda_per_s: c.lambda_per_s,
        gamma: c.gamma,
        beta_per_s: c.beta_per_s,
        v_tissue_m_s: c.v_tissue_m_s,
        period_s: c.period_s,
        tool_length_m: c.tool_length_m,
        incision_point_world_m: c.incision_point_world_m.into(),
        phase_switch_tolerance_m: c.phase_switch_tolerance_m,
        max_linear_speed_m_s: c.max_linear_speed_m_s,
        max_angular_speed_rad_s: c.max_angular_speed_rad_s,
        min_lever_arm_m: c.min_lever_arm_m,
        rcm_fault_limit_m: s.rcm_fault_limit_m,
        pose_timeout_us: s.pose_timeout_us,
        link_timeout_us: s.link_timeout_us,
        mode: s.mode,
        telemetry_every: s.telemetry_every,
        estimator: c.estimator.map(|e| estimator_msg(&e)),
        path_shape: match c.path_shape {
            PathShape::Polyline => protocol::PathShape::Polyline,
            PathShape::Smooth => protocol::PathShape::Smooth,
        },
        incision: c.incision.map(|i| protocol::IncisionMotionMsg {
            observation_noise_m: i.observation_noise_m,
            jerk_rms_m_s3: i.jerk_rms_m_s3,
            max_prediction_s: i.max_prediction_s,
            predict: i.predict,
        }),
        retract_speed_m_s: c.retract_speed_m_s,
        retract_clearance_m: c.retract_clearance_m,
        resume_tolerance_m: c.resume_tolerance_m,
        failsafe: s.failsafe,
    }
}

/// The incision point observation of a `Pose`, as the controller takes it.
#[must_use]
pub fn incision_observation(p: &protocol::PoseMsg) -> Option<IncisionObservation> {
    p.incision.map(|i| IncisionObservation { position_world_m: Vector3::from(i.position_m), age_us: i.age_us })
}

/// The estimator settings on the wire → the controller's.
fn estimator_config(e: &EstimatorMsg) -> EstimatorConfig {
    let EstimatorMsg { gain, gate_position_m, gate_rotation_rad, max_prediction_s, robot_latency_s, robot_lag_s } = *e;
    EstimatorConfig { gain, gate_position_m, gate_rotation_rad, max_prediction_s, robot_latency_s, robot_lag_s }
}

/// The controller's estimator settings → the wire's.
fn estimator_msg(e: &EstimatorConfig) -> EstimatorMsg {
    let EstimatorConfig { gain, gate_position_m, gate_rotation_rad, max_prediction_s, robot_latency_s, robot_lag_s } =
        *e;
    EstimatorMsg { gain, gate_position_m, gate_rotation_rad, max_prediction_s, robot_latency_s, robot_lag_s }
}

/// The wire phase.
#[must_use]
pub fn phase(p: Phase) -> protocol::Phase {
    match p {
        Phase::Approach => protocol::Phase::Approach,
        Phase::Insertion => protocol::Phase::Insertion,
        Phase::Done => protocol::Phase::Done,
        Phase::Retraction => protocol::Phase::Retraction,
        Phase::Retracted => protocol::Phase::Retracted,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both directions of the mapping agree: what a host sends is what the device reads.
    #[test]
    fn configure_round_trips() {
        for (method, estimator, incision) in [
            (Method::Paper, None, None),
            (Method::Precise, Some(EstimatorConfig::OPTICAL_TRACKER), Some(IncisionConfig::DEFAULT)),
        ] {
            let config =
                Config { method, beta_per_s: -7.0, v_tissue_m_s: 0.004, estimator, incision, ..Config::default() };
            let sup = Supervision { mode: Mode::FreeRunning, telemetry_every: 5, ..Supervision::default() };
            assert_eq!(configure(&configure_message(&config, &sup)), Ok((config, sup)));
        }
    }
}
