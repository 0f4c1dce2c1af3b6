//! The soak: a long closed loop through the real firmware over faulty links, with
//! random device resets, session restarts and EStops, checking the supervisor's
//! invariants every period.
//!
//! Each period the host sends the robot's pose and applies the twist it gets back (or
//! holds still when none comes). After every period:
//! - a nonzero twist came only from a device that is Running with a committed path,
//!   and never between an acknowledged `EStop` and the `Reset` that clears it;
//! - every twist is finite and within the configured speed limits;
//! - the motion-enable line is high only while the device is Running;
//! - the session never sees an answer the protocol does not allow (two different
//!   twists for one pose, a reboot nobody caused).
//!
//! The device is rebooted at random (a fresh firmware on a fresh link, as after a
//! watchdog reset: the host sees `Ready`), the host restarts its session at random
//! (`Stop`, then the handshake, configuration, upload and `Start` again), and sends an
//! `EStop` at random (then `Reset` and `Start`). A restart after the tip went in is
//! refused (`TipPastIncision`) and the board is rebooted, as an operator would after
//! withdrawing the tool. Links rotate over serial, CAN and CAN FD.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use controller_core::Twist;
use protocol::{HostMessage, LinkKey, NackReason, PoseMsg, State, What};

use crate::closed_loop::dice::SeededDice;
use crate::plant::robot::Robot;
use crate::scenarios::scenario::Scenario;
use rcm_host::faults::{FaultCounts, Faulty, LinkFaults};
use rcm_host::session::{DeviceClock, LinkKind, Session, SessionError, Supervision, configure_message, connect_keyed};

/// What a soak runs.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// Control periods in all.
    pub periods: u64,
    /// Seed of every random choice (faults, events, the key).
    pub seed: u64,
    /// The links' faults, both directions.
    pub faults: LinkFaults,
    /// Chance per period that the device reboots.
    pub reset_probability: f64,
    /// Chance per period that the host restarts its session.
    pub restart_probability: f64,
    /// Chance per period that the host sends `EStop` (then `Reset` and `Start`).
    pub estop_probability: f64,
}

/// What a soak saw.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SoakReport {
    /// Control periods run.
    pub periods: u64,
    /// Periods whose twist moved the robot.
    pub moving_periods: u64,
    /// Device boots (the first and every reset).
    pub device_boots: u64,
    /// Sessions opened (handshake to `Start` acknowledged).
    pub sessions_opened: u64,
    /// Session openings that failed (retries exhausted), then tried again.
    pub open_failures: u64,
    /// Restarts refused because the tip was inside (then the device was rebooted).
    pub restarts_refused_inside: u64,
    /// Runs that reached the end of the path.
    pub runs_done: u64,
    /// EStops sent and acknowledged.
    pub estops: u64,
    /// Periods whose pose got no twist after every retry (the robot held still).
    pub poses_unanswered: u64,
    /// What the links' faults did, all links.
    pub link_faults: FaultCounts,
    /// Invariant violations (must be 0).
    pub violations: u64,
    /// The first violations, described.
    pub first_violations: Vec<String>,
}

impl SoakReport {
    fn violated(&mut self, what: String) {
        self.violations += 1;
        if self.first_violations.len() < 10 {
            self.first_violations.push(what);
        }
    }
}

fn is_zero(t: &protocol::TwistMsg) -> bool {
    t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0)
}

fn add(a: &mut FaultCounts, b: &FaultCounts) {
    for (x, y) in [(&mut a.host_to_device, &b.host_to_device), (&mut a.device_to_host, &b.device_to_host)] {
        x.lost += y.lost;
        x.damaged += y.damaged;
        x.duplicated += y.duplicated;
        x.escaped += y.escaped;
    }
}

struct Device {
    session: Session,
    counts: std::rc::Rc<std::cell::Cell<FaultCounts>>,
}

/// Why the soak could not run (nothing was measured).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SoakError {
    /// The soak's scenario has a path the simulator refuses.
    #[error("the soak's path: {0}")]
    Path(#[from] crate::scenarios::paths::PathSpecError),
    /// A freshly booted device did not announce itself.
    #[error("a fresh device did not start a session: {0}")]
    Boot(SessionError),
}

/// Runs the soak.
///
/// # Errors
/// [`SoakError`]: the scenario's path refused, or a fresh device that did not announce
/// itself (nothing ran).
pub fn soak(options: &SoakOptions) -> Result<SoakReport, SoakError> {
    let scenario = Scenario::paper().with(None, None, Some(0.005));
    let config = scenario.config;
    let points: Vec<Vector3<f32>> = scenario.path.points()?;
    let configure = configure_message(&config, &Supervision::default());
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let key = loop {
        if let Ok(k) = LinkKey::from_bytes(rng.random()) {
            break k;
        }
    };
    let ts_us = (f64::from(config.period_s) * 1e6).round() as u64;
    let mut report = SoakReport::default();
    let mut device: Option<Device> = None;
    let mut robot = Robot::with_model(scenario.initial_pose, scenario.robot);
    let mut open = false;
    let mut latched_by_host = false;
    let mut open_attempts = 0u32;
    let mut seq = 0u32;
    let mut t_us = 0u64;
    let links = [LinkKind::Serial, LinkKind::Can, LinkKind::CanFd];
    while report.periods < options.periods {
        t_us += ts_us;
        let d = match &mut device {
            Some(d) => d,
            None => {
                let kind = links[(report.device_boots % 3) as usize];
                report.device_boots += 1;
                let wire = connect_keyed(kind, DeviceClock::default(), Some(key.clone()), key.clone());
                let serial = kind == LinkKind::Serial;
                let (faulty, counts) =
                    Faulty::new(wire, options.faults, serial, Box::new(SeededDice::new(rng.random())));
                let mut session = Session::attach_booting(Box::new(faulty)).map_err(SoakError::Boot)?;
                session.retries = options.faults.retries;
                // A reboot: the tool was withdrawn by hand, the robot starts over.
                robot = Robot::with_model(scenario.initial_pose, scenario.robot);
                (open, latched_by_host, seq) = (false, false, 0);
                device.insert(Device { session, counts })
            }
        };
        let s = &mut d.session;
        s.wire.set_time(t_us);
        if !open {
            // Whatever the device was doing: stop it, clear a latch, then the whole
            // opening. A board that cannot be opened for long is rebooted.
            if open_attempts >= 50 {
                open_attempts = 0;
                if let Some(d) = device.take() {
                    add(&mut report.link_faults, &d.counts.get());
                }
                continue;
            }
            open_attempts += 1;
            let _ = s.request(&HostMessage::Stop, What::Stop);
            if (latched_by_host || matches!(s.wire.state(), Some(State::EStop | State::Fault)))
                && s.request(&HostMessage::Reset, What::Reset).is_ok()
            {
                latched_by_host = false;
            }
            match s.open(&configure, &points) {
                Ok(()) => {
                    open = true;
                    open_attempts = 0;
                    report.sessions_opened += 1;
                }
                Err(SessionError::Nack { what: What::Start, reason: NackReason::TipPastIncision }) => {
                    report.restarts_refused_inside += 1;
                    if let Some(d) = device.take() {
                        add(&mut report.link_faults, &d.counts.get());
                    }
                    continue;
                }
                Err(_) => {
                    report.open_failures += 1;
                    continue;
                }
            }
        }
        // Random events.
        if rng.random_bool(options.reset_probability) {
            if let Some(d) = device.take() {
                add(&mut report.link_faults, &d.counts.get());
            }
            continue;
        }
        if rng.random_bool(options.restart_probability) {
            open = false;
            continue;
        }
        if rng.random_bool(options.estop_probability) {
            if s.request(&HostMessage::EStop, What::EStop).is_ok() {
                report.estops += 1;
                latched_by_host = true;
                if s.wire.state() != Some(State::EStop) {
                    report.violated(format!(
                        "period {}: EStop acknowledged, state {:?}",
                        report.periods,
                        s.wire.state()
                    ));
                }
            }
        } else if latched_by_host && s.request(&HostMessage::Reset, What::Reset).is_ok() {
            latched_by_host = false;
            let _ = s.request(&HostMessage::Start, What::Start);
        }
        // The period: the pose, the twist, the invariants, the plant.
        seq += 1;
        let (position_m, orientation_wxyz) = robot.pose().measured_raw();
        let pose = PoseMsg { seq, t_us, age_us: 0, position_m, orientation_wxyz, incision: None };
        report.periods += 1;
        let _ = s.wire.tick();
        let twist = match s.pose_with_telemetry(pose) {
            Ok(r) => Some(r),
            Err(SessionError::RetriesExhausted { .. } | SessionError::NoAnswer { .. }) => {
                report.poses_unanswered += 1;
                None
            }
            Err(e) => {
                report.violated(format!("period {}: {e}", report.periods));
                None
            }
        };
        let state = s.wire.state();
        if s.wire.motion_enabled() == Some(true) && state != Some(State::Running) {
            report.violated(format!("period {}: motion enabled in {state:?}", report.periods));
        }
        let Some(r) = twist else {
            robot.command(&Twist::ZERO);
            robot.advance(f64::from(config.period_s));
            continue;
        };
        let moving = !is_zero(&r.twist);
        if moving {
            report.moving_periods += 1;
            if state != Some(State::Running) || s.wire.committed_path().is_none() {
                report.violated(format!("period {}: motion in {state:?}", report.periods));
            }
            if latched_by_host {
                report.violated(format!("period {}: motion after an acknowledged EStop", report.periods));
            }
        }
        let v = Vector3::from(r.twist.v_ee);
        let w = Vector3::from(r.twist.w_ee);
        let finite = v.iter().chain(w.iter()).all(|c| c.is_finite());
        if !finite
            || v.norm() > config.max_linear_speed_m_s * (1.0 + 1e-5)
            || w.norm() > config.max_angular_speed_rad_s * (1.0 + 1e-5)
        {
            report.violated(format!("period {}: twist out of limits {:?}", report.periods, r.twist));
        }
        robot.command(&Twist { v_ee: v, w_ee: w });
        robot.advance(f64::from(config.period_s));
        if state == Some(State::Done) {
            report.runs_done += 1;
            open = false;
        }
    }
    if let Some(d) = device.take() {
        add(&mut report.link_faults, &d.counts.get());
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rcm_host::faults::DirectionFaults;

    /// A short soak with every kind of event: the runs finish, the events happen, and
    /// no invariant breaks.
    #[test]
    fn a_short_soak_keeps_every_invariant() {
        let each = DirectionFaults { loss_probability: 0.05, corrupt_probability: 0.05, duplicate_probability: 0.02 };
        let r = soak(&SoakOptions {
            periods: 30_000,
            seed: 7,
            faults: LinkFaults::symmetric(each, 10),
            reset_probability: 2e-4,
            restart_probability: 2e-4,
            estop_probability: 2e-4,
        })
        .unwrap();
        assert_eq!(r.violations, 0, "{:?}", r.first_violations);
        assert!(r.runs_done > 0 && r.device_boots > 3 && r.estops > 0 && r.moving_periods > 10_000, "{r:?}");
        assert!(r.restarts_refused_inside > 0, "{r:?}");
    }
}
