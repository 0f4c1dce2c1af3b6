//! The in-process closed loop: robot → measured pose (f32, validated) → controller →
//! twist → robot, in lockstep, one period at a time. Simulated time only: the loop
//! runs as fast as the machine allows and gives the same bits on every run.

use std::hash::Hasher;

use fnv::FnvHasher;
use serde::Serialize;

use controller_core::{Controller, ControllerError, Method, PathError, Phase, Twist};
use nalgebra::Vector3;
use protocol::PoseMsg;

use crate::metrics::{PathTruth, Stats, Summary};
use crate::robot::{Robot, RobotPose};
use crate::scenario::Scenario;
use crate::session::{LinkKind, Session, SessionError, Supervision, configure_message};

/// Path capacity of the simulated controller, points.
pub const PATH_CAPACITY: usize = 1024;

/// Everything a run measured. Errors in mm, times in s.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Scenario name.
    pub scenario: String,
    /// `paper` or `precise`.
    pub method: &'static str,
    /// `direct`, `serial`, `can` or `canfd`.
    pub link: &'static str,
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
    /// FNV-1a 64 of the little-endian bits of every commanded twist `[v; ω]`, in order.
    pub twist_digest: String,
    /// Why the run stopped early, if it did.
    pub fault: Option<String>,
}

/// Why a scenario could not start.
#[derive(Debug, Clone, PartialEq)]
pub enum SimError {
    /// The scenario's path is invalid.
    Path(PathError),
    /// The controller refused the configuration or the path.
    Controller(ControllerError),
    /// The firmware refused the session.
    Session(SessionError),
}

impl std::fmt::Display for SimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Path(e) => write!(f, "invalid path: {e}"),
            Self::Controller(e) => write!(f, "{e}"),
            Self::Session(e) => write!(f, "{e}"),
        }
    }
}

/// One period's answer, whichever way it was computed.
struct StepOutcome {
    twist: Twist,
    phase: Phase,
    saturated: bool,
    step_cycles: u32,
}

/// The controller under test: in process, or the firmware behind a link.
enum Stepper {
    Direct(Box<Controller<PATH_CAPACITY>>),
    Link(Box<Session>),
}

impl Stepper {
    fn step(&mut self, pose: &RobotPose, seq: u32, t_us: u64) -> Result<StepOutcome, String> {
        match self {
            Self::Direct(ctl) => {
                let measured = pose.measured().map_err(|e| format!("pose refused: {e}"))?;
                let out = ctl.step(&measured, t_us).map_err(|e| format!("step {seq} refused: {e}"))?;
                Ok(StepOutcome {
                    twist: out.twist_ee,
                    phase: out.phase,
                    saturated: out.telemetry.saturated,
                    step_cycles: 0,
                })
            }
            Self::Link(session) => {
                let (position_m, orientation_wxyz) = pose.measured_raw();
                let reply =
                    session.pose(PoseMsg { seq, t_us, position_m, orientation_wxyz }).map_err(|e| e.to_string())?;
                if let Some(other) = reply.others.first() {
                    return Err(format!("step {seq}: device answered {other:?}"));
                }
                let t = reply.telemetry.ok_or_else(|| format!("step {seq}: no telemetry"))?;
                let phase = match t.phase {
                    protocol::Phase::Approach => Phase::Approach,
                    protocol::Phase::Insertion => Phase::Insertion,
                    protocol::Phase::Done => Phase::Done,
                };
                let twist = Twist { v_ee: reply.twist.v_ee.into(), w_ee: reply.twist.w_ee.into() };
                Ok(StepOutcome { twist, phase, saturated: t.saturated, step_cycles: t.step_cycles })
            }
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
    let config = scenario.config;
    let path = scenario.path.build::<PATH_CAPACITY>().map_err(SimError::Path)?;
    Controller::check(&config, &path).map_err(SimError::Controller)?;
    let points: Vec<Vector3<f32>> = path.points().collect();
    let stepper = match link {
        LinkKind::Direct => Stepper::Direct(Box::new(Controller::new(config, path).map_err(SimError::Controller)?)),
        other => Stepper::Link(Box::new(Session::connect(other).map_err(SimError::Session)?)),
    };
    run_loop(scenario, stepper, link.name(), &points).map(|(report, _, _)| report)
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
    let path = scenario.path.build::<PATH_CAPACITY>().map_err(SimError::Path)?;
    Controller::check(&scenario.config, &path).map_err(SimError::Controller)?;
    let points: Vec<Vector3<f32>> = path.points().collect();
    let (report, figures, session) = run_loop(scenario, Stepper::Link(Box::new(session)), link_name, &points)?;
    match session {
        Some(s) => Ok((report, figures, s)),
        None => Err(SimError::Session(SessionError::NoAnswer { what: protocol::What::Stop })),
    }
}

fn run_loop(
    scenario: &Scenario,
    mut stepper: Stepper,
    link_name: &'static str,
    points: &[Vector3<f32>],
) -> Result<(RunReport, DeviceFigures, Option<Session>), SimError> {
    let config = scenario.config;
    if let Stepper::Link(session) = &mut stepper {
        let configure = configure_message(&config, &Supervision::default());
        session.open(&configure, points).map_err(SimError::Session)?;
    }
    let started = std::time::Instant::now();
    let (mut cycles_app, mut cycles_ins) = (Stats::default(), Stats::default());
    let mut robot = Robot::new(scenario.initial_pose);
    let r = scenario.incision_point();
    let tool = f64::from(config.tool_length_m);
    let ts = f64::from(config.period_s);
    let max_steps = (scenario.max_duration_s / ts).ceil() as u64;

    let mut digest = FnvHasher::default();
    let (mut approach_steps, mut insertion_steps, mut saturated_steps) = (0u64, 0u64, 0u64);
    let (mut rcm, mut path_err, mut path_true) = (Stats::default(), Stats::default(), Stats::default());
    let (mut app_rcm, mut app_tip) = (Stats::default(), Stats::default());
    let mut truth: Option<PathTruth> = None;
    let mut reached_end = false;
    let mut fault = None;

    for k in 0..max_steps {
        let pose = *robot.pose();
        let t_us = (k as f64 * ts * 1e6).round() as u64;
        let seq = u32::try_from(k + 1).unwrap_or(u32::MAX);
        let out = match stepper.step(&pose, seq, t_us) {
            Ok(o) => o,
            Err(e) => {
                fault = Some(e);
                break;
            }
        };
        for c in out.twist.v_ee.iter().chain(out.twist.w_ee.iter()) {
            digest.write(&c.to_le_bytes());
        }
        saturated_steps += u64::from(out.saturated);
        match out.phase {
            Phase::Approach => cycles_app.push(f64::from(out.step_cycles)),
            Phase::Insertion => cycles_ins.push(f64::from(out.step_cycles)),
            Phase::Done => {}
        }
        let axis = pose.tool_axis_world();
        let rcm_m = crate::metrics::distance_to_line(&r, &pose.position_world_m, &axis);
        let tip = pose.position_world_m + axis * tool;
        match out.phase {
            Phase::Approach => {
                approach_steps += 1;
                app_rcm.push(rcm_m);
                app_tip.push((tip - r).norm());
            }
            Phase::Insertion => {
                insertion_steps += 1;
                let truth = truth
                    .get_or_insert_with(|| PathTruth::new(r, pose.rotation(), points.iter().copied(), scenario.path));
                if truth.depth(&tip) > 0.0 {
                    rcm.push(rcm_m);
                    path_err.push(truth.distance_sampled(&tip));
                    path_true.push(truth.distance_continuous(&tip));
                }
            }
            Phase::Done => {
                reached_end = true;
                break;
            }
        }
        robot.apply(&out.twist, ts);
    }
    let elapsed = started.elapsed().as_secs_f64();
    let steps = approach_steps + insertion_steps + u64::from(reached_end);
    let session = stepper.finish();
    let count = |s: &Stats| {
        let m = s.summary(1.0);
        CountSummary { mean: m.mean, max: m.max }
    };
    let figures = DeviceFigures {
        step_cycles_approach: count(&cycles_app),
        step_cycles_insertion: count(&cycles_ins),
        round_trips_per_s: if elapsed > 0.0 { steps as f64 / elapsed } else { 0.0 },
    };

    let report = RunReport {
        scenario: scenario.name.clone(),
        method: method_name(config.method),
        link: link_name,
        ts,
        v_tissue: f64::from(config.v_tissue_m_s),
        approach_steps,
        insertion_steps,
        reached_end,
        insertion_samples: rcm.count(),
        rcm_error_mm: rcm.summary(1e3),
        path_error_mm: path_err.summary(1e3),
        path_error_true_mm: path_true.summary(1e3),
        approach_rcm_error_mm: app_rcm.summary(1e3),
        approach_tip_to_incision_mm: app_tip.summary(1e3),
        saturated_steps,
        twist_digest: format!("{:016x}", digest.finish()),
        fault,
    };
    Ok((report, figures, session))
}

/// The CLI name of a method.
#[must_use]
pub fn method_name(m: Method) -> &'static str {
    match m {
        Method::Paper => "paper",
        Method::Precise => "precise",
    }
}
