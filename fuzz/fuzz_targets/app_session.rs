//! Stateful: a whole session against `firmware::App<16>`. The input (format:
//! `rcm_fuzz::app_ops`) is a sequence of operations: host messages (a good or bad
//! `Hello`, `Configure` of the default configuration with changes, whole path uploads
//! with the right CRC or single upload messages with any numbers, `Start`, `Stop`,
//! `EStop`, `Reset`, `Heartbeat`, `Shutdown`, poses from a simulated robot that follows
//! the device's twists, the paper's initial pose, aligned poses, raw poses, retries,
//! any message postcard reads from raw bytes), the periodic `tick`, the hardware E-stop
//! input, and time passing (device time never goes back).
//!
//! After every operation a model of the supervisor's safety rules is checked:
//! - a nonzero twist only in `Running` (or at rest, `Paused`/`Done`/`Retracted`, with a
//!   moving R; the sessions keep R fixed), with a committed path (`app.path()`),
//!   within the configured speed limits, finite;
//! - after `EStop` (message or input) the state stays `EStop` and every twist is zero
//!   until a `Reset` is acknowledged; a `Reset` is never acknowledged while the input
//!   is asserted; after a `Fault` the state stays latched until a `Reset` is
//!   acknowledged;
//! - final replies (docs/PROTOCOL.md, "Every message gets exactly one final reply, and
//!   it comes last"): a lockstep `Pose` gets exactly one `Twist` (its `seq` and `t_us`),
//!   last, after at most one `Nack`; a free-running `Pose` gets nothing or exactly one
//!   `Nack`, no `Twist`; `EStop` gets exactly a zero `Twist` then `Ack`; `Hello` exactly
//!   one `HelloAck` or `Nack`, last; anything else exactly one `Ack` or `Nack`, last;
//!   every `Ack`/`Nack` names the request (`what`);
//! - before a good `Hello` (and after a failed one) everything but `Hello` and `EStop`
//!   is refused with `NoHello`, and the state is never `Running` or `Hold`;
//! - `motion_allowed(now)` only where a nonzero twist may be, with a committed path;
//! - a tick never sends an `Ack`/`Nack`; in lockstep mode never a nonzero twist;
//! - the E-stop input: asserted, a zero twist first (if not latched yet), and one
//!   `EStopInput` per change of level;
//! - `Telemetry.state` is the state after the step; once a step has run in insertion
//!   or `Done`, no later telemetry is in the approach (no new approach from inside).
#![no_main]

use controller_core::{Config, EstimatorConfig, Method};
use firmware::wire::{self, Supervision};
use firmware::{App, Outbox};
use libfuzzer_sys::fuzz_target;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use protocol::{
    DeviceMessage, HELLO, Hello, HostMessage, Mode, NackReason, PATH_CHUNK, PathPoints, Phase, PoseMsg, State, What,
    path_crc,
};
use rcm_fuzz::app_ops::{CfgOp, Dt, Op, PoseOp, PoseSrc, SeqOp, TimeOp, UploadOp, parse};
use rcm_fuzz::{FuzzClock, aligned_pose, norm3, paper_initial_pose, straight_path, within_limit};

const N: usize = 16;

/// `RCM_FUZZ_TRACE=1`: print every operation, its replies and the state (to read what
/// an input does: run the target binary on the file).
fn trace() -> bool {
    static TRACE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *TRACE.get_or_init(|| std::env::var_os("RCM_FUZZ_TRACE").is_some_and(|v| v == "1"))
}

/// The findings reported before (README.md) are fixed: their rules always hold now.
fn strict() -> bool {
    true
}

fn is_zero(t: &protocol::TwistMsg) -> bool {
    t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0)
}

fn is_final(m: &DeviceMessage) -> bool {
    matches!(m, DeviceMessage::Ack { .. } | DeviceMessage::Nack { .. } | DeviceMessage::HelloAck(_))
}

/// What an assertion was checking: formatted only when one fails.
#[derive(Clone, Copy)]
struct Ctx<'a> {
    step: usize,
    label: &'static str,
    msg: Option<&'a HostMessage>,
    now: u64,
}

impl core::fmt::Display for Ctx<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "op {} at {} µs: {}", self.step, self.now, self.label)?;
        if let Some(m) = self.msg {
            write!(f, " {m:?}")?;
        }
        Ok(())
    }
}

struct Harness {
    app: Box<App<N>>,
    clock: FuzzClock,
    /// Device time, µs.
    now: u64,
    // The host.
    seq: u32,
    host_t: u64,
    last_pose: Option<PoseMsg>,
    robot_p: Vector3<f32>,
    robot_q: UnitQuaternion<f32>,
    /// Points sent since the last `PathBegin`.
    sent_points: Vec<[f32; 3]>,
    // The model.
    helloed: bool,
    estop: bool,
    fault: bool,
    input: bool,
    config: Option<(Config, Supervision)>,
    tip_inside: bool,
    /// The operation being run, for messages.
    step: usize,
}

impl Harness {
    fn new() -> Self {
        let (p, q) = paper_initial_pose();
        Self {
            app: Box::new(App::new()),
            clock: FuzzClock::default(),
            now: 1_000,
            seq: 0,
            host_t: 1_000_000,
            last_pose: None,
            robot_p: Vector3::from(p),
            robot_q: UnitQuaternion::new_normalize(Quaternion::new(q[0], q[1], q[2], q[3])),
            sent_points: Vec::new(),
            helloed: false,
            estop: false,
            fault: false,
            input: false,
            config: None,
            tip_inside: false,
            step: 0,
        }
    }

    fn period_us(&self) -> u64 {
        let ts = self.config.map_or(Config::default().period_s, |(c, _)| c.period_s);
        (f64::from(ts) * 1e6).round().max(1.0) as u64
    }

    fn dt(&self, d: Dt) -> u64 {
        match d {
            Dt::Zero => 0,
            Dt::Period => self.period_us(),
            Dt::Micros(x) => u64::from(x),
            Dt::Millis(x) => u64::from(x) * 1000,
            Dt::Big(x) => u64::from(x),
        }
    }

    fn advance(&mut self, us: u64) {
        self.now = self.now.saturating_add(us);
        self.clock.now_us = self.now;
    }

    fn lockstep(&self) -> bool {
        self.app.supervision().is_none_or(|s| s.mode == Mode::Lockstep)
    }

    /// The simulated robot executes a twist for one period.
    fn move_robot(&mut self, t: &protocol::TwistMsg) {
        if is_zero(t) {
            return;
        }
        let dt = self.period_us() as f32 * 1e-6;
        let v = Vector3::from(t.v_ee);
        let w = Vector3::from(t.w_ee);
        self.robot_p += self.robot_q * (v * dt);
        self.robot_q *= UnitQuaternion::from_scaled_axis(w * dt);
        self.robot_q.renormalize();
    }

    /// Whether the device may command motion in `state`: Running, or at rest with a
    /// moving R (stepped to keep the tool with it; the sessions here keep R fixed).
    fn may_move(&self, state: State) -> bool {
        let moving = self.config.is_some_and(|(c, _)| c.incision.is_some());
        state == State::Running || (moving && matches!(state, State::Paused | State::Done | State::Retracted))
    }

    /// Checks common to every output.
    fn check_out(&mut self, out: &Outbox, what: &Ctx<'_>) {
        let state = self.app.state();
        // Retracted (seen in the state even without its telemetry): the tip is out.
        if state == State::Retracted {
            self.tip_inside = false;
        }
        if trace() {
            eprintln!("{what}\n    -> {out:?}\n    state {state:?}, motion {}", self.app.motion_allowed(self.now));
        }
        for m in out {
            match m {
                DeviceMessage::Twist(t) => {
                    assert!(t.v_ee.iter().chain(&t.w_ee).all(|c| c.is_finite()), "{what}: non-finite twist {t:?}");
                    if !is_zero(t) {
                        assert!(self.may_move(state), "{what}: a nonzero twist {t:?} in {state:?}");
                        assert!(self.app.path().is_some(), "{what}: a nonzero twist without a committed path");
                        assert!(!self.estop && !self.fault, "{what}: a nonzero twist while latched");
                        assert!(self.helloed, "{what}: a nonzero twist without a good Hello");
                        let (c, _) = self.config.unwrap_or_else(|| panic!("{what}: a nonzero twist unconfigured"));
                        assert!(within_limit(norm3(&t.v_ee), c.max_linear_speed_m_s), "{what}: v {t:?}");
                        assert!(within_limit(norm3(&t.w_ee), c.max_angular_speed_rad_s), "{what}: w {t:?}");
                    }
                }
                DeviceMessage::Telemetry(t) => {
                    assert_eq!(t.state, state, "{what}: telemetry state");
                    match t.phase {
                        Phase::Approach => {
                            assert!(!self.tip_inside, "{what}: a step in the approach after the tip was inside: {t:?}");
                        }
                        // Retracted: the tip is out, and a new approach may begin; a
                        // retraction only brings it out.
                        Phase::Retracted => self.tip_inside = false,
                        Phase::Retraction => {}
                        _ => self.tip_inside = true,
                    }
                }
                DeviceMessage::Fault { .. } => {
                    assert_eq!(state, State::Fault, "{what}: Fault sent in {state:?}");
                    self.fault = true;
                }
                _ => {}
            }
        }
    }

    fn check_state(&self, what: &Ctx<'_>) {
        let state = self.app.state();
        if self.estop {
            assert_eq!(state, State::EStop, "{what}: EStop latched, state {state:?}");
        }
        if self.fault {
            assert!(matches!(state, State::Fault | State::EStop), "{what}: Fault latched, state {state:?}");
        }
        if !self.helloed {
            assert!(!matches!(state, State::Running | State::Hold), "{what}: {state:?} without a good Hello");
        }
        let active = matches!(state, State::Running | State::Hold | State::Done | State::Retracted | State::Paused);
        if active || matches!(state, State::Configured | State::Armed) {
            assert!(self.app.supervision().is_some(), "{what}: {state:?} without a configuration");
        }
        if active || state == State::Armed {
            assert!(self.app.path().is_some(), "{what}: {state:?} without a path");
        }
        for t in [self.now, self.now.saturating_add(1), self.now.saturating_add(self.period_us())] {
            if self.app.motion_allowed(t) {
                assert!(self.may_move(state), "{what}: motion allowed in {state:?}");
                assert!(self.app.path().is_some(), "{what}: motion allowed without a path");
            }
        }
    }

    /// Handles one host message and checks its replies.
    fn send(&mut self, msg: HostMessage) -> Outbox {
        let what = Ctx { step: self.step, label: "message", msg: Some(&msg), now: self.now };
        let lockstep = self.lockstep();
        let helloed_before = self.helloed;
        let state_before = self.app.state();
        let mut out = Outbox::new();
        self.clock.now_us = self.now;
        self.app.handle(&msg, self.now, &mut self.clock, &mut out);
        let w = msg.what();
        let finals = out.iter().filter(|m| is_final(m)).count();
        for m in &out {
            match m {
                DeviceMessage::Ack { what: x } | DeviceMessage::Nack { what: x, .. } => {
                    assert_eq!(*x, w, "{what}: a reply names {x:?}: {out:?}");
                }
                DeviceMessage::HelloAck(h) => {
                    assert!(matches!(msg, HostMessage::Hello(_)), "{what}: HelloAck: {out:?}");
                    assert_eq!(*h, HELLO);
                }
                DeviceMessage::EStopInput { .. } | DeviceMessage::Ready(_) | DeviceMessage::Report(_) => {
                    panic!("{what}: unexpected {m:?} in {out:?}")
                }
                _ => {}
            }
        }
        let twists: Vec<protocol::TwistMsg> =
            out.iter().filter_map(|m| if let DeviceMessage::Twist(t) = m { Some(*t) } else { None }).collect();
        match &msg {
            HostMessage::Pose(p) if lockstep => {
                assert_eq!(twists.len(), 1, "{what}: lockstep pose got {} twists: {out:?}", twists.len());
                assert!(matches!(out.last(), Some(DeviceMessage::Twist(_))), "{what}: the twist is not last: {out:?}");
                assert_eq!((twists[0].seq, twists[0].t_us), (p.seq, p.t_us), "{what}: twist for another pose");
                assert!(
                    !out.iter().any(|m| matches!(m, DeviceMessage::Ack { .. } | DeviceMessage::HelloAck(_))),
                    "{what}: {out:?}"
                );
                assert!(finals <= 1, "{what}: {finals} Nacks: {out:?}");
                // At rest with a fixed R (no step, no telemetry) the state goes with the
                // zero twist; nowhere else is a `Status` sent with a pose. (At rest
                // before the pose: the step that reaches the end, or the clearance,
                // sends none.)
                let state = self.app.state();
                let statuses: Vec<_> = out.iter().filter(|m| matches!(m, DeviceMessage::Status(_))).collect();
                // (A retry of the last pose may get its first replies again, as they were.)
                let retry = self.last_pose == Some(*p);
                let at_rest = matches!(state_before, State::Done | State::Retracted) && finals == 0;
                if at_rest && !retry {
                    assert!(
                        matches!(statuses.as_slice(), [DeviceMessage::Status(s)] if s.state == state),
                        "{what}: a pose at rest without its Status: {out:?}"
                    );
                } else if !retry {
                    assert!(statuses.is_empty(), "{what}: a Status with a pose in {state:?}: {out:?}");
                }
            }
            HostMessage::Pose(p) => {
                // Free-running: "an accepted Pose gets no reply; a refused one gets its Nack".
                // Finding 1 (fixed): before a good Hello the device answered
                // `Nack(NoHello)` *and then* a zero `Twist`, in either mode.
                let known = !strict()
                    && out.len() == 2
                    && out[0] == DeviceMessage::Nack { what: What::Pose, reason: NackReason::NoHello }
                    && matches!(&out[1], DeviceMessage::Twist(t) if is_zero(t) && t.seq == p.seq);
                // A refused pose's `Nack` may be followed by the failsafe action it
                // triggered (and its `Fault`, for the action EStop).
                let refused = matches!(out.first(), Some(DeviceMessage::Nack { .. }))
                    && out
                        .iter()
                        .skip(1)
                        .all(|m| matches!(m, DeviceMessage::Failsafe { .. } | DeviceMessage::Fault { .. }));
                assert!(known || out.is_empty() || refused, "{what}: free-running pose replies {out:?}");
            }
            // "What state the device is in": `GetStatus` gets exactly its `Status`, naming
            // the state the device is in (or `NoHello`).
            HostMessage::GetStatus => {
                let told = matches!(out.as_slice(), [DeviceMessage::Status(s)] if s.state == self.app.state()
                    && s.tip_inside == self.app.tip_inside());
                let refused = !helloed_before
                    && out.as_slice() == [DeviceMessage::Nack { what: What::GetStatus, reason: NackReason::NoHello }];
                assert!(told || refused, "{what}: GetStatus replies {out:?}");
            }
            HostMessage::EStop => {
                assert!(
                    out.len() == 2
                        && matches!(&out[0], DeviceMessage::Twist(t) if is_zero(t))
                        && out[1] == DeviceMessage::Ack { what: What::EStop },
                    "{what}: EStop replies {out:?}"
                );
            }
            _ => {
                assert_eq!(finals, 1, "{what}: {finals} final replies: {out:?}");
                assert!(out.last().is_some_and(is_final), "{what}: the final reply is not last: {out:?}");
                assert!(twists.iter().all(is_zero), "{what}: a nonzero twist for a non-pose message: {out:?}");
                assert!(
                    out.iter().all(|m| matches!(m, DeviceMessage::Twist(_)) || is_final(m)),
                    "{what}: unexpected replies {out:?}"
                );
            }
        }
        // Before a good Hello: NoHello for everything but Hello and EStop.
        if !helloed_before && !matches!(msg, HostMessage::Hello(_) | HostMessage::EStop) {
            assert!(
                out.contains(&DeviceMessage::Nack { what: w, reason: NackReason::NoHello }),
                "{what}: accepted before a good Hello: {out:?}"
            );
        }
        // The model.
        match &msg {
            HostMessage::Hello(h) => {
                let good = *h == HELLO;
                let acked = out.last() == Some(&DeviceMessage::HelloAck(HELLO));
                assert_eq!(good, acked, "{what}: {out:?}");
                self.helloed = good;
            }
            HostMessage::EStop => self.estop = true,
            HostMessage::Reset => {
                let acked = out.last() == Some(&DeviceMessage::Ack { what: What::Reset });
                if self.input {
                    assert!(!acked, "{what}: Reset acknowledged while the E-stop input is asserted");
                }
                if acked {
                    self.estop = false;
                    self.fault = false;
                }
            }
            HostMessage::Configure(c) => {
                if out.last() == Some(&DeviceMessage::Ack { what: What::Configure }) {
                    match wire::configure(c) {
                        Ok(cs) => self.config = Some(cs),
                        Err(r) => panic!("{what}: acknowledged an invalid configuration ({r:?})"),
                    }
                }
            }
            HostMessage::Pose(p) => self.last_pose = Some(*p),
            _ => {}
        }
        self.check_out(&out, &what);
        self.check_state(&what);
        if let HostMessage::Pose(_) = msg
            && lockstep
            && let Some(t) = twists.first()
        {
            self.move_robot(t);
        }
        out
    }

    fn tick(&mut self) {
        let what = Ctx { step: self.step, label: "tick", msg: None, now: self.now };
        let lockstep = self.lockstep();
        let mut out = Outbox::new();
        self.clock.now_us = self.now;
        self.app.tick(self.now, &mut self.clock, &mut out);
        for m in &out {
            match m {
                DeviceMessage::Twist(t) if lockstep => assert!(is_zero(t), "{what}: lockstep tick twist {t:?}"),
                DeviceMessage::Twist(_)
                | DeviceMessage::Telemetry(_)
                | DeviceMessage::Fault { .. }
                | DeviceMessage::Failsafe { .. }
                | DeviceMessage::Held { .. } => {}
                _ => panic!("{what}: a tick sent {m:?}"),
            }
        }
        self.check_out(&out, &what);
        self.check_state(&what);
        if let Some(t) = out.iter().find_map(|m| if let DeviceMessage::Twist(t) = m { Some(*t) } else { None }) {
            self.move_robot(&t);
        }
    }

    fn estop_input(&mut self, level: bool) {
        let what = Ctx {
            step: self.step,
            label: if level { "E-stop input asserted" } else { "E-stop input released" },
            msg: None,
            now: self.now,
        };
        let before = self.app.state();
        let mut out = Outbox::new();
        self.app.estop_input(level, self.now, &mut out);
        let mut expected = Vec::new();
        if level && before != State::EStop {
            assert!(matches!(out.first(), Some(DeviceMessage::Twist(t)) if is_zero(t)), "{what}: {out:?}");
            expected.push(out[0].clone());
        }
        if level != self.input {
            expected.push(DeviceMessage::EStopInput { asserted: level });
        }
        assert_eq!(out.as_slice(), expected.as_slice(), "{what}");
        self.input = level;
        if level {
            self.estop = true;
            assert_eq!(self.app.state(), State::EStop, "{what}");
        }
        self.check_out(&out, &what);
        self.check_state(&what);
    }

    fn configure(&mut self, c: &CfgOp) {
        let d = Config::default();
        let mut f = [
            d.lambda_per_s,
            d.gamma,
            d.beta_per_s,
            d.v_tissue_m_s,
            d.period_s,
            d.tool_length_m,
            d.incision_point_world_m.x,
            d.incision_point_world_m.y,
            d.incision_point_world_m.z,
            d.phase_switch_tolerance_m,
            d.max_linear_speed_m_s,
            d.max_angular_speed_rad_s,
            d.min_lever_arm_m,
        ];
        for (i, k) in &c.tweaks {
            f[usize::from(*i) % f.len()] *= 2f32.powf(f32::from(*k) / 8.0);
        }
        if let Some((i, x)) = c.raw {
            f[usize::from(i) % f.len()] = x;
        }
        let config = Config {
            method: if c.paper { Method::Paper } else { Method::Precise },
            lambda_per_s: f[0],
            gamma: f[1],
            beta_per_s: f[2],
            v_tissue_m_s: f[3],
            period_s: f[4],
            tool_length_m: f[5],
            incision_point_world_m: Vector3::new(f[6], f[7], f[8]),
            phase_switch_tolerance_m: f[9],
            max_linear_speed_m_s: f[10],
            max_angular_speed_rad_s: f[11],
            min_lever_arm_m: f[12],
            estimator: c.estimator.then_some(EstimatorConfig::OPTICAL_TRACKER),
            path_shape: Config::default().path_shape,
            incision: None,
            retract_speed_m_s: Config::DEFAULT.retract_speed_m_s,
            retract_clearance_m: Config::DEFAULT.retract_clearance_m,
            resume_tolerance_m: Config::DEFAULT.resume_tolerance_m,
        };
        let s = Supervision::default();
        let sup = Supervision {
            rcm_fault_limit_m: c
                .rcm
                .map_or(s.rcm_fault_limit_m, |k| s.rcm_fault_limit_m * 2f32.powf(f32::from(k) / 8.0)),
            pose_timeout_us: c.pose_timeout_us.unwrap_or(s.pose_timeout_us),
            link_timeout_us: c.link_timeout_us.unwrap_or(s.link_timeout_us),
            mode: if c.free_running { Mode::FreeRunning } else { Mode::Lockstep },
            telemetry_every: u16::from(c.telemetry_every),
            failsafe: s.failsafe,
        };
        self.send(HostMessage::Configure(wire::configure_message(&config, &sup)));
    }

    fn upload(&mut self, u: &UploadOp) {
        let n = 2 + usize::from(u.n % 17);
        let spacing = (f32::from(u.spacing) + 1.0) * 1e-4;
        let points = straight_path(n, spacing, f32::from(u.bend) * 1e-6);
        let chunk = 1 + usize::from(u.chunk % PATH_CHUNK as u8);
        self.send(HostMessage::PathBegin { points: n as u16 });
        self.sent_points.clear();
        for (i, c) in points.chunks(chunk).enumerate() {
            if u.stop_after != 0 && i >= usize::from(u.stop_after) {
                break;
            }
            let mut p = PathPoints { offset: (i * chunk) as u16, count: c.len() as u8, points: [[0.0; 3]; PATH_CHUNK] };
            p.points[..c.len()].copy_from_slice(c);
            self.send(HostMessage::PathPoints(p));
            self.sent_points.extend_from_slice(c);
        }
        let crc = path_crc(points.iter().copied()) ^ u32::from(u.bad_crc);
        self.send(HostMessage::PathCommit { crc });
    }

    fn pose(&mut self, p: &PoseOp) {
        self.advance(self.dt(p.device_dt));
        if let (PoseSrc::Repeat, Some(last)) = (p.src, self.last_pose) {
            self.send(HostMessage::Pose(last));
            return;
        }
        let (mut position, mut q) = match p.src {
            PoseSrc::Robot | PoseSrc::Repeat => {
                let q = self.robot_q.quaternion();
                (self.robot_p.into(), [q.w, q.i, q.j, q.k])
            }
            PoseSrc::Initial => paper_initial_pose(),
            PoseSrc::Aligned { depth, tilt } => aligned_pose(f32::from(depth) * 1e-5, f32::from(tilt) * 1e-3),
            PoseSrc::Raw { position, q } => (position, q),
        };
        if matches!(p.src, PoseSrc::Initial | PoseSrc::Aligned { .. }) {
            self.robot_p = Vector3::from(position);
            self.robot_q = UnitQuaternion::new_normalize(Quaternion::new(q[0], q[1], q[2], q[3]));
        }
        if let Some(j) = p.jitter {
            for k in 0..3 {
                position[k] += f32::from(j[k]) * 1e-5;
            }
            for k in 0..4 {
                q[k] += f32::from(j[3 + k]) * 1e-3;
            }
            let n = q.iter().map(|x| x * x).sum::<f32>().sqrt();
            if n > 0.0 {
                q.iter_mut().for_each(|x| *x /= n);
            }
        }
        self.seq = match p.seq {
            SeqOp::Next => self.seq.wrapping_add(1),
            SeqOp::Step(k) => self.seq.wrapping_add(u32::from(k)),
            SeqOp::Same => self.seq,
            SeqOp::Raw(x) => x,
        };
        self.host_t = match p.t {
            TimeOp::Period => self.host_t.saturating_add(self.period_us()),
            TimeOp::Dt(d) => self.host_t.saturating_add(u64::from(d)),
            TimeOp::Same => self.host_t,
            TimeOp::Raw(x) => x,
        };
        let msg = PoseMsg {
            seq: self.seq,
            t_us: self.host_t,
            age_us: p.age_us.unwrap_or(0),
            position_m: position,
            orientation_wxyz: q,
            incision: None,
        };
        self.send(HostMessage::Pose(msg));
    }

    fn run(&mut self, op: &Op) {
        match op {
            Op::Hello => drop(self.send(HostMessage::Hello(HELLO))),
            Op::BadHello { version_delta, hash_xor } => {
                let h = Hello {
                    protocol_version: HELLO.protocol_version.wrapping_add(*version_delta),
                    schema_hash: HELLO.schema_hash ^ *hash_xor,
                };
                self.send(HostMessage::Hello(h));
            }
            Op::Configure(c) => self.configure(c),
            Op::Upload(u) => self.upload(u),
            Op::PathBegin(n) => {
                self.sent_points.clear();
                self.send(HostMessage::PathBegin { points: *n });
            }
            Op::PathPoints { offset, count, points } => {
                let p = PathPoints { offset: *offset, count: *count, points: *points };
                self.sent_points.extend(points.iter().take(usize::from(*count).min(PATH_CHUNK)));
                self.send(HostMessage::PathPoints(p));
            }
            Op::PathCommit(crc) => {
                let crc = crc.unwrap_or_else(|| path_crc(self.sent_points.iter().copied()));
                self.send(HostMessage::PathCommit { crc });
            }
            Op::Start => drop(self.send(HostMessage::Start)),
            Op::Stop => drop(self.send(HostMessage::Stop)),
            Op::EStop => drop(self.send(HostMessage::EStop)),
            Op::Reset => drop(self.send(HostMessage::Reset)),
            Op::Heartbeat => drop(self.send(HostMessage::Heartbeat)),
            Op::Shutdown => drop(self.send(HostMessage::Shutdown)),
            Op::Pose(p) => self.pose(p),
            Op::Run(n) => {
                for _ in 0..=(*n % 64) {
                    let period = self.period_us();
                    self.advance(period);
                    self.seq = self.seq.wrapping_add(1);
                    self.host_t = self.host_t.saturating_add(period);
                    let q = self.robot_q.quaternion();
                    let msg = PoseMsg {
                        seq: self.seq,
                        t_us: self.host_t,
                        age_us: 0,
                        position_m: self.robot_p.into(),
                        orientation_wxyz: [q.w, q.i, q.j, q.k],
                        incision: None,
                    };
                    self.send(HostMessage::Pose(msg));
                    if !self.lockstep() {
                        self.tick();
                    }
                }
            }
            Op::Tick(d) => {
                self.advance(self.dt(*d));
                self.tick();
            }
            Op::EStopInput(level) => self.estop_input(*level),
            Op::Wait(d) => {
                self.advance(self.dt(*d));
                self.check_state(&Ctx { step: self.step, label: "wait", msg: None, now: self.now });
            }
            Op::Raw(bytes) => {
                if let Ok((m, _)) = postcard::take_from_bytes::<HostMessage>(bytes) {
                    if let HostMessage::Pose(p) = m {
                        self.last_pose = Some(p);
                    }
                    self.send(m);
                }
            }
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let ops = parse(data);
    let mut h = Harness::new();
    for (i, op) in ops.iter().enumerate() {
        h.step = i;
        h.run(op);
    }
});
