//! Algorithm 1 as a state machine: Approach → Insertion → Done, and the retraction we
//! add to it: (Insertion | Done | Approach) → Retraction → Retracted.
//!
//! Retraction ([`Controller::retract`]). The tip goes back along the path it followed,
//! at [`Config::retract_speed_m_s`], with the precise method's exact increments (the
//! axis stays through R), to the path's start at R; then E withdraws along the tool
//! axis, a pure translation that keeps the axis line where it is (the one motion that
//! keeps the RCM whatever the lever), until the tip is [`Config::retract_clearance_m`]
//! outside R. Both methods retract the same way: the paper has no retraction.
//!
//! Each call to [`Controller::step`] takes one measured end-effector pose and the time
//! it was taken, and returns the twist to hold until the next period. The controller
//! owns no clock and does no I/O: the same inputs give the same output bits.
//!
//! Frames. World = robot base. E = end-effector (tool axis +y, tip `T = E + L·y`).
//! The *insertion frame* has its origin at R and the orientation of E at the instant
//! insertion begins (`y_r` = tool axis, `x_r` = tool x axis, `z_r = x_r × y_r`); the
//! path is given in it, so a path is independent of where the approach ends.
//! Positions are taken relative to R before anything else, which keeps f32 round-off
//! near 1e-8 m.
//!
//! With [`Config::estimator`] set, the step works from the pose estimator's belief
//! ([`crate::estimator`]) instead of the raw measurement.
//!
//! With [`Config::incision`] set, R moves: each step takes the tracker's observation of
//! it ([`Controller::step_observed`]), works relative to R predicted to the instant the
//! command takes effect ([`crate::incision`]), and adds R's velocity to the twist (E
//! translates with R, which keeps every relative quantity as if R stood still). The
//! path translates with R. In `Done` the tool keeps translating with R.
//!
//! On an error the controller's state is unchanged (but for the pose estimate, which is
//! dropped: the robot holds still from then on, which the estimate could not know) and
//! the caller must command [`Twist::ZERO`]: no error path produces motion.

use crate::math::HwNorm;
use nalgebra::{Matrix3, Vector3};

use crate::config::{Config, ConfigError, Method};
use crate::estimator::{Estimate, MeasurementUse, PoseEstimator, PoseRelative};
use crate::following::{tip_command, tip_increment};
use crate::geometry::{Pose, TOOL_AXIS_EE, Twist, rotation_vector_between, twist_of_increment};
use crate::incision::{IncisionEstimator, IncisionObservation};
use crate::path::{Path, PathError, PathShape, Projection, WINDOW_AHEAD};
use crate::rcm::{NullSpace, alignment_error, alignment_twist, approach_twist, insertion_twist};

/// The tool must point towards R: `yᵀu_er` at least this (cos 84°), or the alignment
/// law is singular and the step is refused.
pub const MIN_AXIS_COSINE: f32 = 0.1;
/// E closer to R than this (m) is a geometry the controller refuses.
pub const MIN_END_EFFECTOR_DISTANCE_M: f32 = 1e-3;

/// Phase of Algorithm 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Align the tool with R and bring the tip to R.
    Approach,
    /// Follow the path while keeping the RCM.
    Insertion,
    /// End of the path reached: zero twist from now on (with a moving incision point,
    /// the translation that keeps the tool with R).
    Done,
    /// Withdrawing: back along the path to R, then along the tool axis.
    Retraction,
    /// The tip is outside R by the clearance: zero twist (with a moving R, the
    /// translation that keeps the tool with it).
    Retracted,
}

/// What the controller saw and did this period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Telemetry {
    /// e1 = y × u_er, dimensionless (E frame).
    pub e1: Vector3<f32>,
    /// Task-2 error, m: ᵉTR (E frame) in approach, `d = T − S` (insertion frame) in
    /// insertion.
    pub e2_m: Vector3<f32>,
    /// Distance from R to the measured tool axis, m (= ‖ER‖·‖e1‖).
    pub rcm_error_m: f32,
    /// ‖d‖ to the path in insertion, 0 in approach, m.
    pub path_error_m: f32,
    /// Arc length s of the projection on the path, m (0 at or before its start).
    pub arc_length_m: f32,
    /// Whether the twist was scaled down to the velocity limits.
    pub saturated: bool,
    /// What the pose estimator did with the measurement ([`MeasurementUse::Direct`]
    /// without one).
    pub measurement: MeasurementUse,
}

/// One period's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// The twist to hold for one period (E frame).
    pub twist_ee: Twist,
    /// The phase this twist belongs to.
    pub phase: Phase,
    /// Errors and state.
    pub telemetry: Telemetry,
}

/// Why a step was refused. The caller commands zero motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepError {
    /// The time did not increase since the previous accepted step.
    TimeNotIncreasing {
        /// Previous accepted time, µs.
        previous_us: u64,
        /// Time given, µs.
        given_us: u64,
    },
    /// The tool points away from R (`yᵀu_er` below [`MIN_AXIS_COSINE`]).
    ToolPointsAway {
        /// The cosine seen.
        axis_cosine: f32,
    },
    /// E is within [`MIN_END_EFFECTOR_DISTANCE_M`] of R.
    EndEffectorAtIncision,
    /// A computed value was not finite (cannot happen from a validated pose; kept as a
    /// last line of defence).
    NonFiniteTwist,
    /// The precise target needs the tool to turn by half a turn or more.
    TargetUnreachable,
    /// The controller has no path loaded ([`Controller::unarmed`]).
    NoPath,
    /// The pose estimator has accepted no measurement for longer than its
    /// `max_prediction_s` (dropouts, outliers or stale frames).
    TrackingLost {
        /// Time since the last accepted measurement, µs.
        since_us: u64,
    },
    /// The first step after a pause ([`Controller::hold_still`]) found the tip farther
    /// than [`Config::resume_tolerance_m`] from the path, or the tool axis farther from
    /// R: the insertion does not resume from there (retract along the axis instead).
    OffPathToResume {
        /// The larger of the two distances, m.
        error_m: f32,
    },
    /// With a moving incision point ([`Config::incision`]): no observation of R has
    /// been accepted yet, or none for longer than its `max_prediction_s`.
    IncisionLost {
        /// Time since the last accepted observation of R, µs (`u64::MAX`: none yet).
        since_us: u64,
    },
}

/// Why a controller could not be made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerError {
    /// The configuration is invalid.
    Config(ConfigError),
    /// The path's points are invalid.
    Path(PathError),
    /// At `v_tissue·Ts` the tip would pass more path segments per period than the
    /// projection window sees.
    StepTooLongForPath {
        /// `v_tissue·Ts`, m.
        step_m: f32,
        /// The longest step this path allows, m.
        max_m: f32,
    },
}

impl From<ConfigError> for ControllerError {
    fn from(e: ConfigError) -> Self {
        Self::Config(e)
    }
}

impl core::fmt::Display for StepError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::TimeNotIncreasing { previous_us, given_us } => {
                write!(f, "time {given_us} us does not follow {previous_us} us")
            }
            Self::ToolPointsAway { axis_cosine } => {
                write!(f, "tool points away from the incision point (cos = {axis_cosine} < {MIN_AXIS_COSINE})")
            }
            Self::EndEffectorAtIncision => {
                write!(f, "end-effector within {MIN_END_EFFECTOR_DISTANCE_M} m of the incision point")
            }
            Self::NonFiniteTwist => f.write_str("computed twist is not finite"),
            Self::TargetUnreachable => f.write_str("target needs a half-turn of the tool axis"),
            Self::NoPath => f.write_str("no path loaded"),
            Self::TrackingLost { since_us } => write!(f, "no tracker measurement accepted for {since_us} us"),
            Self::OffPathToResume { error_m } => {
                write!(f, "{error_m} m off the path or the incision point: too far to resume the insertion")
            }
            Self::IncisionLost { since_us: u64::MAX } => f.write_str("no observation of the incision point yet"),
            Self::IncisionLost { since_us } => {
                write!(f, "no observation of the incision point accepted for {since_us} us")
            }
        }
    }
}

impl core::fmt::Display for ControllerError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Config(e) => write!(f, "invalid configuration: {e}"),
            Self::Path(e) => write!(f, "invalid path: {e}"),
            Self::StepTooLongForPath { step_m, max_m } => write!(
                f,
                "v_tissue * Ts = {step_m} m per period is more than this path's window allows ({max_m} m): \
                 sample the path more coarsely or lower the speed"
            ),
        }
    }
}

/// The RCM path-following controller for a path of at most `N` points.
#[derive(Debug, Clone)]
pub struct Controller<const N: usize> {
    config: Config,
    path: Path<N>,
    phase: Phase,
    /// world ← insertion frame, fixed when insertion begins.
    insertion_frame: Matrix3<f32>,
    segment_hint: usize,
    /// Segments the projection looks ahead each period (see [`window_ahead`]).
    window_ahead: usize,
    last_t_us: Option<u64>,
    estimator: PoseEstimator,
    incision: IncisionEstimator,
    /// Retraction: past the path's start, withdrawing along the axis.
    withdrawing: bool,
    /// Retraction along the axis only, without re-aiming it at R
    /// ([`Controller::retract_along_the_axis`]).
    axial_only: bool,
    /// The next insertion step is the first after a pause: it checks the resume
    /// tolerance first.
    resuming: bool,
    /// Insertion paused ([`Controller::pause`]): zero tissue speed, no progress.
    paused: bool,
}

impl<const N: usize> Controller<N> {
    /// A controller in the approach phase. `path` is in the insertion frame.
    ///
    /// # Errors
    /// [`ControllerError`] for an invalid configuration, or a path whose segments are
    /// too short for the tissue speed and period.
    pub fn new(config: Config, mut path: Path<N>) -> Result<Self, ControllerError> {
        Self::check(&config, &path)?;
        path.reshape(followed_shape(&config));
        let ahead = window_ahead(&config, path.shortest_inner_segment_m());
        Ok(Self {
            config,
            path,
            phase: Phase::Approach,
            insertion_frame: Matrix3::identity(),
            segment_hint: 0,
            window_ahead: ahead,
            last_t_us: None,
            estimator: PoseEstimator::new(),
            incision: IncisionEstimator::new(),
            withdrawing: false,
            axial_only: false,
            resuming: false,
            paused: false,
        })
    }

    /// Whether [`Controller::new`] would accept `config` and `path`, without taking them.
    ///
    /// # Errors
    /// As [`Controller::new`].
    pub fn check(config: &Config, path: &Path<N>) -> Result<(), ControllerError> {
        config.validate()?;
        Self::check_window(config, path.shortest_inner_segment_m())
    }

    fn check_window(config: &Config, shortest_inner_segment_m: f32) -> Result<(), ControllerError> {
        let step_m = config.v_tissue_m_s * config.period_s;
        let max_m = shortest_inner_segment_m * (WINDOW_AHEAD / 2) as f32;
        if step_m > max_m {
            return Err(ControllerError::StepTooLongForPath { step_m, max_m });
        }
        Ok(())
    }

    /// A controller with no path yet, to [`Controller::load`] one into later. A `const`,
    /// so a firmware can keep its controller in static memory and never move it; its
    /// `step` refuses to run ([`StepError::NoPath`]).
    #[must_use]
    pub const fn unarmed() -> Self {
        Self {
            config: Config::DEFAULT,
            path: Path::unset(),
            phase: Phase::Approach,
            insertion_frame: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
            segment_hint: 0,
            window_ahead: WINDOW_AHEAD,
            last_t_us: None,
            estimator: PoseEstimator::new(),
            incision: IncisionEstimator::new(),
            withdrawing: false,
            axial_only: false,
            resuming: false,
            paused: false,
        }
    }

    /// Loads a configuration and a path (insertion frame, m) in place, and restarts at
    /// the approach. Everything is checked first: on an error nothing changes.
    ///
    /// # Errors
    /// [`ControllerError`] for an invalid configuration, invalid points, or a path too
    /// dense for the speed and period.
    pub fn load(&mut self, config: Config, points: &[Vector3<f32>]) -> Result<(), ControllerError> {
        config.validate()?;
        let shortest = Path::<N>::check_points(points).map_err(ControllerError::Path)?;
        Self::check_window(&config, shortest)?;
        self.path.rebuild(points).map_err(ControllerError::Path)?;
        self.path.reshape(followed_shape(&config));
        self.window_ahead = window_ahead(&config, shortest);
        self.config = config;
        self.restart();
        Ok(())
    }

    /// Replaces the configuration, keeping the path, and restarts at the approach. On an
    /// error nothing changes.
    ///
    /// # Errors
    /// As [`Controller::check`].
    pub fn set_config(&mut self, config: Config) -> Result<(), ControllerError> {
        Self::check(&config, &self.path)?;
        if followed_shape(&config) != self.path.shape() {
            self.path.reshape(followed_shape(&config));
        }
        self.window_ahead = window_ahead(&config, self.path.shortest_inner_segment_m());
        self.config = config;
        self.restart();
        Ok(())
    }

    /// [`Controller::retract`] straight along the tool axis, skipping the path, and
    /// without re-aiming the axis at R: a pure translation along it, for a tool that
    /// must not move laterally any more (off the path, or past the RCM error limit).
    /// Returns `false` (and changes nothing) without a path or when retracted.
    pub fn retract_along_the_axis(&mut self) -> bool {
        if self.path.is_empty() || self.phase == Phase::Retracted {
            return false;
        }
        self.withdrawing = true;
        self.axial_only = true;
        self.paused = false;
        self.phase = Phase::Retraction;
        true
    }

    /// Starts the retraction ([`Phase::Retraction`]) from wherever the run is: along
    /// the path back to R from insertion or its end, along the tool axis from the
    /// approach (the tip never went in). Nothing else changes; the next step moves.
    /// Returns `false` (and changes nothing) without a path, or when already retracting
    /// or retracted.
    pub fn retract(&mut self) -> bool {
        if self.path.is_empty() || matches!(self.phase, Phase::Retraction | Phase::Retracted) {
            return false;
        }
        // From the approach the tip never went in: straight back along the axis.
        self.withdrawing = self.phase == Phase::Approach;
        self.axial_only = self.withdrawing;
        self.paused = false;
        self.phase = Phase::Retraction;
        true
    }

    /// Pauses the insertion where it is: from the next step on, the insertion runs at
    /// zero tissue speed, so the arc length stays, while the path offset and the RCM
    /// miss are still corrected and a moving R's velocity is still fed forward (the
    /// tool stays with R). With a fixed R and exact poses the twist is zero to the
    /// rounding floor. Returns `false` (and changes nothing) outside insertion.
    pub fn pause(&mut self) -> bool {
        if self.phase != Phase::Insertion {
            return false;
        }
        self.paused = true;
        true
    }

    /// Ends a pause during which the commands kept executing (the robot was stepped):
    /// the estimates are kept, and the next insertion step checks the resume tolerance
    /// as after [`Controller::hold_still`].
    pub fn unpause(&mut self) {
        self.paused = false;
        self.resuming = self.phase == Phase::Insertion;
    }

    /// Whether the insertion is paused ([`Controller::pause`]).
    #[must_use]
    pub fn paused(&self) -> bool {
        self.paused
    }

    /// Back to the start of the approach, with the same configuration and path.
    pub fn restart(&mut self) {
        self.withdrawing = false;
        self.axial_only = false;
        self.resuming = false;
        self.paused = false;
        self.phase = Phase::Approach;
        self.insertion_frame = Matrix3::identity();
        self.segment_hint = 0;
        self.last_t_us = None;
        self.estimator.reset();
        self.incision.reset();
    }

    /// The robot has held still (stopped, latched) and the run goes on from where it
    /// was: same phase, path and insertion frame, the arc length reached. The pose
    /// estimate, which assumed the last twist kept executing, is dropped, and the time
    /// reference starts again (the host's clock may have restarted meanwhile). The
    /// first insertion step after it refuses ([`StepError::OffPathToResume`]) if the
    /// tip is farther than [`Config::resume_tolerance_m`] from the path or the axis
    /// from R. A pause ([`Controller::pause`]) ends.
    pub fn hold_still(&mut self) {
        self.resuming = self.phase == Phase::Insertion;
        self.paused = false;
        self.estimator.reset();
        self.incision.reset();
        self.last_t_us = None;
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The path (insertion frame).
    #[must_use]
    pub fn path(&self) -> &Path<N> {
        &self.path
    }

    /// The current phase.
    #[must_use]
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// world ← insertion frame (identity until insertion begins).
    #[must_use]
    pub fn insertion_frame(&self) -> Matrix3<f32> {
        self.insertion_frame
    }

    /// One control period: the pose measured at time `t_us` (µs, strictly increasing).
    ///
    /// # Errors
    /// [`StepError`]; the state is then unchanged and the caller must hold still.
    pub fn step(&mut self, pose: &Pose, t_us: u64) -> Result<Output, StepError> {
        self.step_measured(pose, t_us, 0)
    }

    /// One control period at time `t_us` (µs, strictly increasing) from a pose acquired
    /// `age_us` before it (tracker latency plus the time since its last frame). Without
    /// an estimator the age is not used; with one it places the measurement in time.
    ///
    /// # Errors
    /// [`StepError`]; the state is then unchanged (the pose estimate is dropped) and the
    /// caller must hold still.
    pub fn step_measured(&mut self, pose: &Pose, t_us: u64, age_us: u32) -> Result<Output, StepError> {
        self.step_observed(pose, t_us, age_us, None)
    }

    /// [`Controller::step_measured`] with the tracker's newest observation of the
    /// incision point, if it has one. Without [`Config::incision`] the observation is
    /// not used (R is the configured point).
    ///
    /// # Errors
    /// [`StepError`] ([`StepError::IncisionLost`] when R is not known well enough); the
    /// state is then unchanged (the pose estimate is dropped) and the caller must hold
    /// still.
    pub fn step_observed(
        &mut self,
        pose: &Pose,
        t_us: u64,
        age_us: u32,
        incision: Option<&IncisionObservation>,
    ) -> Result<Output, StepError> {
        let result = self.step_inner(pose, t_us, age_us, incision);
        if result.is_err() {
            self.estimator.reset();
        }
        result
    }

    fn step_inner(
        &mut self,
        pose: &Pose,
        t_us: u64,
        age_us: u32,
        observation: Option<&IncisionObservation>,
    ) -> Result<Output, StepError> {
        if self.path.is_empty() {
            return Err(StepError::NoPath);
        }
        if let Some(previous_us) = self.last_t_us
            && t_us <= previous_us
        {
            return Err(StepError::TimeNotIncreasing { previous_us, given_us: t_us });
        }
        let c = &self.config;
        // R at the instant the command takes effect (after the robot's latency), relative
        // to the configured point, and its velocity; zero for a fixed R. On a copy: the
        // state changes only if the step succeeds.
        // (Copied only when R moves: a fixed R's step pays nothing for it.)
        let mut incision = None;
        let (r_offset, r_velocity) = match &c.incision {
            None => (None, None),
            Some(ic) => {
                let next = incision.insert(self.incision);
                if let Some(o) = observation {
                    let acquired_us = t_us.saturating_sub(u64::from(o.age_us));
                    next.observe(ic, &(o.position_world_m - c.incision_point_world_m), acquired_us);
                }
                let lead_us = c.estimator.as_ref().map_or(0, |e| e.latency_us());
                let r = next
                    .at(ic, t_us.saturating_add(lead_us))
                    .map_err(|since_us| StepError::IncisionLost { since_us })?;
                (Some(r.offset_world_m), Some(r.velocity_world_m_s))
            }
        };
        // E relative to the configured R, world frame: small numbers, little round-off.
        let measured = PoseRelative {
            e_rel_world_m: pose.position_world_m - c.incision_point_world_m,
            orientation_world: pose.orientation_world,
        };
        let estimate = match &c.estimator {
            None => None,
            Some(e) => Some(
                self.estimator
                    .estimate(
                        e,
                        &measured,
                        t_us,
                        age_us,
                        rounding_floor_m(&pose.position_world_m, measured.e_rel_world_m.hw_norm()),
                    )
                    .map_err(|since_us| StepError::TrackingLost { since_us })?,
            ),
        };
        let used = estimate.as_ref().map_or(&measured, |e: &Estimate| &e.lead_pose);
        let rot = used.orientation_world.to_rotation_matrix().into_inner();
        let y_world = rot.column(1).into_owned();
        // (A fixed R subtracts nothing: `x − 0` is `x`, the same bits.)
        let e_rel = r_offset.map_or(used.e_rel_world_m, |o| used.e_rel_world_m - o);
        let er = rot.transpose() * -e_rel;
        // E translates with R: the feed-forward, E frame, m/s (`None` for a fixed R,
        // which then pays nothing for it).
        let carry_ee = r_velocity.map(|v| rot.transpose() * v);
        let carry_ee = carry_ee.as_ref();
        let dist = er.hw_norm();
        if !(dist >= MIN_END_EFFECTOR_DISTANCE_M) {
            return Err(StepError::EndEffectorAtIncision);
        }
        let u = er / dist;
        let axis_cosine = TOOL_AXIS_EE.dot(&u);
        if !(axis_cosine >= MIN_AXIS_COSINE) {
            return Err(StepError::ToolPointsAway { axis_cosine });
        }
        let e1 = alignment_error(&u);
        let tr = er - TOOL_AXIS_EE * c.tool_length_m;
        let mut telemetry = Telemetry {
            e1,
            e2_m: tr,
            rcm_error_m: dist * e1.hw_norm(),
            path_error_m: 0.0,
            arc_length_m: 0.0,
            saturated: false,
            measurement: estimate.as_ref().map_or(MeasurementUse::Direct, |e| e.used),
        };

        let mut phase = self.phase;
        let mut frame = self.insertion_frame;
        let mut hint = self.segment_hint;
        let mut withdrawing = self.withdrawing;
        if phase == Phase::Approach && tr.hw_norm() < c.phase_switch_tolerance_m {
            phase = Phase::Insertion;
            frame = rot;
            hint = 0;
        }
        // The twist, and whether it is still to be carried with R: carried once, below,
        // not in each arm (one copy of `carried` in the step, not four: about 200 B of
        // flash; the same twists).
        let (twist, to_carry) = match phase {
            Phase::Approach => {
                let t2 = approach_twist(&er, &tr, c.lambda_per_s, c.gamma);
                (alignment_twist(&u, c.lambda_per_s).add(&NullSpace::new(&er).project(&t2)), true)
            }
            Phase::Done | Phase::Retracted => (Twist::ZERO, true),
            Phase::Retraction => {
                if !withdrawing {
                    // Back along the path: the precise increment towards `s − v·Ts`.
                    let tip = frame.transpose() * (e_rel + y_world * c.tool_length_m);
                    let proj = self.path.project_near_within(&tip, hint, self.window_ahead, WINDOW_BEHIND_ADAPTIVE);
                    hint = proj.segment;
                    telemetry.e2_m = proj.offset;
                    telemetry.path_error_m = proj.offset.hw_norm();
                    telemetry.arc_length_m = crate::math::max(proj.arc_length_m, 0.0);
                    withdrawing = proj.arc_length_m <= c.phase_switch_tolerance_m;
                    if !withdrawing {
                        let floor_m = rounding_floor_m(&pose.position_world_m, dist);
                        let proj = Projection { offset: beyond_floor(&proj.offset, floor_m), ..proj };
                        let cmd = tip_command(&proj, c.beta_per_s, c.retract_speed_m_s);
                        let step_ee = |scale: f32| {
                            let ts = c.period_s * scale;
                            let step = self.path.displacement_back(&proj, cmd.alpha_m_s * ts)
                                + proj.offset * (c.beta_per_s * ts);
                            rot.transpose() * (frame * step)
                        };
                        let carry_m = carry_ee.map(|v| v * c.period_s);
                        let (twist, slowed) =
                            precise_insertion_twist(c, &aim_point(&tr, floor_m), carry_m.as_ref(), &step_ee)?;
                        telemetry.saturated = slowed;
                        (twist, false)
                    } else {
                        (Twist::ZERO, false)
                    }
                } else {
                    (Twist::ZERO, false)
                }
            }
            Phase::Insertion => {
                let tip_rel_world = e_rel + y_world * c.tool_length_m;
                let tip = frame.transpose() * tip_rel_world;
                let proj = if self.phase == Phase::Approach {
                    self.path.project_from_origin(&tip)
                } else {
                    self.path.project_near_within(&tip, hint, WINDOW_BEHIND_ADAPTIVE, self.window_ahead)
                };
                hint = proj.segment;
                telemetry.e2_m = proj.offset;
                telemetry.path_error_m = proj.offset.hw_norm();
                if self.resuming {
                    let error_m = crate::math::max(telemetry.path_error_m, telemetry.rcm_error_m);
                    if !(error_m <= c.resume_tolerance_m) {
                        return Err(StepError::OffPathToResume { error_m });
                    }
                }
                // 0 at or before the start (a smooth path's projection may lie up to half
                // a segment before it, on the first segment's continuation).
                telemetry.arc_length_m = crate::math::max(proj.arc_length_m, 0.0);
                // Paused: no progress along the path, the corrections and R's velocity
                // only.
                let v_tissue_m_s = if self.paused { 0.0 } else { c.v_tissue_m_s };
                if proj.arc_length_m >= self.path.length_m() - c.phase_switch_tolerance_m {
                    phase = Phase::Done;
                    (Twist::ZERO, true)
                } else {
                    match c.method {
                        Method::Paper => {
                            let cmd = tip_command(&proj, c.beta_per_s, v_tissue_m_s);
                            let v_tip_ee = rot.transpose() * (frame * cmd.tip_velocity);
                            let t2 = insertion_twist(&v_tip_ee, &tr, c.tool_length_m, c.min_lever_arm_m);
                            (alignment_twist(&u, c.lambda_per_s).add(&NullSpace::new(&er).project(&t2)), true)
                        }
                        Method::Precise => {
                            // Only what is above the measurement's rounding is corrected,
                            // of the path offset as of the RCM miss (see `aim_point`).
                            let floor_m = rounding_floor_m(&pose.position_world_m, dist);
                            let proj = Projection { offset: beyond_floor(&proj.offset, floor_m), ..proj };
                            let cmd = tip_command(&proj, c.beta_per_s, v_tissue_m_s);
                            // A shorter step is a shorter arc (and a smaller correction),
                            // never a shortened chord that would cut a vertex.
                            let step_ee = |scale: f32| {
                                let step = tip_increment(&self.path, &proj, &cmd, c.beta_per_s, c.period_s * scale);
                                rot.transpose() * (frame * step)
                            };
                            let tr_aim = aim_point(&tr, floor_m);
                            let carry_m = carry_ee.map(|v| v * c.period_s);
                            let (twist, slowed) = precise_insertion_twist(c, &tr_aim, carry_m.as_ref(), &step_ee)?;
                            telemetry.saturated = slowed;
                            (twist, false)
                        }
                    }
                }
            }
        };
        let twist = if to_carry { carried(twist, carry_ee) } else { twist };
        // Along the tool axis (E frame −y) until the tip is the clearance outside R:
        // `tr.y` is how far R is ahead of the tip along the axis. The tip's step is
        // axial, and the precise increment re-aims the axis through R above the
        // rounding floor as in insertion (with exact poses: a pure axial translation;
        // with a moving R seen with noise, the feedback that keeps the axis on it).
        let twist = if phase == Phase::Retraction && withdrawing {
            let floor_m = rounding_floor_m(&pose.position_world_m, dist);
            let (twist, slowed, out) = withdrawal_twist(c, &tr, floor_m, carry_ee, self.axial_only)?;
            telemetry.saturated = slowed;
            if out {
                phase = Phase::Retracted;
            }
            twist
        } else {
            twist
        };
        let (twist, saturated) = twist.saturated(c.max_linear_speed_m_s, c.max_angular_speed_rad_s);
        if !twist.is_finite() {
            return Err(StepError::NonFiniteTwist);
        }
        telemetry.saturated |= saturated;
        self.phase = phase;
        self.insertion_frame = frame;
        self.segment_hint = hint;
        self.withdrawing = withdrawing;
        self.resuming = false;
        self.last_t_us = Some(t_us);
        if let Some(next) = incision {
            self.incision = next;
        }
        if let Some(e) = &estimate {
            self.estimator.commit(e, t_us, twist);
        }
        Ok(Output { twist_ee: twist, phase, telemetry })
    }
}

/// The retraction's last stage, along the tool axis until the tip is the clearance
/// outside R (`tr` is ᵉTR, E frame, m: `tr.y` is how far R is ahead of the tip): the
/// twist, whether it was slowed to the limits, and whether the tip is out (then the
/// twist only carries the tool with R). `axial_only`: a pure translation along the axis;
/// otherwise the precise increment re-aims the axis through R above the rounding floor
/// `floor_m` as in insertion (with exact poses that is a pure axial translation too; with
/// a moving R seen with noise, the feedback that keeps the axis on it). Not inlined: off
/// the insertion's path.
#[inline(never)]
fn withdrawal_twist(
    c: &Config,
    tr: &Vector3<f32>,
    floor_m: f32,
    carry_ee: Option<&Vector3<f32>>,
    axial_only: bool,
) -> Result<(Twist, bool, bool), StepError> {
    let left_m = c.retract_clearance_m - tr.y;
    // Out (a zero twist), or the axial-only step: carried with R in one place.
    let (twist, out) = if left_m <= 0.0 {
        (Twist::ZERO, true)
    } else if axial_only {
        let v = crate::math::min(c.retract_speed_m_s, left_m / c.period_s);
        (Twist { v_ee: Vector3::new(0.0, -v, 0.0), w_ee: Vector3::zeros() }, false)
    } else {
        let step_m = crate::math::min(c.retract_speed_m_s * c.period_s, left_m);
        let step_ee = |scale: f32| Vector3::new(0.0, -step_m * scale, 0.0);
        let carry_m = carry_ee.map(|v| v * c.period_s);
        let (twist, slowed) = precise_insertion_twist(c, &aim_point(tr, floor_m), carry_m.as_ref(), &step_ee)?;
        return Ok((twist, slowed, false));
    };
    Ok((carried(twist, carry_ee), false, out))
}

/// `twist` carried with R ([`Twist::carried`]) when R moves (`carry_ee`, E frame, m/s),
/// `twist` itself for a fixed R (`None`): the same bits as carrying it by zero, with no
/// test of three floats on the fixed-R step.
fn carried(twist: Twist, carry_ee: Option<&Vector3<f32>>) -> Twist {
    match carry_ee {
        Some(v) => twist.carried(v),
        None => twist,
    }
}

/// Segments the windowed projection looks behind the previous one each period.
const WINDOW_BEHIND_ADAPTIVE: usize = 2;

/// Segments the projection looks ahead each period: `⌈v·Ts / shortest segment⌉ + 1`
/// (how far the tip can get along the path in one period, plus one), at least 2 and at
/// most [`WINDOW_AHEAD`]. On the default path (0.1 mm per period, 0.5 mm segments) it is
/// 2, so an insertion step measures 5 segments instead of 13: a smaller window is also
/// less likely to jump to a nearby branch of the path (erratum 17).
#[must_use]
#[inline] // compiled where it is called (once per load), as `Config::validate`
pub fn window_ahead(config: &Config, shortest_inner_segment_m: f32) -> usize {
    window_ahead_at_caller::<true>(config, shortest_inner_segment_m)
}

/// [`window_ahead`], generic in nothing so that it is compiled in the crate that calls
/// [`window_ahead`] (for size in the firmware), and not inlined there.
#[inline(never)]
fn window_ahead_at_caller<const AT_CALLER: bool>(config: &Config, shortest_inner_segment_m: f32) -> usize {
    let per_period = config.v_tissue_m_s * config.period_s / shortest_inner_segment_m;
    if !(per_period.is_finite() && per_period >= 0.0) {
        return WINDOW_AHEAD;
    }
    (libm::ceilf(per_period) as usize + 1).clamp(2, WINDOW_AHEAD)
}

/// The shape the controller follows: the configured one for the precise method, the
/// polyline for the paper's (Algorithm 2 as written).
#[must_use]
pub fn followed_shape(config: &Config) -> PathShape {
    match config.method {
        Method::Paper => PathShape::Polyline,
        Method::Precise => config.path_shape,
    }
}

/// How far the measured tool axis (or tip) may be from where it is through the rounding
/// of the pose alone, m: `2⁻²⁴·(max|E_i| + 4‖ER‖)`, half an f32 ulp of the largest
/// world coordinate of E (the position went through f32 on the wire) plus the
/// quaternion's rounding (four components, each within 2⁻²⁴, turn the axis by up to
/// ~4·2⁻²⁴ rad) carried over the lever ‖ER‖. On the default geometry it is 7.4e-8 m.
/// Measured at Ts = 1 ms, the rounding stays within it; twice as much changes nothing.
#[must_use]
pub fn rounding_floor_m(position_world_m: &Vector3<f32>, er_m: f32) -> f32 {
    const HALF_ULP: f32 = 1.0 / 16_777_216.0; // 2⁻²⁴
    let largest = crate::math::max(
        crate::math::max(position_world_m.x.abs(), position_world_m.y.abs()),
        position_world_m.z.abs(),
    );
    HALF_ULP * (largest + 4.0 * er_m)
}

/// The point the precise re-aim steers the axis through: R (`tr` is ᵉTR, E frame),
/// moved towards the measured axis by up to `floor_m`. Only the part of the measured
/// miss above the rounding floor is corrected.
///
/// Why. The precise method is dead-beat: it re-aims the axis exactly through R every
/// period from the measured pose. The pose's f32 rounding makes the axis seem to miss R
/// by ~1e-8 m at random, and re-aiming that about the tip, `depth` past R, turns the
/// tool by `ε/depth` per period: at Ts = 1 ms just past R, |ω| jumped by up to 0.5 rad/s
/// from one period to the next. A miss within the floor is indistinguishable from
/// rounding, so it is left alone (the true axis is then within the floor of R, ≤ 1e-7 m
/// on the default geometry); above it, the excess is corrected as before, and the
/// correction is continuous in the miss. Alternatives measured: a λ-like gain near the
/// pivot (the noise is still amplified by `1/depth`, only less), moving the tool
/// sideways instead of turning it (the tip's offset then random-walks with the rounding
/// faster than β corrects it at small Ts).
/// The part of the path offset `d` (m) above the rounding floor: `d·(1 − floor/‖d‖)`,
/// zero within it. An offset within the floor is the tip's rounding; correcting it by
/// `β·Ts·d` each period is noise, which turns the tool by `β·Ts·ε/depth` near the pivot.
fn beyond_floor(d: &Vector3<f32>, floor_m: f32) -> Vector3<f32> {
    let norm = d.hw_norm();
    if norm <= floor_m { Vector3::zeros() } else { d * (1.0 - floor_m / norm) }
}

fn aim_point(tr: &Vector3<f32>, floor_m: f32) -> Vector3<f32> {
    let miss2 = tr.x * tr.x + tr.z * tr.z;
    if !(miss2 > 0.0) {
        return *tr;
    }
    let miss = crate::math::sqrtf(miss2);
    let kept = if miss <= floor_m { 1.0 } else { floor_m / miss };
    Vector3::new(tr.x - tr.x * kept, tr.y, tr.z - tr.z * kept)
}

/// The precise insertion twist: the twist whose exponential, held for one period,
/// moves the tip by `step_ee` (E frame, m) with the tool axis exactly through R after
/// the move, turning the axis by the smallest rotation (no spin about it).
///
/// Everything is computed as *increments in the E frame*. The tip relative to R is
/// `p = −TR`; after the step it is `p' = p + step`; the new axis is `y' = ±p'/‖p'‖` and
/// E moves by `Δp = step − L (y' − y)`. The lateral components of `y' − y` are small
/// numbers formed without cancellation and its axial one uses
/// `1 − cos θ = ‖p'⊥‖² / (‖p'‖(‖p'‖ + |p'_y|))`, so the increment is exact to the
/// f32 rounding of the increment itself, not of the 0.2 m vectors around it (which
/// would leave ~1e-8 m per period, and a small β·Ts integrates that).
///
/// Within `min_lever_arm_m` of R the axis direction is kept (erratum 9) and E moves so
/// that the axis passes through R, the tip going to depth `p'_y`.
///
/// If the twist would exceed a velocity limit, the step is shortened (the tip slows
/// down along the path) and the tip's lateral move taken only in part (as within the
/// lever ramp), rather than the twist scaled: a scaled screw leaves the RCM, a shorter
/// or partly lateral step does not. The lateral part matters near the pivot, where a
/// small lateral offset of the tip from R's line (a moving R, seen with noise) needs a
/// large rotation: 0.03 mm at 0.3 mm depth is 0.1 rad, 10 rad/s at Ts = 10 ms; before,
/// that twist was scaled down to the limits and the RCM was lost (1.5 mm on
/// `breathing`). Returns the twist and whether it was slowed down.
///
/// One copy, not inlined (the step is a `dyn Fn`): insertion and both retraction stages
/// call it, and on the target each copy was 2–3 KB of flash.
#[inline(never)]
fn precise_insertion_twist(
    c: &Config,
    tr: &Vector3<f32>,
    carry_m: Option<&Vector3<f32>>,
    step_ee: &dyn Fn(f32) -> Vector3<f32>,
) -> Result<(Twist, bool), StepError> {
    let (mut scale, mut lateral) = (1.0_f32, 1.0_f32);
    let mut twist = precise_twist_for_step(c, tr, carry_m, &step_ee(scale), lateral)?;
    // Three tries at a shorter step; if the twist is still over a limit, the lateral
    // move is what needs it: three tries at a smaller part of that.
    for attempt in 0..6 {
        let v = twist.v_ee.hw_norm() / c.max_linear_speed_m_s;
        let w = twist.w_ee.hw_norm() / c.max_angular_speed_rad_s;
        let over = crate::math::max(v, w);
        if !(over > 1.0) {
            break;
        }
        if attempt < 3 {
            scale *= 0.999 / over;
        } else {
            lateral *= 0.999 / over;
        }
        twist = precise_twist_for_step(c, tr, carry_m, &step_ee(scale), lateral)?;
    }
    Ok((twist, scale < 1.0))
}

/// `carry_m` (E frame, m; `None` for a fixed R) is how far R moves during the period:
/// E moves by it on top of the increment, so the increment relative to R is the one
/// computed. `lateral` (in (0, 1]) is the part of the tip's lateral move taken, on top
/// of the lever ramp.
fn precise_twist_for_step(
    c: &Config,
    tr: &Vector3<f32>,
    carry_m: Option<&Vector3<f32>>,
    step_ee: &Vector3<f32>,
    lateral: f32,
) -> Result<Twist, StepError> {
    let y = TOOL_AXIS_EE;
    let target = step_ee - tr;
    let reach = target.hw_norm();
    let k = lever_ramp(reach, c.min_lever_arm_m) * lateral;
    let (axis_change, translation_ee) = if k > 0.0 && reach > 0.0 {
        // Within the ramp the tip goes to the target's depth but only `k` of its
        // lateral offset, on the axis through R: the RCM stays exact, the path catches
        // up by β once the lever allows it.
        let (p_next, step) = if k < 1.0 {
            let p = Vector3::new(target.x * k, target.y, target.z * k);
            (p, p + tr)
        } else {
            (target, *step_ee)
        };
        let reach = if k < 1.0 { p_next.hw_norm() } else { reach };
        let sign = if p_next.y >= 0.0 { 1.0 } else { -1.0 };
        let lateral2 = p_next.x * p_next.x + p_next.z * p_next.z;
        let dy = Vector3::new(
            sign * p_next.x / reach,
            -lateral2 / (reach * (reach + p_next.y.abs())),
            sign * p_next.z / reach,
        );
        (dy, step - dy * c.tool_length_m)
    } else {
        (Vector3::zeros(), Vector3::new(0.0, target.y, 0.0) + tr)
    };
    let phi = rotation_vector_between(&y, &(y + axis_change)).ok_or(StepError::TargetUnreachable)?;
    // (Unchanged bits for a fixed R, `None`, or a still one: adding +0 would turn a −0
    // into +0.)
    let translation_ee = match carry_m {
        Some(m) if !(m.x == 0.0 && m.y == 0.0 && m.z == 0.0) => translation_ee + m,
        _ => translation_ee,
    };
    Ok(twist_of_increment(&phi, &translation_ee, c.period_s))
}

/// How much of the lateral step the precise method takes at `reach` (‖TR‖ after the
/// step, m): none within `min_lever_arm_m` (erratum 9: turning about a point that near
/// the tip is singular), all beyond 3× it, and a smoothstep `3x² − 2x³` between. The
/// paper's guard switches at once, and the lateral offset the tip gathered inside it
/// was then corrected in one period: a jump of 0.07 rad/s in ω at Ts = 10 ms.
fn lever_ramp(reach: f32, min_lever_arm_m: f32) -> f32 {
    if !(reach >= min_lever_arm_m) {
        return 0.0;
    }
    let x = (reach - min_lever_arm_m) / (2.0 * min_lever_arm_m);
    if x >= 1.0 { 1.0 } else { x * x * (3.0 - 2.0 * x) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generators::PaperPath;
    use nalgebra::UnitQuaternion;

    fn aligned_pose(c: &Config, tip_depth_m: f32) -> Pose {
        // Tool axis along world −z, tip `tip_depth_m` past R.
        let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -core::f32::consts::FRAC_PI_2);
        let y = q * Vector3::y();
        let e = c.incision_point_world_m + y * (tip_depth_m - c.tool_length_m);
        Pose { position_world_m: e, orientation_world: q }
    }

    fn controller(method: Method) -> Controller<512> {
        let c = Config { method, ..Config::default() };
        Controller::new(c, PaperPath::default().build().unwrap()).unwrap()
    }

    /// A 2 mm straight path: short enough for the projection window to see its end.
    fn short_controller(method: Method) -> Controller<8> {
        let c = Config { method, ..Config::default() };
        let pts = [Vector3::zeros(), Vector3::new(0.0, 0.001, 0.0), Vector3::new(0.0, 0.002, 0.0)];
        Controller::new(c, Path::from_points(&pts).unwrap()).unwrap()
    }

    #[test]
    fn refuses_bad_geometry_and_time_without_changing_state() {
        let mut ctl = controller(Method::Precise);
        let c = *ctl.config();
        let pose = aligned_pose(&c, -0.05);
        ctl.step(&pose, 100).unwrap();
        assert_eq!(ctl.step(&pose, 100), Err(StepError::TimeNotIncreasing { previous_us: 100, given_us: 100 }));
        let away = Pose {
            orientation_world: UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 2.0) * pose.orientation_world,
            ..pose
        };
        assert!(matches!(ctl.step(&away, 200), Err(StepError::ToolPointsAway { .. })));
        let at_r = Pose { position_world_m: c.incision_point_world_m, ..pose };
        assert_eq!(ctl.step(&at_r, 300), Err(StepError::EndEffectorAtIncision));
        assert_eq!(ctl.phase(), Phase::Approach);
        assert!(ctl.step(&pose, 400).is_ok());
    }

    #[test]
    fn switches_to_insertion_at_tolerance_and_stops_at_the_end() {
        for method in [Method::Paper, Method::Precise] {
            let mut ctl = short_controller(method);
            let c = *ctl.config();
            let out = ctl.step(&aligned_pose(&c, -2e-4), 1).unwrap();
            assert_eq!(out.phase, Phase::Approach);
            let out = ctl.step(&aligned_pose(&c, -5e-5), 2).unwrap();
            assert_eq!(out.phase, Phase::Insertion);
            // Moves the tip inwards along the axis, without rotating.
            let v_tip = out.twist_ee.point_velocity_ee(&(TOOL_AXIS_EE * c.tool_length_m));
            assert!(v_tip.y > 0.0 && out.twist_ee.w_ee.norm() < 1e-6, "{method:?} {:?}", out.twist_ee);
            // Fake a tip at the path's end: Done and zero twist, then zero forever.
            let end = ctl.path().end();
            let q = ctl.insertion_frame();
            let y = q.column(1).into_owned();
            let mut pose = aligned_pose(&c, 0.0);
            pose.position_world_m = c.incision_point_world_m + q * end - y * c.tool_length_m;
            let out = ctl.step(&pose, 3).unwrap();
            assert_eq!((out.phase, out.twist_ee), (Phase::Done, Twist::ZERO));
            assert_eq!(ctl.step(&aligned_pose(&c, -0.05), 4).unwrap().twist_ee, Twist::ZERO);
        }
    }

    /// A miss of R or an offset from the path within the rounding floor is left alone
    /// (no rotation on a straight path: the twist is a pure axial push); beyond it, the
    /// excess is corrected, continuously.
    #[test]
    fn precise_corrects_only_what_is_above_the_rounding_floor() {
        let c = Config { period_s: 0.001, ..Config::default() };
        let mut ctl = Controller::<8>::new(
            c,
            Path::from_points(&[Vector3::zeros(), Vector3::new(0.0, 0.002, 0.0), Vector3::new(0.0, 0.004, 0.0)])
                .unwrap(),
        )
        .unwrap();
        ctl.step(&aligned_pose(&c, -5e-5), 1).unwrap();
        let floor = rounding_floor_m(&aligned_pose(&c, 3e-4).position_world_m, c.tool_length_m - 3e-4);
        assert!(floor > 5e-8 && floor < 1e-7, "{floor}");
        let shifted = |dx: f32, t: u64, ctl: &mut Controller<8>| {
            let mut pose = aligned_pose(&c, 3e-4);
            pose.position_world_m.x += dx;
            ctl.step(&pose, t).unwrap().twist_ee
        };
        // The whole tool shifted sideways by 0.6 of the floor: axis misses R and tip is
        // off the path by as much. Nothing lateral is commanded.
        let within = shifted(0.6 * floor, 2, &mut ctl);
        assert_eq!(within.w_ee, Vector3::zeros(), "{within:?}");
        assert!(within.v_ee.x == 0.0 && within.v_ee.z == 0.0, "{within:?}");
        // Twice the floor: the excess is corrected, about R's side (a rotation).
        let beyond = shifted(2.0 * floor, 3, &mut ctl);
        assert!(beyond.w_ee.norm() > 0.0);
        let more = shifted(3.0 * floor, 4, &mut ctl);
        let ratio = more.w_ee.norm() / beyond.w_ee.norm();
        // 2 for the excess alone; the shifts are themselves rounded at the 0.45 m
        // coordinate (an ulp is 3e-8 m), hence the margin.
        assert!(ratio > 1.5 && ratio < 2.5, "the correction grows with the excess: {ratio}");
    }

    /// With a moving incision point: no step before R is observed, then the twist of a
    /// still R plus R's velocity (a pure translation added: every relative quantity as
    /// if R stood still).
    #[test]
    fn a_moving_incision_point_is_observed_and_fed_forward() {
        use crate::incision::{IncisionConfig, IncisionObservation};
        let still = Config::default();
        let moving = Config { incision: Some(IncisionConfig::DEFAULT), ..still };
        let path = PaperPath::default().build::<512>().unwrap();
        let mut fixed = Controller::new(still, path.clone()).unwrap();
        let mut ctl = Controller::new(moving, path).unwrap();
        let pose = aligned_pose(&still, -0.05);
        assert_eq!(ctl.step(&pose, 1), Err(StepError::IncisionLost { since_us: u64::MAX }));
        // R observed where it is configured, moving at 5 mm/s along world x: after a
        // few observations the filter has the velocity, and the twist is the fixed-R
        // one plus it.
        let v = 0.005_f32;
        let mut out = None;
        for k in 0..40u64 {
            let t_us = 1_000 + k * 20_000;
            let r = still.incision_point_world_m + Vector3::new(v * t_us as f32 * 1e-6, 0.0, 0.0);
            let shifted = Pose { position_world_m: pose.position_world_m + (r - still.incision_point_world_m), ..pose };
            let o = IncisionObservation { position_world_m: r, age_us: 0 };
            out = Some((ctl.step_observed(&shifted, t_us, 0, Some(&o)).unwrap(), fixed.step(&pose, t_us).unwrap()));
        }
        let (moving_out, fixed_out) = out.unwrap();
        let rot = pose.orientation_world.to_rotation_matrix();
        let carry_ee = rot.inverse() * Vector3::new(v, 0.0, 0.0);
        assert!((moving_out.twist_ee.w_ee - fixed_out.twist_ee.w_ee).norm() < 1e-5, "{moving_out:?} {fixed_out:?}");
        let extra = moving_out.twist_ee.v_ee - fixed_out.twist_ee.v_ee;
        assert!((extra - carry_ee).norm() < 2e-4, "feed-forward {extra:?} against {carry_ee:?}");
        // Silence longer than max_prediction_s: refused, nothing moves.
        assert!(matches!(ctl.step(&pose, 2_000_000), Err(StepError::IncisionLost { .. })));
    }

    /// A pause keeps the arc length reached; the first step after it refuses to resume
    /// farther than `resume_tolerance_m` from the path (the state unchanged), and goes
    /// on within it. An axial retraction goes straight out.
    #[test]
    fn a_resume_checks_the_tolerance_first() {
        let mut ctl = short_controller(Method::Precise);
        let c = *ctl.config();
        ctl.step(&aligned_pose(&c, -5e-5), 1).unwrap();
        assert_eq!(ctl.step(&aligned_pose(&c, 3e-4), 2).unwrap().phase, Phase::Insertion);
        ctl.hold_still();
        let mut off = aligned_pose(&c, 3e-4);
        off.position_world_m.x += 1e-3;
        assert!(matches!(ctl.step(&off, 3), Err(StepError::OffPathToResume { error_m }) if error_m > 9e-4));
        assert_eq!(ctl.phase(), Phase::Insertion);
        let out = ctl.step(&aligned_pose(&c, 3e-4), 4).unwrap();
        assert!(out.phase == Phase::Insertion && out.telemetry.arc_length_m > 2e-4, "{out:?}");
        assert!(ctl.retract_along_the_axis());
        let out = ctl.step(&aligned_pose(&c, 3e-4), 5).unwrap();
        assert_eq!(out.phase, Phase::Retraction);
        assert!(out.twist_ee.w_ee.norm() < 1e-9 && out.twist_ee.v_ee.y < 0.0, "straight out: {out:?}");
    }

    #[test]
    fn refuses_a_step_too_long_for_the_window() {
        let c = Config { v_tissue_m_s: 0.05, ..Config::default() };
        let err = Controller::<512>::new(c, PaperPath::default().build().unwrap()).unwrap_err();
        assert!(matches!(err, ControllerError::StepTooLongForPath { .. }), "{err:?}");
        let bad = Config { beta_per_s: 1.0, ..Config::default() };
        assert!(matches!(
            Controller::<512>::new(bad, PaperPath::default().build().unwrap()),
            Err(ControllerError::Config(_))
        ));
    }

    #[test]
    fn restart_starts_over_with_the_same_bits() {
        let mut ctl = controller(Method::Precise);
        let c = *ctl.config();
        let first = ctl.step(&aligned_pose(&c, -0.05), 1).unwrap();
        ctl.step(&aligned_pose(&c, -5e-5), 2).unwrap();
        assert_eq!(ctl.phase(), Phase::Insertion);
        ctl.restart();
        assert_eq!(ctl.phase(), Phase::Approach);
        assert_eq!(ctl.step(&aligned_pose(&c, -0.05), 1).unwrap(), first);
        assert_eq!(Controller::check(&c, ctl.path()), Ok(()));
    }

    #[test]
    fn load_in_place_checks_first() {
        let mut ctl = Controller::<512>::unarmed();
        let c = Config::default();
        assert_eq!(ctl.step(&aligned_pose(&c, -0.05), 1), Err(StepError::NoPath));
        let pts: std::vec::Vec<_> = PaperPath::default().build::<512>().unwrap().points().collect();
        assert!(matches!(ctl.load(c, &pts[..1]), Err(ControllerError::Path(PathError::TooFewPoints { len: 1 }))));
        ctl.load(c, &pts).unwrap();
        // The same bits as a controller built the ordinary way.
        let mut built = controller(Method::Precise);
        for k in 1..20u64 {
            let pose = aligned_pose(&c, -0.06 + k as f32 * 1e-3);
            assert_eq!(ctl.step(&pose, k), built.step(&pose, k));
        }
        // A configuration the path does not suit is refused and changes nothing.
        let fast = Config { v_tissue_m_s: 0.05, ..c };
        assert!(matches!(ctl.set_config(fast), Err(ControllerError::StepTooLongForPath { .. })));
        assert_eq!(ctl.config(), &c);
        assert!(matches!(ctl.load(fast, &pts), Err(ControllerError::StepTooLongForPath { .. })));
        assert_eq!(ctl.path().len(), pts.len());
    }

    #[test]
    fn deterministic() {
        let run = || {
            let mut ctl = controller(Method::Precise);
            let c = *ctl.config();
            let mut bits = std::vec::Vec::new();
            for k in 0..50u64 {
                let o = ctl.step(&aligned_pose(&c, -0.06 + k as f32 * 1e-3), k + 1).unwrap();
                bits.extend(o.twist_ee.to_vector6().iter().map(|x| x.to_bits()));
            }
            bits
        };
        assert_eq!(run(), run());
    }
}
