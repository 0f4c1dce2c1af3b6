//! The closed loop: robot → tracker (samples, noise, latency) → measured pose (f32,
//! validated) → controller → twist → robot, in lockstep, one period at a time.
//! Simulated time only: the loop runs as fast as the machine allows and gives the same
//! bits on every run with the same seed.
//!
//! Within a period the robot moves from one tracker sample instant to the next, so
//! every sample is the true pose at its own instant. The metrics always use the true
//! pose at the control instants; the measured-versus-true difference is reported too.

use std::hash::Hasher;

use fnv::FnvHasher;
use serde::Serialize;

use controller_core::{Controller, ControllerError, Method, Phase, Pose, Twist};
use nalgebra::{UnitQuaternion, Vector3};
use protocol::PoseMsg;

use crate::closed_loop::dice::SeededDice;
use crate::closed_loop::metrics::{Continuous, PathShapes, PathTruth, Stats, Summary, TwistChange, TwistChangeMax};
use crate::closed_loop::progress::Progress;
use crate::plant::robot::{Robot, RobotPose};
use crate::plant::tracker::{Sample, Tracker};
use crate::scenarios::names::Named;
use crate::scenarios::paths::{PATH_CAPACITY, PathSpecError};
use crate::scenarios::scenario::Scenario;
use rcm_host::faults::{FaultCounts, Faulty};
use rcm_host::session::{LinkKind, Session, SessionError, configure_message};

/// Everything a run measured. Errors in mm, times in s.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Scenario name.
    pub scenario: String,
    /// `paper` or `precise`.
    pub method: &'static str,
    /// `direct`, `serial`, `can` or `canfd`.
    pub link: &'static str,
    /// Seed of the tracker's noise.
    pub seed: u64,
    /// `line-helix`, `polyline` or `waypoints`.
    pub path_kind: &'static str,
    /// Control period, s.
    pub ts: f64,
    /// Tissue speed, m/s.
    pub v_tissue: f64,
    /// Periods spent in the approach phase.
    pub approach_steps: u64,
    /// Periods spent in the insertion phase (until Done).
    pub insertion_steps: u64,
    /// Whether the controller reached the end of the path (phase Done).
    pub reached_end: bool,
    /// Insertion samples in the statistics window (tip past R, before the end).
    pub insertion_samples: u64,
    /// RCM error (R to the true tool axis) over the insertion window, mm.
    pub rcm_error_mm: Summary,
    /// Tip to the sampled path over the insertion window, mm.
    pub path_error_mm: Summary,
    /// Tip to the continuous curve over the insertion window, mm.
    pub path_error_true_mm: Summary,
    /// RCM error over the approach, mm.
    pub approach_rcm_error_mm: Summary,
    /// Tip to R over the approach, mm.
    pub approach_tip_to_incision_mm: Summary,
    /// Periods whose twist was scaled down to the velocity limits.
    pub saturated_steps: u64,
    /// Command smoothness: the largest change of the commanded twist between two
    /// consecutive insertion periods, and per second (see [`TwistChange`]).
    pub twist_change_max: TwistChange,
    /// Measured minus true position of E at the control instants (what the controller
    /// was given against where the robot was), whole run, mm.
    pub measured_vs_true_position_mm: Summary,
    /// The same for the orientation: the angle between them, whole run, mrad.
    pub measured_vs_true_rotation_mrad: Summary,
    /// Tracker samples lost to dropouts.
    pub tracker_samples_lost: u64,
    /// Tracker samples that were outliers.
    pub tracker_outliers: u64,
    /// Messages the link lost, damaged or duplicated, per direction (each recovered by a
    /// re-send).
    pub link_faults: FaultCounts,
    /// FNV-1a 64 of the little-endian bits of every commanded twist `[v; ω]`, in order.
    pub twist_digest: String,
    /// The bits of every commanded twist `[v; ω]`, in order (for comparing runs step by
    /// step; not in the JSON report).
    #[serde(skip)]
    pub twist_bits: Vec<[u32; 6]>,
    /// Why the run stopped early on a fault (the controller or the device refused to
    /// go on), if it did.
    pub fault: Option<String>,
    /// Why the run was ended for making no progress, if it was (none for
    /// [`stall_after_s`](crate::scenarios::scenario::Scenario::stall_after_s)).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stalled: Option<String>,
    /// How the run ended: `reached` (the end of the path, or the retraction asked for
    /// done), `unfinished` (out of `max_duration_s`), `stalled`, or `fault`.
    pub outcome: Outcome,
    /// The retraction, if the run asked for one (`retract_at_s`) or the device took it
    /// as a failsafe action.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retraction: Option<RetractionReport>,
    /// The failsafe actions the device reported, in order (`"12.30 s: TrackingLost ->
    /// Retract"`); in process there are none (the ladder is the firmware's).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub failsafes: Vec<String>,
}

/// What the retraction did, against the true pose and R.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RetractionReport {
    /// When it was asked for, s.
    pub requested_at_s: f64,
    /// Control periods in the retraction phase.
    pub steps: u64,
    /// Whether it ended (the tip outside R by the clearance).
    pub retracted: bool,
    /// R to the tool axis during the retraction, mm.
    pub rcm_error_mm: Summary,
    /// How far the tip ended outside R along the tool axis, m (negative: inside).
    pub tip_outside_m: f64,
}

/// Why a scenario could not start.
#[derive(Debug, Clone, PartialEq)]
pub enum SimError {
    /// The scenario's path is invalid.
    Path(PathSpecError),
    /// The controller refused the configuration or the path.
    Controller(ControllerError),
    /// The firmware refused the session.
    Session(SessionError),
    /// The session could not be opened over a link with injected faults.
    Open {
        /// Why.
        error: SessionError,
        /// What the link's faults had done by then.
        link_faults: FaultCounts,
    },
}

impl std::fmt::Display for SimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Path(e) => write!(f, "invalid path: {e}"),
            Self::Controller(e) => write!(f, "{e}"),
            Self::Session(e) => write!(f, "{e}"),
            Self::Open { error, .. } => write!(f, "opening the session: {error}"),
        }
    }
}

/// One period's answer, whichever way it was computed.
pub(crate) struct StepOutcome {
    /// The commanded twist.
    pub twist: Twist,
    /// The controller's phase.
    pub phase: Phase,
    /// Whether the velocity limits scaled it.
    pub saturated: bool,
    /// Its cost on the device (0 in process).
    pub step_cycles: u32,
    /// The arc length the controller reached along the path, m (`None`: a held step).
    pub arc_length_m: Option<f32>,
}

/// How a run ended. A script reads it from `--json`; the CLI's exit status says the
/// same (0 reached, 3 unfinished or stalled, 4 fault).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// The end of the path, or, when the run asked for one, the retraction done.
    Reached,
    /// Out of `max_duration_s` before the end.
    Unfinished,
    /// No progress for [`stall_after_s`](crate::scenarios::scenario::Scenario::stall_after_s).
    Stalled,
    /// The controller or the device refused to go on.
    Fault,
}

impl Outcome {
    /// The name `--json` gives it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Reached => "reached",
            Self::Unfinished => "unfinished",
            Self::Stalled => "stalled",
            Self::Fault => "fault",
        }
    }

    fn of(reached_end: bool, retraction: Option<&RetractionReport>, stalled: bool, fault: bool) -> Self {
        if fault {
            Self::Fault
        } else if stalled {
            Self::Stalled
        } else if retraction.map_or(reached_end, |r| r.retracted) {
            Self::Reached
        } else {
            Self::Unfinished
        }
    }
}

/// Ends a run that makes no progress: in the approach the true tip must come closer to
/// the true R, in insertion the controller's arc length must grow, each by more than
/// [`StallWatch::QUANTUM_M`] within `window_s` of simulated time. Other phases, holds
/// and the scenario's own pauses restart the clock (they do not advance by design).
pub(crate) struct StallWatch {
    window_s: f64,
    phase: Option<Phase>,
    best: f64,
    since_s: f64,
}

impl StallWatch {
    /// Progress smaller than this is rounding, m.
    pub const QUANTUM_M: f64 = 1e-7;

    pub(crate) fn new(window_s: f64) -> Self {
        Self { window_s, phase: None, best: f64::NEG_INFINITY, since_s: 0.0 }
    }

    /// Restarts the clock at `t_s` (nothing is expected to advance now).
    pub(crate) fn hold(&mut self, t_s: f64) {
        self.phase = None;
        self.since_s = t_s;
    }

    /// A period at `t_s` in `phase` with `progress` (larger is further: minus the tip's
    /// distance to R in the approach, the arc length in insertion). Returns why the run
    /// is stalled, if it is.
    pub(crate) fn update(&mut self, t_s: f64, phase: Phase, progress: Option<f64>) -> Option<String> {
        let Some(p) = progress.filter(|_| matches!(phase, Phase::Approach | Phase::Insertion)) else {
            self.hold(t_s);
            return None;
        };
        if self.phase != Some(phase) || p > self.best + Self::QUANTUM_M {
            self.phase = Some(phase);
            self.best = p;
            self.since_s = t_s;
            return None;
        }
        (t_s - self.since_s > self.window_s).then(|| {
            let what = match phase {
                Phase::Approach => "the tip came no closer to R",
                _ => "the arc length along the path did not grow",
            };
            format!(
                "stalled at {t_s:.2} s: {what} by more than {:e} m in {} s (stall_after_s)",
                Self::QUANTUM_M,
                self.window_s
            )
        })
    }
}

/// The controller under test: in process, or the firmware behind a link.
enum Stepper {
    Direct(Box<Controller<PATH_CAPACITY>>),
    Link(Box<Session>),
}

impl Stepper {
    /// `incision_age_us`: the age of the sample's R reading, µs. A device's failsafe
    /// reports go to `failsafes`; a held step keeps `last_phase`.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        sample: &Sample,
        seq: u32,
        t_us: u64,
        age_us: u32,
        incision_age_us: u32,
        last_phase: &Phase,
        failsafes: &mut Vec<String>,
    ) -> Result<StepOutcome, String> {
        match self {
            Self::Direct(ctl) => {
                let measured = Pose::from_raw(sample.position_m, sample.orientation_wxyz)
                    .map_err(|e| format!("pose refused: {e}"))?;
                let incision = sample.incision_m.map(|r| controller_core::IncisionObservation {
                    position_world_m: r.into(),
                    age_us: incision_age_us,
                });
                let out = ctl
                    .step_observed(&measured, t_us, age_us, incision.as_ref())
                    .map_err(|e| format!("step {seq} refused: {e}"))?;
                Ok(StepOutcome {
                    twist: out.twist_ee,
                    phase: out.phase,
                    saturated: out.telemetry.saturated,
                    step_cycles: 0,
                    arc_length_m: Some(out.telemetry.arc_length_m),
                })
            }
            Self::Link(session) => {
                let msg = pose_msg(sample, seq, t_us, age_us, incision_age_us);
                // A pose or a reply lost or damaged on the link: the session sends the
                // pose again, and the device answers with the replies it already sent.
                let reply = session.pose_with_telemetry(msg).map_err(|e| format!("step {seq}: {e}"))?;
                // A held step (a stale pose, a refused one) and the failsafe actions the
                // device takes are answered with a zero twist: the robot holds.
                let held = |m: &protocol::DeviceMessage| {
                    matches!(
                        m,
                        protocol::DeviceMessage::Failsafe { .. }
                            | protocol::DeviceMessage::Nack {
                                what: protocol::What::Pose,
                                reason: protocol::NackReason::StalePose | protocol::NackReason::PoseRefused
                            }
                    )
                };
                for m in &reply.others {
                    if let protocol::DeviceMessage::Failsafe { trigger, action } = m {
                        failsafes.push(format!("{:.2} s: {trigger:?} -> {action:?}", t_us as f64 * 1e-6));
                    }
                }
                if let Some(other) = reply.others.iter().find(|m| !held(m)) {
                    return Err(format!("step {seq}: device answered {other:?}"));
                }
                let rcm_hold = protocol::DeviceMessage::Failsafe {
                    trigger: protocol::Trigger::RcmErrorLimit,
                    action: protocol::FailsafeAction::Hold,
                };
                if reply.others.contains(&rcm_hold) {
                    return Err(format!(
                        "step {seq}: the RCM error passed the device's limit; it holds, and only a Retract \
                         along the tool axis moves it"
                    ));
                }
                if !reply.others.is_empty() {
                    let twist = Twist { v_ee: reply.twist.v_ee.into(), w_ee: reply.twist.w_ee.into() };
                    return Ok(StepOutcome {
                        twist,
                        phase: *last_phase,
                        saturated: false,
                        step_cycles: 0,
                        arc_length_m: None,
                    });
                }
                let t = reply.telemetry.ok_or_else(|| format!("step {seq}: no telemetry"))?;
                let phase = match t.phase {
                    protocol::Phase::Approach => Phase::Approach,
                    protocol::Phase::Insertion => Phase::Insertion,
                    protocol::Phase::Done => Phase::Done,
                    protocol::Phase::Retraction => Phase::Retraction,
                    protocol::Phase::Retracted => Phase::Retracted,
                };
                let twist = Twist { v_ee: reply.twist.v_ee.into(), w_ee: reply.twist.w_ee.into() };
                Ok(StepOutcome {
                    twist,
                    phase,
                    saturated: t.saturated,
                    step_cycles: t.step_cycles,
                    arc_length_m: Some(t.s),
                })
            }
        }
    }

    /// A pause: `Stop` on a device, [`Controller::pause`] in process. With a fixed R
    /// the controller is not stepped meanwhile; with a moving one it is, at zero tissue
    /// speed (what the firmware does in `Paused`).
    fn pause(&mut self) -> Result<(), String> {
        match self {
            Self::Direct(ctl) => {
                ctl.pause();
                Ok(())
            }
            Self::Link(session) => session
                .request(&protocol::HostMessage::Stop, protocol::What::Stop)
                .map(|_| ())
                .map_err(|e| format!("Stop: {e}")),
        }
    }

    /// The resume after a pause: `Start` on a device; in process what the firmware
    /// does on that `Start`: [`Controller::unpause`] if the controller was stepped
    /// during the pause (`carried`), [`Controller::hold_still`] if the robot held still.
    fn resume(&mut self, carried: bool) -> Result<(), String> {
        match self {
            Self::Direct(ctl) => {
                if carried {
                    ctl.unpause();
                } else {
                    ctl.hold_still();
                }
                Ok(())
            }
            Self::Link(session) => session
                .request(&protocol::HostMessage::Start, protocol::What::Start)
                .map(|_| ())
                .map_err(|e| format!("Start after the pause: {e}")),
        }
    }

    /// A period of a silent host at `t_us`: the in-process device's clock moves on and
    /// it runs its timers; its failsafe reports go to `failsafes`. Any twist it sends
    /// must be zero (a silent host relays nothing to the robot, which holds still).
    fn silent(&mut self, t_us: u64, failsafes: &mut Vec<String>) -> Result<(), String> {
        let Self::Link(session) = self else {
            return Err("a link silence needs the firmware behind a link (not `--link direct`)".into());
        };
        if session.wire.state().is_none() {
            return Err("a link silence is simulated with the in-process firmware only".into());
        }
        session.wire.set_time(t_us);
        for m in session.wire.tick() {
            match m {
                protocol::DeviceMessage::Failsafe { trigger, action } => {
                    failsafes.push(format!("{:.2} s: {trigger:?} -> {action:?}", t_us as f64 * 1e-6));
                }
                protocol::DeviceMessage::Twist(t) if t.v_ee.iter().chain(&t.w_ee).any(|c| *c != 0.0) => {
                    return Err(format!(
                        "{:.2} s: the device commanded motion while the link was silent",
                        t_us as f64 * 1e-6
                    ));
                }
                protocol::DeviceMessage::Twist(_) => {}
                other => {
                    return Err(format!(
                        "{:.2} s: device sent {other:?} while the link was silent",
                        t_us as f64 * 1e-6
                    ));
                }
            }
        }
        Ok(())
    }

    /// Asks for the retraction.
    fn retract(&mut self) -> Result<(), String> {
        match self {
            Self::Direct(ctl) => {
                if ctl.retract() {
                    Ok(())
                } else {
                    Err(format!("retraction refused in phase {:?}", ctl.phase()))
                }
            }
            Self::Link(session) => session
                .request(&protocol::HostMessage::Retract, protocol::What::Retract)
                .map(|_| ())
                .map_err(|e| format!("Retract: {e}")),
        }
    }

    fn finish(self) -> Option<Session> {
        match self {
            Self::Link(mut session) => {
                let _ = session.wire.exchange(&protocol::HostMessage::Stop);
                Some(*session)
            }
            Self::Direct(_) => None,
        }
    }
}

/// What a run on a real or emulated device measured besides the errors.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DeviceFigures {
    /// Instructions (under QEMU `-icount shift=0`) or cycles (DWT on a board) per control
    /// step in the approach, as `Telemetry.step_cycles` reported them.
    pub step_cycles_approach: CountSummary,
    /// The same in insertion.
    pub step_cycles_insertion: CountSummary,
    /// Pose → twist round trips per second of wall time over the whole run.
    pub round_trips_per_s: f64,
}

/// Mean and max of a count.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct CountSummary {
    /// Mean.
    pub mean: f64,
    /// Maximum.
    pub max: f64,
}

impl std::error::Error for SimError {}

/// Runs a scenario to the end of the path (or to its duration limit, or a fault).
///
/// # Errors
/// [`SimError`] when the scenario's configuration or path is invalid.
pub fn run(scenario: &Scenario) -> Result<RunReport, SimError> {
    run_with(scenario, LinkKind::Direct)
}

/// Runs a scenario with the controller reached over `link`: in process (`Direct`) or
/// the firmware application over a virtual serial link or CAN bus.
///
/// # Errors
/// [`SimError`] when the configuration or path is invalid, or the firmware refuses the
/// session.
pub fn run_with(scenario: &Scenario, link: LinkKind) -> Result<RunReport, SimError> {
    simulate(scenario, link, false).map(|r| r.report)
}

/// The `Pose` a sample is sent as (over a link; in process the same values are stepped).
fn pose_msg(sample: &Sample, seq: u32, t_us: u64, age_us: u32, incision_age_us: u32) -> PoseMsg {
    let incision = sample.incision_m.map(|position_m| protocol::IncisionMsg { position_m, age_us: incision_age_us });
    PoseMsg { seq, t_us, age_us, position_m: sample.position_m, orientation_wxyz: sample.orientation_wxyz, incision }
}

/// A run's report and, if asked for, its time series.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The report.
    pub report: RunReport,
    /// One row per control period (empty unless recorded).
    pub rows: Vec<Row>,
    /// Every pose the controller was given and answered, in order, exactly as sent
    /// (empty unless recorded): replayed to a device, they give the report's
    /// `twist_digest` (lockstep twists depend on the poses only).
    pub poses: Vec<PoseMsg>,
    /// The controller's path points in the world frame, m (empty if insertion never
    /// began: the path is placed when it does).
    pub path_world_m: Vec<Vector3<f64>>,
}

/// One control period of a recorded run. World frame, SI units.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Row {
    /// Time, s.
    pub t_s: f64,
    /// `approach`, `insertion` or `done`.
    pub phase: &'static str,
    /// True position of E, m.
    pub true_position_m: [f64; 3],
    /// True orientation world ← E, `[w, x, y, z]`.
    pub true_orientation_wxyz: [f64; 4],
    /// Measured position of E sent to the controller, m.
    pub measured_position_m: [f64; 3],
    /// Measured orientation, `[w, x, y, z]`.
    pub measured_orientation_wxyz: [f64; 4],
    /// Age of the measurement, s.
    pub measured_age_s: f64,
    /// True tool tip, m.
    pub tip_m: [f64; 3],
    /// Distance from R to the true tool axis, m.
    pub rcm_error_m: f64,
    /// Tip to the sampled path (insertion), m; NaN in the approach.
    pub path_error_m: f64,
    /// Tip to R, m.
    pub tip_to_incision_m: f64,
    /// Commanded twist, E frame: v (m/s) then ω (rad/s).
    pub twist_ee: [f64; 6],
}

/// Runs a scenario over `link`, recording the time series if `record`.
///
/// # Errors
/// As [`run_with`].
pub fn simulate(scenario: &Scenario, link: LinkKind, record: bool) -> Result<RunOutput, SimError> {
    let points = scenario.path.points().map_err(SimError::Path)?;
    simulate_with_points(scenario, link, record, &points)
}

/// As [`simulate`], with the scenario's path points already made (`scenario.path.points()`,
/// which builds and checks the path): for many runs on one path, as a sweep's.
pub(crate) fn simulate_with_points(
    scenario: &Scenario,
    link: LinkKind,
    record: bool,
    points: &[Vector3<f32>],
) -> Result<RunOutput, SimError> {
    simulate_measuring(scenario, link, record, points, None, Measures::ALL)
}

/// As [`simulate_with_points`], computing `measures` only, against `shapes` if given
/// (`path_shapes(scenario, points)`, prepared once for many runs).
pub(crate) fn simulate_measuring(
    scenario: &Scenario,
    link: LinkKind,
    record: bool,
    points: &[Vector3<f32>],
    shapes: Option<&PathShapes>,
    measures: Measures,
) -> Result<RunOutput, SimError> {
    let config = scenario.config;
    let path = controller_core::Path::<PATH_CAPACITY>::from_points(points)
        .map_err(|e| SimError::Path(PathSpecError::Path(e)))?;
    Controller::check(&config, &path).map_err(SimError::Controller)?;
    let stepper = match link {
        LinkKind::Direct => Stepper::Direct(Box::new(Controller::new(config, path).map_err(SimError::Controller)?)),
        other => Stepper::Link(Box::new(
            Session::connect_with_key(other, scenario.device_clock, scenario.link_key.clone())
                .map_err(SimError::Session)?,
        )),
    };
    let shapes = shapes.cloned().unwrap_or_else(|| path_shapes(scenario, points));
    run_loop(scenario, stepper, link.name(), points, record, shapes, measures).map(|(out, _, _)| out)
}

/// Runs a scenario against a device already wired to `session` (the firmware binary
/// under QEMU, or a board): opens the session (hello, configure, upload, start), runs
/// the closed loop, stops. Returns the report, the device figures and the session (to
/// shut the device down).
///
/// # Errors
/// As [`run_with`].
pub fn run_on_device(
    scenario: &Scenario,
    session: Session,
    link_name: &'static str,
) -> Result<(RunReport, DeviceFigures, Session), SimError> {
    let points = scenario.path.points().map_err(SimError::Path)?;
    let path = controller_core::Path::<PATH_CAPACITY>::from_points(&points)
        .map_err(|e| SimError::Path(PathSpecError::Path(e)))?;
    Controller::check(&scenario.config, &path).map_err(SimError::Controller)?;
    let shapes = path_shapes(scenario, &points);
    let (out, figures, session) =
        run_loop(scenario, Stepper::Link(Box::new(session)), link_name, &points, false, shapes, Measures::ALL)?;
    match session {
        Some(s) => Ok((out.report, figures, s)),
        None => Err(SimError::Session(SessionError::NoAnswer { what: protocol::What::Stop })),
    }
}

fn run_loop(
    scenario: &Scenario,
    stepper: Stepper,
    link_name: &'static str,
    points: &[Vector3<f32>],
    record: bool,
    shapes: PathShapes,
    measures: Measures,
) -> Result<(RunOutput, DeviceFigures, Option<Session>), SimError> {
    let config = scenario.config;
    // The link's faults, between host and device from the first `Hello` on (the boot's
    // `Ready` has been read), on every message in both directions.
    let (mut stepper, fault_counts) = match stepper {
        Stepper::Link(session) if !scenario.link_faults.is_none() => {
            let serial = !matches!(link_name, "can" | "canfd");
            let mut counts = None;
            let session = session.map_wire(|wire| {
                let dice = Box::new(SeededDice::new(scenario.seed));
                let (faulty, c) = Faulty::new(wire, scenario.link_faults, serial, dice);
                counts = Some(c);
                Box::new(faulty)
            });
            (Stepper::Link(Box::new(session)), counts)
        }
        other => (other, None),
    };
    if let Stepper::Link(session) = &mut stepper {
        session.retries = scenario.link_faults.retries;
        let configure = configure_message(&config, &scenario.supervision);
        if let Err(e) = session.open(&configure, points) {
            // Over a faulty link, what the link did before the session failed is part of
            // the answer.
            return Err(match &fault_counts {
                Some(c) => SimError::Open { error: e, link_faults: c.get() },
                None => SimError::Session(e),
            });
        }
    }
    let started = std::time::Instant::now();
    let mut robot = Robot::with_model(scenario.initial_pose, scenario.robot);
    let mut tracker = Tracker::new(scenario.tracker, scenario.seed);
    tracker.prime(robot.pose(), |t| scenario.incision_seen(t));
    tracker.blackout_s = scenario.tracking_gap.map(|(at, d)| (at, at + d));
    let incision_extra_us = scenario.incision_extra_age_us();
    let ts = f64::from(config.period_s);
    let max_steps = (scenario.max_duration_s / ts).ceil() as u64;
    let mut rec = Recorder::with(scenario, shapes, record, measures);
    let mut poses = Vec::new();

    let mut stall = StallWatch::new(scenario.stall_after_s);
    let mut paused = false;
    // With a moving R a paused device keeps stepping (the tool stays with R).
    let stepped_in_pause = config.incision.is_some();
    let mut last_phase = Phase::Approach;
    let mut progress = Progress::for_run();
    for k in 0..max_steps {
        let pose = *robot.pose();
        let t_s = k as f64 * ts;
        let t_us = (t_s * 1e6).round() as u64;
        let seq = u32::try_from(k + 1).unwrap_or(u32::MAX);
        // A pause: with a fixed R no pose is sent and the robot is told to hold still (the
        // tracker goes on); with a moving R the poses go on, stepped at zero tissue speed.
        if let Some((at_s, duration_s)) = scenario.pause {
            let now_paused = t_s + 0.5 * ts >= at_s && t_s + 0.5 * ts < at_s + duration_s;
            let change = if now_paused && !paused {
                stepper.pause()
            } else if !now_paused && paused {
                stepper.resume(stepped_in_pause)
            } else {
                Ok(())
            };
            if let Err(e) = change {
                rec.fault = Some(e);
                break;
            }
            paused = now_paused;
            if paused {
                stall.hold(t_s);
            }
            if paused && !stepped_in_pause {
                robot.command(&controller_core::Twist::ZERO);
                through_the_period(&mut robot, &mut tracker, scenario, t_s, ts);
                continue;
            }
        }
        // A silent host: nothing sent, the robot holds still, the device's timers run.
        if let Some((at_s, duration_s)) = scenario.link_silence
            && t_s + 0.5 * ts >= at_s
            && t_s + 0.5 * ts < at_s + duration_s
        {
            if let Err(e) = stepper.silent(t_us, &mut rec.failsafes) {
                rec.fault = Some(e);
                break;
            }
            stall.hold(t_s);
            robot.command(&controller_core::Twist::ZERO);
            through_the_period(&mut robot, &mut tracker, scenario, t_s, ts);
            continue;
        }
        let Some(sample) = tracker.newest(t_s, &pose, scenario.incision_seen(t_s)) else {
            rec.fault = Some(format!("step {seq}: no tracker sample has arrived"));
            break;
        };
        let age_s = (t_s - sample.t_s).max(0.0);
        let age_us = u32::try_from((age_s * 1e6).round() as u64).unwrap_or(u32::MAX);
        let incision_age_us = age_us.saturating_add(incision_extra_us);
        let out = match stepper.step(&sample, seq, t_us, age_us, incision_age_us, &last_phase, &mut rec.failsafes) {
            Ok(o) => o,
            Err(e) => {
                rec.fault = Some(e);
                break;
            }
        };
        if record {
            poses.push(pose_msg(&sample, seq, t_us, age_us, incision_age_us));
        }
        last_phase = out.phase;
        let arc_m = out.arc_length_m.filter(|_| out.phase != Phase::Approach).map(f64::from);
        progress.update(t_s, scenario.max_duration_s, phase_name(out.phase), arc_m);
        rec.observe(t_s, &out, &pose, Some((&sample, age_s)));
        let progress = match out.phase {
            Phase::Approach => {
                Some(-(pose.tip_world(f64::from(config.tool_length_m)) - scenario.incision_at(t_s)).norm())
            }
            _ => out.arc_length_m.map(f64::from),
        };
        if let Some(why) = stall.update(t_s, out.phase, progress) {
            rec.stalled = Some(why);
            break;
        }
        if rec.retracted() {
            break;
        }
        // The retraction, when the scenario asks for it, or right after the end of the
        // path if that comes first.
        if let Some(at_s) = scenario.retract_at_s
            && !rec.retraction_requested()
            && (t_s + 0.5 * ts >= at_s || rec.reached_end)
        {
            rec.request_retraction(t_s);
            if let Err(e) = stepper.retract() {
                rec.fault = Some(e);
                break;
            }
        } else if rec.reached_end && scenario.retract_at_s.is_none() {
            break;
        }
        robot.command(&out.twist);
        through_the_period(&mut robot, &mut tracker, scenario, t_s, ts);
    }
    progress.finish();
    let elapsed = started.elapsed().as_secs_f64();
    let session = stepper.finish();
    let figures = rec.figures(elapsed);
    let (report, rows, path_world_m) =
        rec.finish(link_name, &tracker, fault_counts.map(|c| c.get()).unwrap_or_default());
    Ok((RunOutput { report, rows, poses, path_world_m }, figures, session))
}

/// Through one period from `t_s` (`ts` long) under the robot's current command: the
/// robot moves to each tracker sample instant in turn, and the tracker takes its sample.
fn through_the_period(robot: &mut Robot, tracker: &mut Tracker, scenario: &Scenario, t_s: f64, ts: f64) {
    let mut offset = 0.0;
    for t_sample in tracker.due_in(t_s, t_s + ts) {
        let o = t_sample - t_s;
        robot.advance(o - offset);
        offset = o;
        tracker.take(t_sample, robot.pose(), scenario.incision_seen(t_sample));
    }
    robot.advance(ts - offset);
}

/// What a run measures, one control period at a time: the digest of the commanded
/// twists, the errors of the true pose against R and the path, the step costs. Shared by
/// the lockstep loop and the real-time (free-running) host-in-the-loop.
pub(crate) struct Recorder {
    scenario_name: String,
    method: Method,
    seed: u64,
    path_kind: &'static str,
    ts: f64,
    v_tissue: f64,
    /// The nominal incision point, world, m.
    r: Vector3<f64>,
    /// How it moves (`None`: it does not).
    incision_motion: Option<crate::plant::incision_motion::IncisionMotion>,
    /// R − R₀ when the ground truth's frame was fixed (insertion began), m.
    truth_offset: Vector3<f64>,
    tool: f64,
    /// The path the metrics measure against, until insertion places it ([`PathTruth`]).
    shapes: Option<PathShapes>,
    record: bool,
    measures: Measures,
    digest: FnvHasher,
    twist_bits: Vec<[u32; 6]>,
    approach_steps: u64,
    insertion_steps: u64,
    saturated_steps: u64,
    twist_change: TwistChangeMax,
    rcm: Stats,
    path_err: Stats,
    path_true: Stats,
    app_rcm: Stats,
    app_tip: Stats,
    meas_pos: Stats,
    meas_rot: Stats,
    cycles_app: Stats,
    cycles_ins: Stats,
    retraction: Option<RetractionReport>,
    retract_rcm: Stats,
    /// What the device reported of its failsafe ladder.
    pub failsafes: Vec<String>,
    truth: Option<PathTruth>,
    rows: Vec<Row>,
    /// Whether the controller reached the end of the path.
    pub reached_end: bool,
    /// Why the run stopped early.
    pub fault: Option<String>,
    /// Why the run was ended for making no progress.
    pub stalled: Option<String>,
}

impl Recorder {
    pub(crate) fn new(scenario: &Scenario, points: &[Vector3<f32>], record: bool) -> Self {
        Self::with(scenario, path_shapes(scenario, points), record, Measures::ALL)
    }

    /// As [`Recorder::new`], with the path already prepared (`path_shapes(scenario,
    /// points)`), computing `measures` only.
    pub(crate) fn with(scenario: &Scenario, shapes: PathShapes, record: bool, measures: Measures) -> Self {
        let config = scenario.config;
        Self {
            scenario_name: scenario.name.clone(),
            method: config.method,
            seed: scenario.seed,
            path_kind: scenario.path.kind(),
            ts: f64::from(config.period_s),
            v_tissue: f64::from(config.v_tissue_m_s),
            r: scenario.incision_point(),
            incision_motion: scenario.incision_motion.clone(),
            truth_offset: Vector3::zeros(),
            tool: f64::from(config.tool_length_m),
            shapes: Some(shapes),
            record,
            measures,
            digest: FnvHasher::default(),
            twist_bits: Vec::new(),
            approach_steps: 0,
            insertion_steps: 0,
            saturated_steps: 0,
            twist_change: TwistChangeMax::default(),
            rcm: Stats::default(),
            path_err: Stats::default(),
            path_true: Stats::default(),
            app_rcm: Stats::default(),
            app_tip: Stats::default(),
            meas_pos: Stats::default(),
            meas_rot: Stats::default(),
            cycles_app: Stats::default(),
            cycles_ins: Stats::default(),
            retraction: None,
            retract_rcm: Stats::default(),
            failsafes: Vec::new(),
            truth: None,
            rows: Vec::new(),
            reached_end: false,
            fault: None,
            stalled: None,
        }
    }

    /// One period at `t_s`: its outcome, the true pose then, and the measurement the
    /// controller was given with its age (s), if the host knows which one it was.
    pub(crate) fn observe(&mut self, t_s: f64, out: &StepOutcome, pose: &RobotPose, measured: Option<(&Sample, f64)>) {
        let all = self.measures.all;
        let (v, w) = (out.twist.v_ee, out.twist.w_ee);
        if all {
            for c in out.twist.v_ee.iter().chain(out.twist.w_ee.iter()) {
                self.digest.write(&c.to_le_bytes());
            }
            self.twist_bits.push([v.x, v.y, v.z, w.x, w.y, w.z].map(f32::to_bits));
            match out.phase {
                Phase::Approach => self.cycles_app.push(f64::from(out.step_cycles)),
                Phase::Insertion | Phase::Retraction => self.cycles_ins.push(f64::from(out.step_cycles)),
                Phase::Done | Phase::Retracted => {}
            }
        }
        self.saturated_steps += u64::from(out.saturated);
        if self.measures.twist_change {
            self.twist_change.push(v.into(), w.into(), out.phase == Phase::Insertion);
        }
        let measured = measured.filter(|_| all || self.record).map(|(sample, age_s)| {
            let position = Vector3::from(sample.position_m).cast::<f64>();
            let [qw, qx, qy, qz] = sample.orientation_wxyz.map(f64::from);
            if all {
                let orientation = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(qw, qx, qy, qz));
                self.meas_pos.push((position - pose.position_world_m).norm());
                self.meas_rot.push(orientation.angle_to(&pose.orientation_world));
            }
            (position, [qw, qx, qy, qz], age_s)
        });
        // Against the true R at this instant; the path moves with it (a frame that
        // translates with R), so the tip is measured in that frame.
        let r_offset = self.incision_motion.as_ref().map_or_else(Vector3::zeros, |m| m.offset_at(t_s));
        let r = self.r + r_offset;
        let axis = pose.tool_axis_world();
        let rcm_m = crate::closed_loop::metrics::distance_to_line(&r, &pose.position_world_m, &axis);
        let tip = pose.position_world_m + axis * self.tool;
        let mut path_error_m = f64::NAN;
        match out.phase {
            Phase::Approach => {
                self.approach_steps += 1;
                if all {
                    self.app_rcm.push(rcm_m);
                    self.app_tip.push((tip - r).norm());
                }
            }
            Phase::Insertion => {
                self.insertion_steps += 1;
                if self.truth.is_none() {
                    self.truth_offset = r_offset;
                }
                let shapes = &mut self.shapes;
                let truth = self.truth.get_or_insert_with(|| {
                    let shapes = shapes.take().unwrap_or_else(|| unreachable!("the path is placed once"));
                    PathTruth::placed(r, pose.rotation(), shapes)
                });
                // The tip where it would be had R not moved since the frame was fixed.
                let tip = tip - (r_offset - self.truth_offset);
                // Depth and distance with the tip taken to the insertion frame once.
                let e = truth.errors(&tip);
                path_error_m = e.sampled;
                if e.depth > 0.0 {
                    self.rcm.push(rcm_m);
                    self.path_err.push(e.sampled);
                    if self.measures.continuous {
                        self.path_true.push(truth.distance_continuous_of(&e));
                    }
                }
            }
            Phase::Done => self.reached_end = true,
            Phase::Retraction | Phase::Retracted => {
                // The tip outside R along the tool axis (y points from E to the tip).
                let outside_m = (r - tip).dot(&axis);
                if self.retraction.is_none() {
                    // Taken by the device itself (a failsafe action).
                    self.request_retraction(t_s);
                }
                if let Some(ret) = &mut self.retraction {
                    if out.phase == Phase::Retraction {
                        ret.steps += 1;
                        self.retract_rcm.push(rcm_m);
                    }
                    ret.retracted = out.phase == Phase::Retracted;
                    ret.tip_outside_m = outside_m;
                }
            }
        }
        if self.record {
            let q = pose.orientation_world.quaternion();
            let v = out.twist.v_ee.cast::<f64>();
            let w = out.twist.w_ee.cast::<f64>();
            let (measured_position_m, measured_orientation_wxyz, measured_age_s) =
                measured.map_or(([f64::NAN; 3], [f64::NAN; 4], f64::NAN), |(p, q, a)| (p.into(), q, a));
            self.rows.push(Row {
                t_s,
                phase: phase_name(out.phase),
                true_position_m: pose.position_world_m.into(),
                true_orientation_wxyz: [q.w, q.i, q.j, q.k],
                measured_position_m,
                measured_orientation_wxyz,
                measured_age_s,
                tip_m: tip.into(),
                rcm_error_m: rcm_m,
                path_error_m,
                tip_to_incision_m: (tip - r).norm(),
                twist_ee: [v.x, v.y, v.z, w.x, w.y, w.z],
            });
        }
    }

    /// Whether the retraction has been asked for.
    pub(crate) fn retraction_requested(&self) -> bool {
        self.retraction.is_some()
    }

    /// The retraction was asked for at `t_s`.
    pub(crate) fn request_retraction(&mut self, t_s: f64) {
        self.retraction = Some(RetractionReport {
            requested_at_s: t_s,
            steps: 0,
            retracted: false,
            rcm_error_mm: Stats::default().summary(1e3),
            tip_outside_m: f64::NAN,
        });
    }

    /// Whether the retraction has ended (the run is over).
    pub(crate) fn retracted(&self) -> bool {
        self.retraction.as_ref().is_some_and(|r| r.retracted)
    }

    /// Step costs, and round trips per second over `elapsed_s` of wall time.
    pub(crate) fn figures(&self, elapsed_s: f64) -> DeviceFigures {
        let steps = self.approach_steps + self.insertion_steps + u64::from(self.reached_end);
        let count = |s: &Stats| {
            let m = s.summary(1.0);
            CountSummary { mean: m.mean, max: m.max }
        };
        DeviceFigures {
            step_cycles_approach: count(&self.cycles_app),
            step_cycles_insertion: count(&self.cycles_ins),
            round_trips_per_s: if elapsed_s > 0.0 { steps as f64 / elapsed_s } else { 0.0 },
        }
    }

    /// The report, the recorded rows and the path in the world frame.
    pub(crate) fn finish(
        self,
        link_name: &'static str,
        tracker: &Tracker,
        link_faults: FaultCounts,
    ) -> (RunReport, Vec<Row>, Vec<Vector3<f64>>) {
        let all = self.measures.all;
        let report = RunReport {
            scenario: self.scenario_name,
            method: self.method.name(),
            link: link_name,
            seed: self.seed,
            path_kind: self.path_kind,
            ts: self.ts,
            v_tissue: self.v_tissue,
            approach_steps: self.approach_steps,
            insertion_steps: self.insertion_steps,
            reached_end: self.reached_end,
            insertion_samples: self.rcm.count(),
            rcm_error_mm: self.rcm.summary(1e3),
            path_error_mm: self.path_err.summary(1e3),
            path_error_true_mm: self.path_true.summary(1e3),
            approach_rcm_error_mm: self.app_rcm.summary(1e3),
            approach_tip_to_incision_mm: self.app_tip.summary(1e3),
            saturated_steps: self.saturated_steps,
            twist_change_max: self.twist_change.summary(self.ts),
            measured_vs_true_position_mm: self.meas_pos.summary(1e3),
            measured_vs_true_rotation_mrad: self.meas_rot.summary(1e3),
            tracker_samples_lost: tracker.lost,
            tracker_outliers: tracker.outliers,
            link_faults,
            twist_digest: if all { format!("{:016x}", self.digest.finish()) } else { String::new() },
            twist_bits: self.twist_bits,
            outcome: Outcome::of(
                self.reached_end,
                self.retraction.as_ref(),
                self.stalled.is_some(),
                self.fault.is_some(),
            ),
            fault: self.fault,
            stalled: self.stalled,
            retraction: self.retraction.map(|r| RetractionReport { rcm_error_mm: self.retract_rcm.summary(1e3), ..r }),
            failsafes: self.failsafes,
        };
        // The path in the world (every point of the dense curve placed): for plots and
        // the CSV, not in a sweep's cells.
        let path_world_m = self.truth.filter(|_| all || self.record).map(|t| t.path_world()).unwrap_or_default();
        (report, self.rows, path_world_m)
    }
}

/// Which of a [`RunReport`]'s measures a run computes. [`run`] and [`simulate`] compute
/// them all. A sweep reads only its metric and what a cell's status needs (the RCM and
/// path-error statistics, the steps, whether the end was reached, the fault), so it
/// skips the rest, some two thirds of the metrics' cost per period: a field not computed
/// keeps its empty value (zero summaries, an empty digest, no twist bits, and no
/// `path_world_m` unless recorded). What is computed is computed by the same operations,
/// so it has the same bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Measures {
    /// Everything else: the digest and bits of the commanded twists, the measured
    /// against the true pose, the approach's errors, the step costs.
    pub all: bool,
    /// The tip's error to the continuous curve (`path_error_true_mm`).
    pub continuous: bool,
    /// The command smoothness (`twist_change_max`).
    pub twist_change: bool,
}

impl Measures {
    /// The whole report.
    pub(crate) const ALL: Self = Self { all: true, continuous: true, twist_change: true };
}

/// The path a run's metrics measure against ([`PathShapes`]): the points the controller
/// follows ([`followed_points`]) and the continuous curve of the scenario's path.
pub(crate) fn path_shapes(scenario: &Scenario, points: &[Vector3<f32>]) -> PathShapes {
    let continuous = match scenario.path.line_helix() {
        Some(p) => Continuous::LineHelix(p),
        None => Continuous::Polyline(scenario.path.continuous().unwrap_or_default()),
    };
    PathShapes::new(followed_points(&scenario.config, points).into_iter(), continuous)
}

/// Sub-samples per segment of a smooth path for the metrics: the chord error of the
/// dense polyline is `(Δs/16)²/(8ρ)`, 2.4e-8 mm on the default path's helix.
const CURVE_SUBSAMPLES: usize = 16;

/// The path the controller follows, as points the metrics measure against: the
/// uploaded points for a polyline, the controller's own curve sampled densely (f32, as
/// the device evaluates it) when the precise method follows a smooth path.
fn followed_points(config: &controller_core::Config, points: &[Vector3<f32>]) -> Vec<Vector3<f32>> {
    let shape = controller_core::controller::followed_shape(config);
    let Ok(mut path) = controller_core::Path::<PATH_CAPACITY>::from_points(points) else {
        return points.to_vec();
    };
    if shape == controller_core::PathShape::Polyline {
        return points.to_vec();
    }
    path.reshape(shape);
    let mut dense = Vec::with_capacity(path.segment_count() * CURVE_SUBSAMPLES + 1);
    for k in 0..path.segment_count() {
        for i in 0..CURVE_SUBSAMPLES {
            dense.extend(path.point_on_segment(k, i as f32 / CURVE_SUBSAMPLES as f32));
        }
    }
    dense.push(path.end());
    dense
}

/// The CSV name of a phase.
#[must_use]
pub fn phase_name(p: Phase) -> &'static str {
    match p {
        Phase::Approach => "approach",
        Phase::Insertion => "insertion",
        Phase::Done => "done",
        Phase::Retraction => "retraction",
        Phase::Retracted => "retracted",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(v: [f32; 3], w: [f32; 3], phase: Phase) -> StepOutcome {
        StepOutcome {
            twist: Twist { v_ee: v.into(), w_ee: w.into() },
            phase,
            saturated: false,
            step_cycles: 0,
            arc_length_m: None,
        }
    }

    /// What a sweep's cell computes (its metric and status, against a path prepared once)
    /// has the bits of the whole report, on the default scenario and a noisy tracker,
    /// at several tissue speeds.
    #[test]
    fn a_sweep_cell_measures_what_a_full_run_reports() {
        for name in ["paper", "noisy-tracker"] {
            let base = Scenario::built_in(name).unwrap();
            let points = base.path.points().unwrap();
            let shapes = path_shapes(&base, &points);
            for v in [0.0005, 0.004, 0.01] {
                let mut s = base.clone();
                s.config.v_tissue_m_s = v;
                let full = simulate_with_points(&s, LinkKind::Direct, false, &points).unwrap().report;
                for (continuous, twist_change) in [(false, false), (true, false), (false, true)] {
                    let measures = Measures { all: false, continuous, twist_change };
                    let cell = simulate_measuring(&s, LinkKind::Direct, false, &points, Some(&shapes), measures)
                        .unwrap()
                        .report;
                    let bits = |m: &Summary| [m.mean, m.std, m.rms, m.max].map(f64::to_bits);
                    assert_eq!(
                        (cell.approach_steps, cell.insertion_steps),
                        (full.approach_steps, full.insertion_steps)
                    );
                    assert_eq!(
                        (cell.reached_end, &cell.fault, cell.outcome),
                        (full.reached_end, &full.fault, full.outcome)
                    );
                    assert_eq!(bits(&cell.rcm_error_mm), bits(&full.rcm_error_mm), "{name} {v}");
                    assert_eq!(bits(&cell.path_error_mm), bits(&full.path_error_mm), "{name} {v}");
                    if continuous {
                        assert_eq!(bits(&cell.path_error_true_mm), bits(&full.path_error_true_mm), "{name} {v}");
                    }
                    if twist_change {
                        assert_eq!(cell.twist_change_max, full.twist_change_max, "{name} {v}");
                    }
                }
            }
        }
    }

    /// The twist change counts only pairs of consecutive insertion periods: not the
    /// approach, not the phase switch (its predecessor is an approach period), not Done.
    #[test]
    fn twist_change_max_on_a_hand_made_sequence() {
        let scenario = Scenario::paper();
        let pose = scenario.initial_pose;
        let mut rec = Recorder::new(&scenario, &scenario.path.points().unwrap(), false);
        let big = [9.0, -9.0, 9.0];
        let seq = [
            outcome([0.0; 3], [0.0; 3], Phase::Approach),
            outcome(big, big, Phase::Approach), // approach to approach: not counted
            outcome([1.0, 0.0, 0.0], [0.0; 3], Phase::Insertion), // the switch: not counted
            outcome([1.0, 0.75, 1.0], [0.0; 3], Phase::Insertion), // |Δv| = 1.25
            outcome([1.0, 0.75, 1.0], [0.0, 0.5, 0.0], Phase::Insertion), // |Δω| = 0.5
            outcome([1.0, 0.5, 1.0], [0.0, 0.5, 0.125], Phase::Insertion), // smaller changes
            outcome([-big[0]; 3], big, Phase::Done), // Done: not counted
        ];
        for (k, out) in seq.iter().enumerate() {
            rec.observe(k as f64 * 0.1, out, &pose, None);
        }
        let tracker = Tracker::new(scenario.tracker, scenario.seed);
        let (r, _, _) = rec.finish("direct", &tracker, FaultCounts::default());
        let ts = f64::from(scenario.config.period_s);
        assert_eq!(
            r.twist_change_max,
            TwistChange { linear_m_s: 1.25, angular_rad_s: 0.5, linear_m_s2: 1.25 / ts, angular_rad_s2: 0.5 / ts }
        );
        // No pair of insertion periods: zero.
        let mut rec = Recorder::new(&scenario, &scenario.path.points().unwrap(), false);
        rec.observe(0.0, &seq[1], &pose, None);
        rec.observe(0.1, &seq[2], &pose, None);
        let (r, _, _) = rec.finish("direct", &tracker, FaultCounts::default());
        assert_eq!(r.twist_change_max, TwistChange::default());
    }
}
