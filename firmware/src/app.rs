//! The application: the supervisor around the controller, independent of the link.
//!
//! ```text
//! Idle ──Hello+Configure──> Configured ──PathBegin/Points/Commit──> Armed ──Start──> Running ──end──> Done
//!                                                                     ^               │  ^
//!                                                                     └────Stop───────┤  └─valid pose─ Hold
//!                                                                                     └─stale/invalid pose─> Hold
//! Running/Hold (insertion) ──Stop──> Paused ──Start──> Running (resumed)     Paused ──Retract──> Running (retraction)
//! Running/Hold/Done/Armed ──Retract──> Running (retraction) ──tip outside R by the clearance──> Retracted ──Start──> Running
//! any state ──EStop──> EStop (latched)      Running/Hold ──silent link / RCM limit──> Fault (latched)
//! EStop/Fault ──Reset──> Armed (or Configured, or Idle)
//! ```
//!
//! Rules that hold in every state:
//! - Every `Pose` in lockstep mode is answered by exactly one `Twist` with its `seq`; the
//!   twist is zero whenever the pose is not accepted (Hold, latched, wrong state), so a
//!   host can always apply what it gets back.
//! - The final reply to a message comes last: the `Twist` for a `Pose` (after any
//!   `Nack`, `Fault` or `Telemetry`), the `Ack`/`Nack`/`HelloAck` for anything else, so
//!   a remote host knows when it has read everything.
//! - Every twist is saturated to the configured limits, whatever the controller says.
//! - A rejected path upload leaves the committed path untouched: points are staged and
//!   replace the path only on a `PathCommit` whose CRC and contents check out.
//! - `EStop` is accepted in every state, even before `Hello`, and answered at once with
//!   a zero twist.
//! - The hardware E-stop input ([`App::estop_input`]) latches EStop like the message;
//!   `Reset` is refused (`EStopInputAsserted`) until the input is released.
//! - The motion-enable line is high only while [`App::motion_allowed`].
//! - No new approach from inside: once the tip has been past R, `Start` only resumes a
//!   stopped insertion, and is refused (`TipPastIncision`) in Done or after the path or
//!   configuration was replaced. Only a power cycle forgets that the tip went in (a
//!   board restores it after a reset it did not expect: [`App::assume_tip_inside`]).
//! - A pause (`Stop` during insertion: `Paused`) keeps the arc length. With a moving R
//!   its poses are stepped at zero tissue speed, so the tool stays with R and on the
//!   path; a pose that cannot be used gives a zero twist, and the failsafe ladder's
//!   tracking-lost and link-silent actions do not act (nothing advances; the RCM limit
//!   still does). With a fixed R a pose gets a zero twist and `WrongState`.
//! - Staleness uses the pose's `age_us` and the device's own clock only: the host's
//!   `t_us` is never compared with the device's clock, so a board that booted long before
//!   the host connected, or whose clock drifts, judges poses the same way.

use controller_core::{Config, Controller, IncisionObservation, Path, Pose, PoseError, Twist};
use heapless::Vec;
use nalgebra::Vector3;
use protocol::{
    DeviceMessage, FailsafeAction, FaultCode, HELLO, HostMessage, Mode, NackReason, PATH_CHUNK, PROTOCOL_VERSION,
    PathPoints, PoseMsg, SCHEMA_HASH, State, StatusMsg, TelemetryMsg, Trigger, TwistMsg, What, path_crc,
};

use crate::clock::Clock;
use crate::wire::{self, Supervision};

/// Replies to one message: at most a twist, a status and a telemetry message.
pub type Outbox = Vec<DeviceMessage, 4>;

#[derive(Debug, Clone)]
struct Upload<const N: usize> {
    expected: u16,
    points: Vec<Vector3<f32>, N>,
}

#[derive(Debug, Clone, Copy)]
struct LatestPose {
    pose: Pose,
    seq: u32,
    /// When it arrived, device clock, µs.
    rx_us: u64,
    /// Its age on arrival, µs.
    age_us: u32,
    /// The observation of R that came with it (its age on arrival).
    incision: Option<IncisionObservation>,
}

/// A pose to control on: its sequence number, the control instant and its age, µs, and
/// the observation of R that came with it.
#[derive(Debug, Clone, Copy)]
struct Measurement {
    pose: Pose,
    seq: u32,
    t_us: u64,
    age_us: u32,
    incision: Option<IncisionObservation>,
}

impl LatestPose {
    /// Its age at `now_us` (device clock): a difference of device times plus the age it
    /// came with, so host and device clocks never mix.
    fn age_at(&self, now_us: u64) -> u64 {
        now_us.saturating_sub(self.rx_us).saturating_add(u64::from(self.age_us))
    }

    /// The measurement to control on at `now_us` (free-running), if the pose is at most
    /// `timeout_us` old then. R's observation ages with the pose: by the time since it
    /// arrived.
    fn fresh_at(&self, now_us: u64, timeout_us: u32) -> Option<Measurement> {
        let age = self.age_at(now_us);
        if age > u64::from(timeout_us) {
            return None;
        }
        let age_us = u32::try_from(age).unwrap_or(u32::MAX);
        let waited = u32::try_from(now_us.saturating_sub(self.rx_us)).unwrap_or(u32::MAX);
        let incision = self.incision.map(|i| IncisionObservation { age_us: i.age_us.saturating_add(waited), ..i });
        Some(Measurement { pose: self.pose, seq: self.seq, t_us: now_us, age_us, incision })
    }
}

/// The firmware application for paths of at most `N` points.
#[derive(Debug, Clone)]
pub struct App<const N: usize> {
    state: State,
    helloed: bool,
    settings: Option<(Config, Supervision)>,
    /// [`App::period_us`], computed when `settings` is set (it is read on every pass of a
    /// board's main loop, and the conversion is soft-float `f64` on a Cortex-M4).
    period_us: Option<u64>,
    upload: Option<Upload<N>>,
    /// Always here, never moved (a firmware keeps the App in static memory); it holds a
    /// committed path once `armed`.
    controller: Controller<N>,
    /// Whether a path has been committed into `controller`.
    armed: bool,
    last_seq: Option<u32>,
    /// `t_us` of the last accepted lockstep pose (host clock).
    last_t_us: Option<u64>,
    last_rx_us: Option<u64>,
    latest: Option<LatestPose>,
    /// The measurement [`App::control`] steps on: a lockstep pose [`App::on_pose`]
    /// accepted (stepped once `on_pose`'s frame is off the stack, which was under the
    /// control step's), or a free-running tick's fresh one ([`App::control_on`]). `None`
    /// outside those calls: `on_pose` clears it first, and every caller after `control`.
    /// (Its supervision is `settings`', which no pose changes.)
    accepted: Option<Measurement>,
    steps: u32,
    shutdown: bool,
    /// The hardware E-stop input's level as last seen.
    estop_input: bool,
    /// When the controller last produced a command in Running (device clock, µs).
    last_command_us: Option<u64>,
    /// Whether the tip has been past the incision point (a step ran in insertion or
    /// reached the end). Never cleared: a board keeps it across resets it did not
    /// expect, and only a power cycle (after the tool has been withdrawn by hand)
    /// forgets it; nothing the device measures yet proves the tip is out.
    tip_inside: bool,
    /// The next pose may jump any distance past `last_seq` (once, after a resume: the
    /// host may have counted refused poses while stopped).
    seq_jump_allowed: bool,
    /// The last pose handled and every reply it got, with the state they left: a host
    /// whose reply was lost re-sends the same pose and gets the very same replies.
    last_reply: Option<CachedReply>,
    /// The last `Configure` accepted (repeated, acknowledged again without a change).
    last_configure: Option<protocol::Configure>,
    /// The CRC of the committed path (a repeated `PathCommit` is acknowledged again).
    committed_crc: Option<u32>,
    /// A resume was refused off the path, or the RCM error passed its limit: a
    /// retraction goes along the axis only.
    off_path: bool,
    /// The failsafe action in force and its trigger (the most severe taken since the
    /// run started or was reset).
    failsafe: Option<(FailsafeAction, Trigger)>,
    /// Since when (device clock, µs) no pose has given a command; `None` after one did.
    unusable_since_us: Option<u64>,
    /// The RCM error passed its limit and the action was Hold: zero twists until an
    /// (axial) `Retract` or a `Reset`.
    rcm_hold: bool,
    /// At rest with the tip inside ([`State::Paused`], [`State::Done`]), the robot has
    /// kept executing the commands (a moving R, stepped), so the estimates are still
    /// good for a resume or a retraction.
    carried_at_rest: bool,
}

/// A pose and what it was answered, for a retry of the same pose.
#[derive(Debug, Clone)]
struct CachedReply {
    pose: PoseMsg,
    replies: Outbox,
    state: State,
    /// When the pose was first handled (device clock, µs).
    at_us: u64,
}

impl<const N: usize> Default for App<N> {
    fn default() -> Self {
        Self::new()
    }
}

/// Adds `m` to the replies; a full outbox drops it (it holds the most any message makes:
/// a zero twist, a `Nack` or a fault, telemetry). Not inlined, nor `reply_zero_twist`:
/// inlined, each of the score of places that reply carried its own copy of the push.
#[inline(never)]
fn reply(out: &mut Outbox, m: DeviceMessage) {
    let _ = out.push(m);
}

/// Adds a zero twist for pose `seq` at `t_us` to the replies.
#[inline(never)]
fn reply_zero_twist(out: &mut Outbox, seq: u32, t_us: u64) {
    reply(out, twist_msg(seq, t_us, &Twist::ZERO));
}

/// `to` becomes a copy of `from`, message by message (`extend_from_slice` is a
/// `memmove`, the firmware's only other one).
#[inline(never)]
fn copy_replies(to: &mut Outbox, from: &Outbox) {
    to.clear();
    for m in from {
        let _ = to.push(*m);
    }
}

/// The final reply comes last: a host reading replies to a `Pose` stops at its `Twist`.
/// (The twist moves back by swaps, the others keeping their order: `Vec::remove` was the
/// firmware's only `memmove`, whose code is 1.6 KB.)
fn twist_last(out: &mut Outbox) {
    if let Some(i) = out.iter().position(|m| matches!(m, DeviceMessage::Twist(_))) {
        for j in i + 1..out.len() {
            // Two distinct elements (`slice::swap` may alias: a `memmove`).
            let (before, from) = out.split_at_mut(j);
            if let (Some(a), Some(b)) = (before.last_mut(), from.first_mut()) {
                core::mem::swap(a, b);
            }
        }
    }
}

/// A `Configure`'s `f32`s, those of an absent estimator or incision motion as zeros.
/// Its fields are named one by one (no `..`), so that a field added to `Configure`
/// does not compile here until [`same_configure`] compares it too.
#[inline(never)]
fn configure_floats(c: &protocol::Configure) -> [f32; 26] {
    let protocol::Configure {
        method: _,
        lambda_per_s,
        gamma,
        beta_per_s,
        v_tissue_m_s,
        period_s,
        tool_length_m,
        incision_point_world_m: [x, y, z],
        phase_switch_tolerance_m,
        max_linear_speed_m_s,
        max_angular_speed_rad_s,
        min_lever_arm_m,
        rcm_fault_limit_m,
        pose_timeout_us: _,
        link_timeout_us: _,
        mode: _,
        telemetry_every: _,
        estimator,
        path_shape: _,
        retract_speed_m_s,
        retract_clearance_m,
        resume_tolerance_m,
        failsafe: _,
        incision,
    } = c;
    let [e0, e1, e2, e3, e4, e5] = estimator.as_ref().map_or([0.0; 6], |e| {
        let protocol::EstimatorMsg {
            gain,
            gate_position_m,
            gate_rotation_rad,
            max_prediction_s,
            robot_latency_s,
            robot_lag_s,
        } = e;
        [*gain, *gate_position_m, *gate_rotation_rad, *max_prediction_s, *robot_latency_s, *robot_lag_s]
    });
    let [i0, i1, i2] = incision.as_ref().map_or([0.0; 3], |i| {
        let protocol::IncisionMotionMsg { observation_noise_m, jerk_rms_m_s3, max_prediction_s, predict: _ } = i;
        [*observation_noise_m, *jerk_rms_m_s3, *max_prediction_s]
    });
    [
        *lambda_per_s,
        *gamma,
        *beta_per_s,
        *v_tissue_m_s,
        *period_s,
        *tool_length_m,
        *x,
        *y,
        *z,
        *phase_switch_tolerance_m,
        *max_linear_speed_m_s,
        *max_angular_speed_rad_s,
        *min_lever_arm_m,
        *rcm_fault_limit_m,
        *retract_speed_m_s,
        *retract_clearance_m,
        *resume_tolerance_m,
        e0,
        e1,
        e2,
        e3,
        e4,
        e5,
        i0,
        i1,
        i2,
    ]
}

/// `a == b` (the derived `PartialEq`: IEEE equality of each `f32`), in a loop over the
/// `f32`s rather than a compare and branch for each (602 B inlined in `handle_other`).
fn same_configure(a: &protocol::Configure, b: &protocol::Configure) -> bool {
    configure_floats(a).iter().zip(&configure_floats(b)).all(|(x, y)| x == y)
        && a.method == b.method
        && a.pose_timeout_us == b.pose_timeout_us
        && a.link_timeout_us == b.link_timeout_us
        && a.mode == b.mode
        && a.telemetry_every == b.telemetry_every
        && a.estimator.is_some() == b.estimator.is_some()
        && a.path_shape == b.path_shape
        && a.failsafe == b.failsafe
        && a.incision.map(|i| i.predict) == b.incision.map(|i| i.predict)
}

fn twist_msg(seq: u32, t_us: u64, t: &Twist) -> DeviceMessage {
    DeviceMessage::Twist(TwistMsg { seq, t_us, v_ee: t.v_ee.into(), w_ee: t.w_ee.into() })
}

impl<const N: usize> App<N> {
    /// A freshly booted application: Idle, nothing configured.
    #[must_use]
    pub const fn new() -> Self {
        Self {
            state: State::Idle,
            helloed: false,
            settings: None,
            period_us: None,
            upload: None,
            controller: Controller::unarmed(),
            armed: false,
            last_seq: None,
            last_t_us: None,
            last_rx_us: None,
            latest: None,
            accepted: None,
            steps: 0,
            shutdown: false,
            estop_input: false,
            last_command_us: None,
            tip_inside: false,
            seq_jump_allowed: false,
            last_reply: None,
            last_configure: None,
            committed_crc: None,
            off_path: false,
            failsafe: None,
            unusable_since_us: None,
            rcm_hold: false,
            carried_at_rest: false,
        }
    }

    /// Whether the host asked the board to end the session (`Shutdown`).
    #[must_use]
    pub fn shutdown_requested(&self) -> bool {
        self.shutdown
    }

    /// Whether the host asked to end the session, once: a board that keeps running
    /// after `Shutdown` (a real one) answers each request with one `Report`.
    pub fn take_shutdown_request(&mut self) -> bool {
        core::mem::take(&mut self.shutdown)
    }

    /// The configured control period, µs: the board's tick period in free-running mode.
    #[must_use]
    pub fn period_us(&self) -> Option<u64> {
        self.period_us
    }

    /// Whether the tip has been past the incision point since this application started
    /// (or [`App::assume_tip_inside`]): a board keeps this across a reset it did not
    /// expect.
    #[must_use]
    pub fn tip_inside(&self) -> bool {
        self.tip_inside
    }

    /// The tip may be inside: the board restarted (a watchdog reset, a fault) after it
    /// had recorded the tip past R. A new approach is refused until power is cycled.
    pub fn assume_tip_inside(&mut self) {
        self.tip_inside = true;
    }

    /// The message a device sends once at boot.
    #[must_use]
    pub fn ready() -> DeviceMessage {
        DeviceMessage::Ready(HELLO)
    }

    /// The supervisor state.
    #[must_use]
    pub fn state(&self) -> State {
        self.state
    }

    /// The committed path, if any (insertion frame).
    #[must_use]
    pub fn path(&self) -> Option<&Path<N>> {
        self.armed.then(|| self.controller.path())
    }

    /// The supervisor's settings (`Configure`), once configured.
    #[must_use]
    pub fn supervision(&self) -> Option<Supervision> {
        self.settings.map(|(_, s)| s)
    }

    /// Whether the motion-enable line may be high at `now_us` (device clock): Running,
    /// or Paused with a moving R (whose steps keep the tool with it), with the last
    /// command computed (from an accepted pose) no more than `pose_timeout_us` ago.
    /// (That pose may itself have been up to `pose_timeout_us` old, so a command is at
    /// most twice that from its measurement.) Low in every other state (Idle,
    /// Configured, Armed, Hold, Done, Retracted, Fault, EStop, and Paused with a fixed
    /// R) and as soon as the commands go stale, before the link watchdog faults.
    #[must_use]
    pub fn motion_allowed(&self, now_us: u64) -> bool {
        let (state, Some((_, sup)), Some(t)) = (self.state, self.settings, self.last_command_us) else {
            return false;
        };
        let stepped_at_rest = matches!(state, State::Paused | State::Done | State::Retracted) && self.moving_incision();
        if !(state == State::Running || stepped_at_rest) {
            return false;
        }
        now_us.saturating_sub(t) <= u64::from(sup.pose_timeout_us)
    }

    /// The hardware E-stop input's level at `now_us`. Asserted, it latches EStop at once
    /// (zero twist, then `EStopInput { asserted: true }`); each change of level is
    /// reported once. Released, it lets a later `Reset` clear the latch.
    pub fn estop_input(&mut self, asserted: bool, now_us: u64, out: &mut Outbox) {
        if asserted && self.state != State::EStop {
            self.state = State::EStop;
            reply_zero_twist(out, self.last_seq.unwrap_or(0), now_us);
        }
        if asserted != self.estop_input {
            self.estop_input = asserted;
            reply(out, DeviceMessage::EStopInput { asserted });
        }
    }

    /// What `GetStatus` is answered, and what a pose at rest gets before its zero twist.
    #[inline(never)] // cold, and shared by both
    fn status(&self) -> DeviceMessage {
        DeviceMessage::Status(StatusMsg {
            state: self.state,
            phase: wire::phase(self.controller.phase()),
            tip_inside: self.tip_inside,
            last_seq: self.last_seq.unwrap_or(0),
        })
    }

    fn latched(&self) -> bool {
        matches!(self.state, State::EStop | State::Fault)
    }

    /// Whether R moves ([`Config::incision`]): a pause then keeps stepping, to keep the
    /// tool with it.
    fn moving_incision(&self) -> bool {
        self.controller.config().incision.is_some()
    }

    #[inline(never)] // inlined at its four callers, 32 B more
    fn at_rest_state(&self) -> State {
        if self.armed {
            State::Armed
        } else if self.settings.is_some() {
            State::Configured
        } else {
            State::Idle
        }
    }

    /// Handles one message received at `now_us` (device clock); replies go to `out`.
    // Not inlined: its frame is on the stack only while a message is handled, not while
    // the link's frames are decoded and authenticated.
    #[inline(never)]
    pub fn handle<C: Clock>(&mut self, message: &HostMessage, now_us: u64, clock: &mut C, out: &mut Outbox) {
        self.last_rx_us = Some(now_us);
        // Idempotent retries: the same pose again, with nothing handled in between and
        // the state it left unchanged (no latch, no timeout since), gets the very same
        // replies, not a new step and not a Hold. Any other message forgets the cache.
        // (In place, never moved: a cached reply is a few hundred bytes, and its copies
        // were on the stack under the control step.)
        let fresh = |c: &CachedReply| {
            self.settings.is_some_and(|(_, sup)| now_us.saturating_sub(c.at_us) <= u64::from(sup.pose_timeout_us))
        };
        if let (HostMessage::Pose(p), Some(c)) = (message, &self.last_reply)
            && c.pose == *p
            && c.state == self.state
            && self.helloed
            && fresh(c)
        {
            copy_replies(out, &c.replies);
            return;
        }
        self.last_reply = None;
        match message {
            HostMessage::Pose(p) if self.helloed => self.handle_pose(p, now_us, clock, out),
            _ => self.handle_other(message, now_us, clock, out),
        }
    }

    /// A pose, after `Hello`: the control step and its replies, cached. Apart from
    /// [`App::handle_other`], so that the frame under the control step is this one's,
    /// not that of every other message's handling.
    #[inline(never)]
    fn handle_pose<C: Clock>(&mut self, p: &PoseMsg, now_us: u64, clock: &mut C, out: &mut Outbox) {
        self.on_pose(p, now_us, out);
        if self.accepted.is_some() {
            self.control(clock, out);
            self.accepted = None;
        }
        twist_last(out);
        let cached =
            self.last_reply.insert(CachedReply { pose: *p, replies: Outbox::new(), state: self.state, at_us: now_us });
        copy_replies(&mut cached.replies, out);
    }

    /// Every message but a pose after `Hello` (and its cached replies).
    #[inline(never)]
    fn handle_other<C: Clock>(&mut self, message: &HostMessage, now_us: u64, clock: &mut C, out: &mut Outbox) {
        let w = message.what();
        let nack = |out: &mut Outbox, reason| {
            reply(out, DeviceMessage::Nack { what: w, reason });
        };
        let ack = |out: &mut Outbox| {
            reply(out, DeviceMessage::Ack { what: w });
        };
        match message {
            HostMessage::EStop => {
                self.state = State::EStop;
                reply_zero_twist(out, self.last_seq.unwrap_or(0), now_us);
                ack(out);
                return;
            }
            HostMessage::Hello(h) => {
                let refused = if h.protocol_version != PROTOCOL_VERSION {
                    Some(NackReason::ProtocolVersionMismatch { device: PROTOCOL_VERSION })
                } else if h.schema_hash != SCHEMA_HASH {
                    Some(NackReason::SchemaMismatch { device: SCHEMA_HASH })
                } else {
                    None
                };
                match refused {
                    // A failed handshake undoes an earlier good one: whoever speaks now
                    // is not the host that was let in. Motion stops, and everything but
                    // `Hello` and `EStop` is refused until a good `Hello`.
                    Some(reason) => {
                        self.helloed = false;
                        if matches!(self.state, State::Running | State::Hold | State::Done) {
                            self.state = State::Armed;
                            reply_zero_twist(out, self.last_seq.unwrap_or(0), now_us);
                        }
                        nack(out, reason);
                    }
                    None => {
                        self.helloed = true;
                        reply(out, DeviceMessage::HelloAck(HELLO));
                    }
                }
                return;
            }
            _ => {}
        }
        if !self.helloed {
            nack(out, NackReason::NoHello);
            // Lockstep: a pose's final reply is its twist. Free-running: a refused pose
            // gets its `Nack` alone.
            let lockstep = self.settings.is_none_or(|(_, s)| s.mode == Mode::Lockstep);
            if let (HostMessage::Pose(p), true) = (message, lockstep) {
                reply_zero_twist(out, p.seq, p.t_us);
            }
            return;
        }
        match message {
            HostMessage::Hello(_) | HostMessage::EStop => {}
            HostMessage::Reset if self.estop_input => nack(out, NackReason::EStopInputAsserted),
            HostMessage::Reset => {
                if self.latched() {
                    self.state = self.at_rest_state();
                }
                if self.rcm_hold {
                    self.rcm_hold = false;
                    self.state = self.at_rest_state();
                }
                self.failsafe = None;
                self.unusable_since_us = None;
                ack(out);
            }
            HostMessage::Heartbeat => ack(out),
            HostMessage::GetStatus => reply(out, self.status()),
            HostMessage::Shutdown => {
                // Stops (the host is leaving: `Armed`, not `Paused`); a latch stays latched.
                if matches!(self.state, State::Running | State::Hold | State::Done | State::Paused) {
                    self.state = State::Armed;
                    self.last_command_us = None;
                }
                self.shutdown = true;
                ack(out);
            }
            HostMessage::Stop => {
                if matches!(self.state, State::Running | State::Hold | State::Done) {
                    // During insertion, a pause at the arc length reached; otherwise
                    // stopped.
                    self.state = if self.tip_inside && self.controller.pause() { State::Paused } else { State::Armed };
                    self.carried_at_rest = false;
                    self.last_command_us = None;
                    reply_zero_twist(out, self.last_seq.unwrap_or(0), now_us);
                }
                ack(out);
            }
            // Not reached: after `Hello` `handle` sends a pose to `handle_pose`, and before
            // it a pose is answered above. (As `HostMessage::Pose(_) => {}`, with `clock`
            // dropped, LLVM inlined differently: 64 B more stack on `noisy-tracker`.)
            HostMessage::Pose(p) => self.handle_pose(p, now_us, clock, out),
            _ if self.latched() => nack(out, NackReason::Latched),
            HostMessage::Retract => match self.on_retract() {
                Ok(()) => ack(out),
                Err(r) => nack(out, r),
            },
            // A repeated `Start` in the state it led to (its `Ack` was lost).
            HostMessage::Start if matches!(self.state, State::Running | State::Hold) => ack(out),
            _ if matches!(self.state, State::Running | State::Hold) => {
                nack(out, NackReason::WrongState { state: self.state })
            }
            // A repeated `Configure`, `PathPoints` or `PathCommit` (its `Ack` was lost):
            // acknowledged again, nothing changes.
            HostMessage::Configure(c)
                if self.last_configure.as_ref().is_some_and(|l| same_configure(l, c))
                    && matches!(self.state, State::Configured | State::Armed) =>
            {
                ack(out)
            }
            HostMessage::PathPoints(chunk) if self.is_last_chunk(chunk) => ack(out),
            HostMessage::PathCommit { crc } if self.upload.is_none() && self.committed_crc == Some(*crc) => ack(out),
            HostMessage::Configure(c) => match self.on_configure(c) {
                Ok(()) => ack(out),
                Err(r) => nack(out, r),
            },
            HostMessage::PathBegin { points } => match self.on_path_begin(*points) {
                Ok(()) => ack(out),
                Err(r) => nack(out, r),
            },
            HostMessage::PathPoints(chunk) => match self.on_path_points(chunk) {
                Ok(()) => ack(out),
                Err(r) => {
                    self.upload = None;
                    nack(out, r);
                }
            },
            HostMessage::PathCommit { crc } => {
                let result = self.on_path_commit(*crc);
                self.upload = None;
                match result {
                    Ok(()) => ack(out),
                    Err(r) => nack(out, r),
                }
            }
            HostMessage::Start => match self.on_start() {
                Ok(()) => ack(out),
                Err(r) => nack(out, r),
            },
        }
    }

    /// `Start`: a new run from the approach, or, with the tip past the incision point,
    /// the stopped insertion resumed. A new approach from inside is refused
    /// ([`NackReason::TipPastIncision`]): its first twists would pull the tool towards R
    /// without the insertion's RCM guarantee.
    #[inline(never)] // cold: its frame stays off the control step's path (the stack)
    fn on_start(&mut self) -> Result<(), NackReason> {
        if !(self.armed && matches!(self.state, State::Armed | State::Done | State::Retracted | State::Paused)) {
            return Err(NackReason::WrongState { state: self.state });
        }
        if self.tip_inside {
            if self.controller.phase() != controller_core::Phase::Insertion {
                // The end of the path reached, the path or configuration replaced
                // since (either restarts the controller at the approach), or a
                // retraction stopped (`Retract` resumes it).
                return Err(NackReason::TipPastIncision);
            }
            // Resume: same path, same insertion frame. Either the robot has held still
            // since the stop, or (a pause with a moving R) it kept executing commands
            // and the estimates hold. The sequence keeps increasing (no replay of an
            // old pose), but may jump once; the time reference starts again.
            if self.state == State::Paused && self.carried_at_rest {
                self.controller.unpause();
            } else {
                self.controller.hold_still();
            }
            self.seq_jump_allowed = true;
        } else {
            self.controller.restart();
            self.last_seq = None;
            self.seq_jump_allowed = false;
            self.off_path = false;
        }
        self.state = State::Running;
        self.last_t_us = None;
        self.latest = None;
        self.last_command_us = None;
        self.steps = 0;
        self.failsafe = None;
        self.unusable_since_us = None;
        self.rcm_hold = false;
        Ok(())
    }

    /// `Retract`: withdraw, keeping the RCM, from a run in progress, held, at the end of
    /// the path, or stopped (`Armed` after a `Stop`, the tip inside). Repeated while
    /// retracting (its `Ack` was lost, or after a `Stop` during it), it goes on.
    #[inline(never)] // cold: its frame stays off the control step's path (the stack)
    fn on_retract(&mut self) -> Result<(), NackReason> {
        let running = matches!(self.state, State::Running | State::Hold);
        let stopped = matches!(self.state, State::Armed | State::Done | State::Paused) && self.armed;
        // (With a fixed R nothing is stepped at rest: as after a stop.)
        let carried =
            self.moving_incision() && matches!(self.state, State::Paused | State::Done) && self.carried_at_rest;
        if !(running || stopped) {
            return Err(NackReason::WrongState { state: self.state });
        }
        if self.state == State::Armed && !self.tip_inside {
            // Never went in (or already out): nothing to withdraw from.
            return Err(NackReason::WrongState { state: self.state });
        }
        let already = self.controller.phase() == controller_core::Phase::Retraction;
        // Off the path (a resume refused): straight out along the axis, no lateral move.
        let started = if self.off_path { self.controller.retract_along_the_axis() } else { self.controller.retract() };
        if !already && !started {
            return Err(NackReason::WrongState { state: self.state });
        }
        if stopped && !carried {
            // The robot has held still since the stop: as a resume.
            self.controller.hold_still();
        }
        if stopped {
            self.seq_jump_allowed = true;
            self.last_t_us = None;
            self.latest = None;
            self.last_command_us = None;
        }
        // After an RCM error past its limit (held): the one motion allowed, along the axis.
        self.rcm_hold = false;
        self.state = State::Running;
        Ok(())
    }

    /// Whether `chunk` is the chunk just received, again (same offset, same points).
    fn is_last_chunk(&self, chunk: &PathPoints) -> bool {
        let Some(up) = &self.upload else { return false };
        let (offset, count) = (usize::from(chunk.offset), usize::from(chunk.count));
        count > 0
            && count <= PATH_CHUNK
            && offset + count == up.points.len()
            && up
                .points
                .get(offset..)
                .is_some_and(|got| got.iter().zip(&chunk.points).all(|(a, b)| [a.x, a.y, a.z] == *b))
    }

    #[inline(never)] // cold: its frame stays off the control step's path (the stack)
    fn on_configure(&mut self, c: &protocol::Configure) -> Result<(), NackReason> {
        let (config, supervision) = wire::configure(c)?;
        if self.armed {
            // Keep the committed path; a configuration it does not suit is refused and
            // changes nothing.
            let points = self.controller.path().len();
            self.controller.set_config(config).map_err(|e| wire::controller_error(e, points))?;
        }
        self.settings = Some((config, supervision));
        // Rounded: 0.01 s is 9,999.9998 µs in f32, and truncating it ran the control
        // timer 100 ppm fast.
        self.period_us = Some(crate::clock::us_of_seconds(config.period_s));
        self.last_configure = Some(*c);
        self.state = self.at_rest_state();
        Ok(())
    }

    #[inline(never)] // cold: its frame stays off the control step's path (the stack)
    fn on_path_begin(&mut self, points: u16) -> Result<(), NackReason> {
        if self.settings.is_none() {
            return Err(NackReason::WrongState { state: self.state });
        }
        let n = usize::from(points);
        if n > N {
            return Err(NackReason::InvalidPath { index: points, problem: protocol::PathProblem::TooManyPoints });
        }
        if n < 2 {
            return Err(NackReason::InvalidPath { index: points, problem: protocol::PathProblem::TooFewPoints });
        }
        self.upload = Some(Upload { expected: points, points: Vec::new() });
        Ok(())
    }

    #[inline(never)] // cold: its frame stays off the control step's path (the stack)
    fn on_path_points(&mut self, chunk: &PathPoints) -> Result<(), NackReason> {
        let up = self.upload.as_mut().ok_or(NackReason::NoUploadInProgress)?;
        let received = u16::try_from(up.points.len()).unwrap_or(u16::MAX);
        if chunk.offset != received {
            return Err(NackReason::ChunkOutOfOrder { expected: received });
        }
        let count = usize::from(chunk.count);
        if count == 0 || count > PATH_CHUNK || usize::from(received) + count > usize::from(up.expected) {
            return Err(NackReason::ChunkPastEnd);
        }
        for p in chunk.points.iter().take(count) {
            up.points.push(Vector3::from(*p)).map_err(|_| NackReason::ChunkPastEnd)?;
        }
        Ok(())
    }

    #[inline(never)] // cold: its frame stays off the control step's path (the stack)
    fn on_path_commit(&mut self, crc: u32) -> Result<(), NackReason> {
        let up = self.upload.as_ref().ok_or(NackReason::NoUploadInProgress)?;
        let received = u16::try_from(up.points.len()).unwrap_or(u16::MAX);
        if received != up.expected {
            return Err(NackReason::PathIncomplete { received });
        }
        let computed = path_crc(up.points.iter().map(|p| [p.x, p.y, p.z]));
        if computed != crc {
            return Err(NackReason::PathCrcMismatch { computed });
        }
        let (config, _) = self.settings.ok_or(NackReason::WrongState { state: self.state })?;
        // In place, checked first: on an error the committed path is untouched.
        self.controller.load(config, &up.points).map_err(|e| wire::controller_error(e, up.points.len()))?;
        self.armed = true;
        self.committed_crc = Some(crc);
        self.state = self.at_rest_state();
        Ok(())
    }

    /// Checks a pose; a lockstep one to control on is left in `accepted`. Not inlined:
    /// its frame (the checks, the pose built) is off the stack during the step.
    #[inline(never)]
    fn on_pose(&mut self, p: &PoseMsg, now_us: u64, out: &mut Outbox) {
        // Only a pose accepted below is stepped on (`handle_pose`).
        self.accepted = None;
        let lockstep = self.settings.is_none_or(|(_, s)| s.mode == Mode::Lockstep);
        let reply_zero = |out: &mut Outbox| {
            if lockstep {
                reply_zero_twist(out, p.seq, p.t_us);
            }
        };
        let nack = |out: &mut Outbox, reason| {
            reply(out, DeviceMessage::Nack { what: What::Pose, reason });
        };
        if self.latched() {
            reply_zero(out);
            return nack(out, NackReason::Latched);
        }
        // At rest: with a moving R stepped like a pause (the tool kept with R), with a
        // fixed R a zero twist.
        let resting = matches!(self.state, State::Done | State::Retracted | State::Paused);
        if resting && !self.moving_incision() {
            // No step runs, so no telemetry: the state goes with each zero twist.
            if self.state == State::Paused {
                nack(out, NackReason::WrongState { state: self.state });
            } else if lockstep {
                reply(out, self.status());
            }
            return reply_zero(out);
        }
        if self.rcm_hold {
            // The RCM error passed its limit: nothing moves until an axial `Retract`.
            reply_zero(out);
            return nack(out, NackReason::Latched);
        }
        let (Some((_, sup)), State::Running | State::Hold | State::Paused | State::Done | State::Retracted) =
            (self.settings, self.state)
        else {
            reply_zero(out);
            return nack(out, NackReason::WrongState { state: self.state });
        };
        // At rest, a pose that cannot be used gives a zero twist and the state stays:
        // the failsafe ladder acts on a run, not on a pause or an end.
        let refuse = |app: &mut Self, out: &mut Outbox, reason| {
            if !resting {
                app.state = State::Hold;
            }
            reply_zero(out);
            nack(out, reason);
            if !resting {
                app.unusable(sup, now_us, out);
            }
        };
        // Plausible sequence numbers and times only, checked against the last accepted
        // pose; a refused pose never becomes the reference, so no single bad value can
        // wedge the run (a `seq` of u32::MAX or a `t_us` of u64::MAX used to).
        match self.last_seq {
            Some(last) if p.seq <= last => return refuse(self, out, NackReason::SequenceNotIncreasing { last }),
            Some(last) if p.seq - last > protocol::MAX_SEQ_STEP && !self.seq_jump_allowed => {
                return refuse(self, out, NackReason::SequenceJump { last });
            }
            // After a resume the jump is free, but not to the top of the range.
            Some(last) if p.seq > u32::MAX / 2 && p.seq - last > protocol::MAX_SEQ_STEP => {
                return refuse(self, out, NackReason::SequenceJump { last });
            }
            None if p.seq > u32::MAX / 2 => return refuse(self, out, NackReason::SequenceJump { last: 0 }),
            _ => {}
        }
        if lockstep {
            let plausible = match self.last_t_us {
                Some(last) => p.t_us > last && p.t_us - last <= u64::from(sup.link_timeout_us),
                None => p.t_us <= protocol::MAX_FIRST_T_US,
            };
            if !plausible {
                return refuse(self, out, NackReason::TimeOutOfRange { last_t_us: self.last_t_us.unwrap_or(0) });
            }
        }
        let pose = match Pose::from_raw(p.position_m, p.orientation_wxyz) {
            Ok(pose) => pose,
            Err(PoseError::NotUnitQuaternion { .. }) => {
                return refuse(self, out, NackReason::NotUnitQuaternion);
            }
            Err(_) => return refuse(self, out, NackReason::NonFinitePose),
        };
        // Its age on arrival, as the host measured it: a difference on the host's clock.
        // `p.t_us` is never compared with `now_us`, which is on the device's clock.
        // A stale pose is well formed (its `seq` and `t_us` passed): it becomes the
        // reference, so that a long tracker dropout, whose frames the host keeps sending
        // older each period, does not make every later pose's time look implausible.
        if p.age_us > sup.pose_timeout_us {
            self.last_seq = Some(p.seq);
            self.seq_jump_allowed = false;
            if lockstep {
                self.last_t_us = Some(p.t_us);
            }
            return refuse(self, out, NackReason::StalePose);
        }
        self.last_seq = Some(p.seq);
        self.seq_jump_allowed = false;
        let incision = wire::incision_observation(p);
        if incision.is_some_and(|i| !i.position_world_m.iter().all(|c| c.is_finite())) {
            return refuse(self, out, NackReason::NonFinitePose);
        }
        if lockstep {
            self.last_t_us = Some(p.t_us);
            let m = Measurement { pose, seq: p.seq, t_us: p.t_us, age_us: p.age_us, incision };
            self.accepted = Some(m);
        } else {
            self.latest = Some(LatestPose { pose, seq: p.seq, rx_us: now_us, age_us: p.age_us, incision });
        }
    }

    /// A free-running tick's fresh measurement `m`, stepped on as a lockstep pose is:
    /// through `self.accepted`, cleared after.
    fn control_on<C: Clock>(&mut self, m: Measurement, clock: &mut C, out: &mut Outbox) {
        self.accepted = Some(m);
        self.control(clock, out);
        self.accepted = None;
    }

    /// One control step on `self.accepted` (nothing if it is `None` or no path is
    /// committed): the twist (saturated), the configured action
    /// (`failsafe.rcm_error_limit`) if the RCM error is past the limit, telemetry when
    /// due. What follows the step is in calls of their own ([`App::stepped`],
    /// [`App::refused`]), so that this frame, under the step's, holds little more than
    /// the step's result.
    fn control<C: Clock>(&mut self, clock: &mut C, out: &mut Outbox) {
        let Some(m) = &self.accepted else {
            return;
        };
        if !self.armed {
            return;
        }
        let (seq, t_us, age_us) = (m.seq, m.t_us, m.age_us);
        // `black_box`: the step reads the pose and R's observation where they are, in
        // `self.accepted` (no copy in this frame, which is under the step's). Seen
        // through, fat LTO specialises the step on the firmware static's address: +17
        // instructions an approach step and a `.text` over 48 KB (49,228 B, mps2-an386;
        // docs/FIRMWARE.md). The values are the same either way.
        let pose = core::hint::black_box(&m.pose);
        let incision = core::hint::black_box(m.incision.as_ref());
        let ctl = &mut self.controller;
        let c0 = clock.cycles();
        let result = controller_core::compiled::step_observed(ctl, pose, t_us, age_us, incision);
        let step_cycles = clock.cycles().wrapping_sub(c0);
        match &result {
            Ok(o) => self.stepped(o, seq, t_us, step_cycles, clock, out),
            Err(e) => self.refused(e, seq, t_us, clock, out),
        }
    }

    /// A step refused (`e`) on the accepted measurement (`seq`, `t_us`): a zero twist,
    /// why, and the failsafe ladder.
    #[inline(never)] // off the step's frame
    fn refused<C: Clock>(
        &mut self,
        e: &controller_core::StepError,
        seq: u32,
        t_us: u64,
        clock: &mut C,
        out: &mut Outbox,
    ) {
        // (Set: a step runs only once configured. If not, still a pose's twist: zero.)
        let Some((_, sup)) = self.settings else {
            reply_zero_twist(out, seq, t_us);
            return;
        };
        match *e {
            controller_core::StepError::OffPathToResume { error_m } => {
                // Too far to resume: stopped again, the reason said. `Retract` goes out
                // along the axis from here.
                self.state = State::Armed;
                self.off_path = true;
                reply_zero_twist(out, seq, t_us);
                let reason = NackReason::OffPathToResume { error_um: (error_m * 1e6) as u32 };
                reply(
                    out,
                    if sup.mode == Mode::Lockstep {
                        DeviceMessage::Nack { what: What::Pose, reason }
                    } else {
                        DeviceMessage::Held { reason }
                    },
                );
            }
            _ => {
                let resting = matches!(self.state, State::Done | State::Retracted | State::Paused);
                if !resting {
                    self.state = State::Hold;
                }
                reply_zero_twist(out, seq, t_us);
                // Lockstep: the reply to that pose. Free-running: the tick's own report,
                // never mistaken for the reply to a request.
                reply(
                    out,
                    if sup.mode == Mode::Lockstep {
                        DeviceMessage::Nack { what: What::Pose, reason: NackReason::PoseRefused }
                    } else {
                        DeviceMessage::Held { reason: NackReason::PoseRefused }
                    },
                );
                if !resting {
                    let now_us = clock.now_us();
                    self.unusable(sup, now_us, out);
                }
            }
        }
    }

    /// A step's output `out_step` on the accepted measurement (`seq`, `t_us`), the step taking
    /// `step_cycles`: the twist (saturated), the configured action if the RCM error is
    /// past the limit, telemetry when due.
    #[inline(never)] // off the step's frame
    fn stepped<C: Clock>(
        &mut self,
        out_step: &controller_core::Output,
        seq: u32,
        t_us: u64,
        step_cycles: u32,
        clock: &mut C,
        out: &mut Outbox,
    ) {
        // (Set: a step runs only once configured. If not, still a pose's twist: zero.)
        let Some((_, sup)) = self.settings else {
            reply_zero_twist(out, seq, t_us);
            return;
        };
        // A command: the tracking is back; a Hold it caused is over.
        self.unusable_since_us = None;
        if matches!(self.failsafe, Some((FailsafeAction::Hold, Trigger::TrackingLost | Trigger::LinkSilent))) {
            self.failsafe = None;
        }
        // Before anything can return: a step in insertion means the tip went in, even
        // if that step faults; a retraction that ended means it is out. (A retraction
        // from the approach, the tip never in, is not held to the RCM limit.)
        let was_inside = self.tip_inside;
        match out_step.phase {
            // A retraction only ever brings the tip out.
            controller_core::Phase::Approach | controller_core::Phase::Retraction => {}
            controller_core::Phase::Retracted => {
                self.tip_inside = false;
                self.off_path = false;
            }
            _ => self.tip_inside = true,
        }
        // (Nor is an axial retraction: it cannot change the RCM error, only end it.)
        let held_to_rcm = out_step.phase == controller_core::Phase::Insertion
            || (out_step.phase == controller_core::Phase::Retraction && was_inside && !self.off_path);
        if held_to_rcm && !(out_step.telemetry.rcm_error_m <= sup.rcm_fault_limit_m) {
            // This step's twist is not sent: zero, and the configured action.
            reply_zero_twist(out, seq, t_us);
            if !self.take_failsafe(Trigger::RcmErrorLimit, sup.failsafe.rcm_error_limit, out) {
                // A more severe action is in force (a retraction): it goes on, along the
                // tool axis only from now on.
                self.off_path = true;
                if self.controller.phase() == controller_core::Phase::Retraction {
                    self.controller.retract_along_the_axis();
                }
            }
            return;
        }
        if out_step.phase == controller_core::Phase::Retracted {
            self.failsafe = None;
        }
        self.state = match out_step.phase {
            controller_core::Phase::Done => State::Done,
            controller_core::Phase::Retracted => State::Retracted,
            controller_core::Phase::Insertion if self.state == State::Paused => State::Paused,
            _ => State::Running,
        };
        if matches!(self.state, State::Running)
            || (self.moving_incision() && matches!(self.state, State::Paused | State::Done | State::Retracted))
        {
            self.last_command_us = Some(clock.now_us());
        }
        // Commands executed up to the end, or through the pause: the estimates hold.
        self.carried_at_rest = matches!(self.state, State::Paused | State::Done);
        // The controller saturates already; this is the firmware's own guarantee.
        let config = self.controller.config();
        let (twist, _) = out_step.twist_ee.saturated(config.max_linear_speed_m_s, config.max_angular_speed_rad_s);
        reply(out, twist_msg(seq, t_us, &twist));
        self.steps = self.steps.wrapping_add(1);
        if sup.telemetry_every > 0 && self.steps.is_multiple_of(u32::from(sup.telemetry_every)) {
            let t = &out_step.telemetry;
            reply(
                out,
                DeviceMessage::Telemetry(TelemetryMsg {
                    seq,
                    phase: wire::phase(out_step.phase),
                    state: self.state,
                    e1: t.e1.into(),
                    e2: t.e2_m.into(),
                    rcm_error: t.rcm_error_m,
                    path_error: t.path_error_m,
                    s: t.arc_length_m,
                    saturated: t.saturated,
                    step_cycles,
                }),
            );
        }
    }

    /// The periodic tick at `now_us`: the link watchdog, and the control step in
    /// free-running mode.
    pub fn tick<C: Clock>(&mut self, now_us: u64, clock: &mut C, out: &mut Outbox) {
        let Some((_, sup)) = self.settings else {
            return;
        };
        if matches!(self.state, State::Paused | State::Done | State::Retracted) {
            return self.tick_at_rest(now_us, sup, clock, out);
        }
        if !matches!(self.state, State::Running | State::Hold) {
            return;
        }
        if let Some(rx) = self.last_rx_us {
            let silent_us = now_us.saturating_sub(rx);
            let timeout_us = u64::from(sup.link_timeout_us);
            if silent_us > timeout_us {
                // Hold at once; the configured action when it has lasted that much more.
                // Nothing is stepped while the link is silent.
                let mut changed = self.take_failsafe(Trigger::LinkSilent, FailsafeAction::Hold, out);
                if silent_us > timeout_us + u64::from(sup.failsafe.link_escalate_after_us) {
                    changed |= self.take_failsafe(Trigger::LinkSilent, sup.failsafe.link_silent, out);
                }
                if changed {
                    if self.state == State::Running {
                        self.state = State::Hold;
                    }
                    reply_zero_twist(out, self.last_seq.unwrap_or(0), now_us);
                }
                return;
            }
        }
        if sup.mode != Mode::FreeRunning {
            return;
        }
        match self.latest.and_then(|l| l.fresh_at(now_us, sup.pose_timeout_us)) {
            Some(m) => self.control_on(m, clock, out),
            None => {
                self.state = State::Hold;
                reply_zero_twist(out, self.last_seq.unwrap_or(0), now_us);
                reply(out, DeviceMessage::Held { reason: NackReason::StalePose });
                self.unusable(sup, now_us, out);
            }
        }
    }

    /// The tick at rest (Paused, Done, Retracted), free-running with a moving R: the
    /// latest pose stepped while it is fresh (a pause at zero tissue speed; at the end,
    /// or retracted, R's velocity only), a zero twist once it is not (no failsafe
    /// action: nothing advances). Lockstep, or a fixed R: nothing.
    #[inline(never)] // cold: its frame stays off the control step's path (the stack)
    fn tick_at_rest<C: Clock>(&mut self, now_us: u64, sup: Supervision, clock: &mut C, out: &mut Outbox) {
        if sup.mode != Mode::FreeRunning || !self.moving_incision() {
            return;
        }
        match self.latest.and_then(|l| l.fresh_at(now_us, sup.pose_timeout_us)) {
            Some(m) => self.control_on(m, clock, out),
            None => reply_zero_twist(out, self.last_seq.unwrap_or(0), now_us),
        }
    }

    /// A pose gave no command at `now_us`: if none has for longer than
    /// `failsafe.tracking_lost_after_us`, the tracking-lost action.
    fn unusable(&mut self, sup: Supervision, now_us: u64, out: &mut Outbox) {
        let since = *self.unusable_since_us.get_or_insert(now_us);
        if now_us.saturating_sub(since) > u64::from(sup.failsafe.tracking_lost_after_us) {
            self.take_failsafe(Trigger::TrackingLost, sup.failsafe.tracking_lost, out);
        }
    }

    /// Takes `action` for `trigger`, unless an action at least as severe is in force
    /// (the most severe active one wins); reports it. Returns whether it was taken. The
    /// caller sends the zero twist.
    fn take_failsafe(&mut self, trigger: Trigger, action: FailsafeAction, out: &mut Outbox) -> bool {
        if self.failsafe.is_some_and(|(a, _)| a >= action) {
            return false;
        }
        self.failsafe = Some((action, trigger));
        reply(out, DeviceMessage::Failsafe { trigger, action });
        if trigger == Trigger::LinkSilent {
            // The host went silent: when it speaks again its clock and sequence may have
            // moved on, and the robot has held still meanwhile (as after a `Stop`).
            self.controller.hold_still();
            self.last_t_us = None;
            self.seq_jump_allowed = true;
        }
        let rcm = trigger == Trigger::RcmErrorLimit;
        self.off_path |= rcm;
        match action {
            FailsafeAction::Hold => {
                self.state = State::Hold;
                self.rcm_hold = rcm;
            }
            FailsafeAction::Retract => {
                self.rcm_hold = false;
                if self.controller.phase() != controller_core::Phase::Retraction {
                    if self.off_path {
                        self.controller.retract_along_the_axis();
                    } else {
                        self.controller.retract();
                    }
                }
                // Steps again as soon as a usable pose comes (never blind).
                self.state = if rcm { State::Running } else { State::Hold };
            }
            FailsafeAction::EStop => {
                self.state = State::Fault;
                let code = match trigger {
                    Trigger::TrackingLost => FaultCode::TrackingLost,
                    Trigger::LinkSilent => FaultCode::LinkSilent,
                    Trigger::RcmErrorLimit => FaultCode::RcmErrorLimit,
                };
                reply(out, DeviceMessage::Fault { code });
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::same_configure;
    use protocol::{Configure, EstimatorMsg, Failsafe, IncisionMotionMsg, Method, Mode, PathShape};

    fn base() -> Configure {
        Configure {
            method: Method::Precise,
            lambda_per_s: 0.3,
            gamma: 0.3,
            beta_per_s: -1.0,
            v_tissue_m_s: 0.001,
            period_s: 0.1,
            tool_length_m: 0.2,
            incision_point_world_m: [0.45, 0.05, 0.1],
            phase_switch_tolerance_m: 1e-4,
            max_linear_speed_m_s: 0.1,
            max_angular_speed_rad_s: 1.0,
            min_lever_arm_m: 1e-4,
            rcm_fault_limit_m: 1e-3,
            pose_timeout_us: 200_000,
            link_timeout_us: 1_000_000,
            mode: Mode::Lockstep,
            telemetry_every: 3,
            estimator: None,
            path_shape: PathShape::Smooth,
            retract_speed_m_s: 0.002,
            retract_clearance_m: 0.005,
            resume_tolerance_m: 5e-4,
            failsafe: Failsafe::DEFAULT,
            incision: None,
        }
    }

    const ESTIMATOR: EstimatorMsg = EstimatorMsg {
        gain: 0.5,
        gate_position_m: 0.01,
        gate_rotation_rad: 0.1,
        max_prediction_s: 0.5,
        robot_latency_s: 0.0,
        robot_lag_s: 0.0,
    };
    const INCISION: IncisionMotionMsg =
        IncisionMotionMsg { observation_noise_m: 1e-4, jerk_rms_m_s3: 1.0, max_prediction_s: 0.5, predict: true };

    /// Every field changed alone, to each of a few values (±0, NaN, ∞, another), on
    /// either side: the same answer as the derived `PartialEq`.
    #[test]
    fn same_configure_is_the_derived_equality() {
        type Set = fn(&mut Configure, f32);
        let sets: [Set; 37] = [
            |c, v| c.lambda_per_s = v,
            |c, v| c.gamma = v,
            |c, v| c.beta_per_s = v,
            |c, v| c.v_tissue_m_s = v,
            |c, v| c.period_s = v,
            |c, v| c.tool_length_m = v,
            |c, v| c.incision_point_world_m[0] = v,
            |c, v| c.incision_point_world_m[1] = v,
            |c, v| c.incision_point_world_m[2] = v,
            |c, v| c.phase_switch_tolerance_m = v,
            |c, v| c.max_linear_speed_m_s = v,
            |c, v| c.max_angular_speed_rad_s = v,
            |c, v| c.min_lever_arm_m = v,
            |c, v| c.rcm_fault_limit_m = v,
            |c, v| c.retract_speed_m_s = v,
            |c, v| c.retract_clearance_m = v,
            |c, v| c.resume_tolerance_m = v,
            |c, v| c.estimator.get_or_insert(ESTIMATOR).gain = v,
            |c, v| c.estimator.get_or_insert(ESTIMATOR).gate_position_m = v,
            |c, v| c.estimator.get_or_insert(ESTIMATOR).gate_rotation_rad = v,
            |c, v| c.estimator.get_or_insert(ESTIMATOR).max_prediction_s = v,
            |c, v| c.estimator.get_or_insert(ESTIMATOR).robot_latency_s = v,
            |c, v| c.estimator.get_or_insert(ESTIMATOR).robot_lag_s = v,
            |c, v| c.incision.get_or_insert(INCISION).observation_noise_m = v,
            |c, v| c.incision.get_or_insert(INCISION).jerk_rms_m_s3 = v,
            |c, v| c.incision.get_or_insert(INCISION).max_prediction_s = v,
            |c, v| c.incision.get_or_insert(INCISION).predict = v > 0.0,
            |c, v| c.estimator = (v > 0.0).then_some(ESTIMATOR),
            |c, v| c.incision = (v > 0.0).then_some(INCISION),
            |c, v| c.method = if v > 0.0 { Method::Paper } else { Method::Precise },
            |c, v| c.mode = if v > 0.0 { Mode::FreeRunning } else { Mode::Lockstep },
            |c, v| c.path_shape = if v > 0.0 { PathShape::Polyline } else { PathShape::Smooth },
            |c, v| c.pose_timeout_us = v.to_bits(),
            |c, v| c.link_timeout_us = v.to_bits(),
            |c, v| c.telemetry_every = v.to_bits() as u16,
            |c, v| c.failsafe.tracking_lost_after_us = v.to_bits(),
            |c, v| c.failsafe.link_escalate_after_us = v.to_bits(),
        ];
        let values = [0.0, -0.0, f32::NAN, f32::INFINITY, 1.0, 0.3];
        let starts = [base(), Configure { estimator: Some(ESTIMATOR), incision: Some(INCISION), ..base() }];
        for start in starts {
            assert!(same_configure(&start, &start));
            for (k, set) in sets.iter().enumerate() {
                for (&u, &v) in values.iter().flat_map(|u| values.iter().map(move |v| (u, v))) {
                    let (mut a, mut b) = (start, start);
                    set(&mut a, u);
                    set(&mut b, v);
                    assert_eq!(same_configure(&a, &b), a == b, "field {k}, {u} against {v}");
                    assert_eq!(same_configure(&b, &a), b == a, "field {k}, {v} against {u}");
                }
            }
        }
    }
}
