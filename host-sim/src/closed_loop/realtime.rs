//! The closed loop against a device that paces itself (free-running mode), in real
//! time: the device's own timer fires its control steps; the host runs the plant on its
//! wall clock, samples it and sends poses at the tracker's rate, and applies each twist
//! the moment it arrives. Nothing is in lockstep, so no two runs give the same bits:
//! the report's errors are the figures to look at, and the device's own `Report` says how
//! regular its period was.
//!
//! With the ideal tracker (one sample at each control instant in lockstep) the host sends
//! a pose every `max(Ts/10, 5 ms)`: the device's step then uses a pose at most that old.

use std::time::{Duration, Instant};

use controller_core::{Phase, Twist};
use protocol::{DeviceMessage, HostMessage, Mode, PoseMsg, What};

use crate::closed_loop::progress::Progress;
use crate::closed_loop::sim::{DeviceFigures, Recorder, RunReport, SimError, StepOutcome};
use crate::plant::robot::Robot;
use crate::plant::tracker::Tracker;
use crate::scenarios::paths::PathSpecError;
use crate::scenarios::scenario::Scenario;
use rcm_host::faults::FaultCounts;
use rcm_host::session::{Session, SessionError, Supervision, configure_message};

/// The device is lost when no twist arrives for this long while running.
const SILENCE: Duration = Duration::from_secs(5);

/// The host's pose period for `scenario`, s.
#[must_use]
pub fn pose_period_s(scenario: &Scenario) -> f64 {
    match scenario.tracker.rate_hz {
        Some(rate) => 1.0 / rate,
        None => (f64::from(scenario.config.period_s) / 10.0).max(0.005),
    }
}

fn phase_of(p: protocol::Phase) -> Phase {
    match p {
        protocol::Phase::Approach => Phase::Approach,
        protocol::Phase::Insertion => Phase::Insertion,
        protocol::Phase::Done => Phase::Done,
        protocol::Phase::Retraction => Phase::Retraction,
        protocol::Phase::Retracted => Phase::Retracted,
    }
}

/// Opens a free-running session on `session`'s device and runs `scenario` in real time
/// until the end of the path, a fault, or `max_duration_s` of wall time. Returns the
/// report, the step costs and the session (to shut the device down).
///
/// # Errors
/// [`SimError`]: an invalid scenario, a refused session, a device that rebooted.
pub fn run_free_running(
    scenario: &Scenario,
    mut session: Session,
    link_name: &'static str,
) -> Result<(RunReport, DeviceFigures, Session), SimError> {
    let points = scenario.path.points().map_err(SimError::Path)?;
    let path = controller_core::Path::<{ crate::scenarios::paths::PATH_CAPACITY }>::from_points(&points)
        .map_err(|e| SimError::Path(PathSpecError::Path(e)))?;
    controller_core::Controller::check(&scenario.config, &path).map_err(SimError::Controller)?;
    let supervision = Supervision { mode: Mode::FreeRunning, telemetry_every: 1, ..scenario.supervision };
    session.open(&configure_message(&scenario.config, &supervision), &points).map_err(SimError::Session)?;

    let mut robot = Robot::with_model(scenario.initial_pose, scenario.robot);
    let mut tracker = Tracker::new(scenario.tracker, scenario.seed);
    tracker.prime(robot.pose(), |t| scenario.incision_seen(t));
    let mut rec = Recorder::new(scenario, &points, false);
    let pose_period = pose_period_s(scenario);
    let started = Instant::now();
    let (mut plant_t, mut next_pose_t, mut seq) = (0.0f64, 0.0f64, 0u32);
    let mut last_sent = None;
    let mut last_twist = (Twist::ZERO, Instant::now());
    let mut rebooted = false;

    let mut progress = Progress::for_run();
    'run: while !rec.reached_end {
        let now = started.elapsed().as_secs_f64();
        if now > scenario.max_duration_s {
            break;
        }
        progress.update(plant_t, scenario.max_duration_s, "free-running", None);
        // The plant up to now, through the tracker's sample instants.
        let mut t = plant_t;
        for t_sample in tracker.due_in(plant_t, now) {
            robot.advance(t_sample - t);
            t = t_sample;
            tracker.take(t_sample, robot.pose(), scenario.incision_seen(t_sample));
        }
        robot.advance(now - t);
        plant_t = now;
        if now >= next_pose_t {
            let Some(sample) = tracker.newest(now, robot.pose(), scenario.incision_seen(now)) else {
                rec.fault = Some("no tracker sample has arrived".into());
                break;
            };
            let age_s = (now - sample.t_s).max(0.0);
            seq += 1;
            let age_us = u32::try_from((age_s * 1e6).round() as u64).unwrap_or(u32::MAX);
            let pose = PoseMsg {
                seq,
                t_us: (now * 1e6).round() as u64,
                age_us,
                position_m: sample.position_m,
                orientation_wxyz: sample.orientation_wxyz,
                incision: sample.incision_m.map(|position_m| protocol::IncisionMsg {
                    position_m,
                    age_us: age_us.saturating_add(scenario.incision_extra_age_us()),
                }),
            };
            if !session.wire.send_only(&HostMessage::Pose(pose)) {
                rec.fault = Some("the link to the device failed".into());
                break;
            }
            last_sent = Some((sample, age_s));
            next_pose_t = (next_pose_t + pose_period).max(now);
        }
        let wait = (next_pose_t - started.elapsed().as_secs_f64()).clamp(0.0, 0.002);
        for m in session.wire.poll(Duration::from_secs_f64(wait)) {
            match m {
                DeviceMessage::Twist(t) => {
                    let twist = Twist { v_ee: t.v_ee.into(), w_ee: t.w_ee.into() };
                    robot.command(&twist);
                    last_twist = (twist, Instant::now());
                }
                DeviceMessage::Telemetry(t) => {
                    let out = StepOutcome {
                        twist: last_twist.0,
                        phase: phase_of(t.phase),
                        saturated: t.saturated,
                        step_cycles: t.step_cycles,
                        arc_length_m: Some(t.s),
                    };
                    let measured = last_sent.as_ref().map(|(s, a)| (s, *a));
                    rec.observe(started.elapsed().as_secs_f64(), &out, robot.pose(), measured);
                }
                DeviceMessage::Ready(_) => {
                    rebooted = true;
                    break 'run;
                }
                DeviceMessage::Nack { what: What::Pose, reason } => {
                    rec.fault = Some(format!("pose {seq}: device answered Nack({reason:?})"));
                    break 'run;
                }
                other @ (DeviceMessage::Fault { .. } | DeviceMessage::EStopInput { .. }) => {
                    rec.fault = Some(format!("device sent {other:?}"));
                    break 'run;
                }
                _ => {}
            }
        }
        if last_twist.1.elapsed() > SILENCE {
            rec.fault = Some(format!("no twist from the device for {} s", SILENCE.as_secs()));
            break;
        }
    }
    progress.finish();
    if rebooted {
        return Err(SimError::Session(SessionError::DeviceRebooted { what: What::Pose }));
    }
    let elapsed = started.elapsed().as_secs_f64();
    let _ = session.wire.exchange(&HostMessage::Stop);
    let figures = rec.figures(elapsed);
    let (report, _, _) = rec.finish(link_name, &tracker, FaultCounts::default());
    Ok((report, figures, session))
}
