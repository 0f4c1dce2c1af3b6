//! # firmware
//!
//! The RCM controller firmware as a library: [`App`] is the supervisor around
//! `controller-core`'s controller, [`Firmware`] drives it over a [`Link`] (serial or
//! CAN) with a [`Clock`] and the hardware [`SafetyLines`] (embedded-hal pins), and
//! authenticates every frame with the board's link key before the `App` sees it
//! (`protocol::auth`: only `EStop` may come unsigned). Nothing here touches hardware, so the very same code runs in
//! host tests and in the host simulator's closed loop, and on a board behind a thin
//! board layer.
//!
//! | module | what it holds |
//! |---|---|
//! | [`app`] | the supervisor: handshake, configuration, path upload, lockstep and free-running control, Hold, Fault, EStop |
//! | [`link`] | the [`Link`] trait, [`SerialLink`] (embedded-io) and [`CanLink`] (embedded-can) |
//! | [`queued`] | the main-context end of an interrupt-driven link: lock-free RX/TX queues |
//! | [`lines`] | the hardware safety lines (E-stop in, motion enable out, status LED) via embedded-hal |
//! | [`timing`] | the control period and pose → twist latency, measured on the device clock |
//! | [`wire`] | wire ↔ controller types, with the `Nack` reasons |
//! | [`clock`] | the [`Clock`] trait; [`clock::Timebase`], a 32-bit hardware counter as 64-bit µs without a 64-bit division |
//!
//! Memory: an `App<N>` holds one path of `N` points (32 bytes a point) and an upload
//! buffer of `N` points (12 bytes a point): about 22 KiB for `N = 512`. Keep it in static
//! memory: the boards build their [`Firmware`] in a `static` with the `const`
//! [`Firmware::unstarted`] and start it in place ([`Firmware::start`]), so it is never on
//! the stack at any optimisation level; a path commit loads the points into it in place,
//! so the stack stays small (see `docs/FIRMWARE.md` for the figure measured under QEMU).
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing))]

pub mod app;
pub mod clock;
pub mod lines;
pub mod link;
pub mod queued;
pub mod timing;
pub mod wire;

pub use app::{App, Outbox};
pub use clock::Clock;
pub use lines::{EStopPolarity, SafetyLines};
pub use link::{CanLink, Envelope, Link, SerialLink};
pub use queued::{QueuedCan, QueuedSerial};

use embedded_hal::digital::{InputPin, OutputPin};
use protocol::can::CanMessage;
use protocol::{
    AuthError, Authenticator, DEVICE_ENVELOPE_MAX, DeviceMessage, HostFrame, HostMessage, LinkKey, Mode, NackReason,
    State,
};
use timing::PeriodStats;

/// Path capacity of the firmware build, points.
pub const PATH_CAPACITY: usize = 512;
// The control step of this capacity is the one compiled in controller-core (at its
// speed optimisation level; this crate is optimised for size).
const _: () = assert!(PATH_CAPACITY == controller_core::compiled::FIRMWARE_PATH_CAPACITY);

/// How late a free-running control step may be, beyond one period, before the watchdog
/// stops being fed, µs.
pub const CONTROL_LATE_US: u64 = 10_000;

// The next three are not inlined: the decoder's buffers, the MAC's and the handling of
// the message are on the stack one after the other, never together (the control step
// runs below the handling).

/// The next frame from `link`, into `frame`; whether there was one. Written in place:
/// returned by value, the frame was copied twice more in `Firmware::poll`'s frame at
/// opt-level "z" (three 116-byte copies on the stack under the control step).
#[inline(never)]
fn receive<L: Link>(link: &mut L, now_us: u64, frame: &mut HostFrame) -> Result<bool, L::Error> {
    Ok(match link.receive(now_us)? {
        Some(f) => {
            *frame = f;
            true
        }
        None => false,
    })
}

/// Whether `frame`, received as `body`, opens ([`Authenticator::open_host_received`]:
/// the tag is checked over the bytes received, so the firmware has no serialiser of the
/// host's messages). The message it opens to is always `frame.message()` (the one in
/// the envelope, an `EStop` included), so only whether it opens is kept.
#[inline(never)]
fn open_host(auth: &mut Authenticator, frame: &HostFrame, body: &[u8]) -> Result<(), AuthError> {
    auth.open_host_received(frame, body).map(|_| ())
}

/// Seals `message` with the link key (plain without one) and sends it. Not inlined: the
/// envelope and the frame's buffer are on the stack only while it runs.
#[inline(never)]
fn seal_and_send<L: Link>(auth: &mut Authenticator, link: &mut L, message: &DeviceMessage) -> Result<(), L::Error> {
    let mut buf = [0u8; DEVICE_ENVELOPE_MAX];
    // Cannot fail: the buffer is sized from MaxSize.
    let Some(bytes) = auth.seal_device_into(message, &mut buf) else { return Ok(()) };
    link.send(Envelope { bytes, can_id: message.can_id() })
}

/// The application on a link, with a clock and the safety lines.
#[derive(Debug)]
pub struct Firmware<L, C, E, M, S, const N: usize = PATH_CAPACITY> {
    app: App<N>,
    link: L,
    clock: C,
    lines: SafetyLines<E, M, S>,
    period: PeriodStats,
    /// A poll ran to its end since the last watchdog check.
    polled: bool,
    /// Start of the last free-running control step (or of the run), device µs.
    last_step_us: Option<u64>,
    /// Lockstep poses answered with their twist, since boot.
    pose_replies: u32,
    /// The link's authentication: the key, the device's counter, the host's last.
    auth: Authenticator,
    /// Frames refused by authentication since boot.
    auth_refused: u32,
    /// The replies to what is being handled (here, not on the stack: the control step
    /// runs below the frames that would hold them).
    out: Outbox,
    /// The frame being handled, received in place (here, not on the stack, for the
    /// same reason: 116 bytes of `poll`'s frame were under the control step).
    frame: HostFrame,
}

impl<L: Link, C: Clock, E: InputPin, M: OutputPin, S: OutputPin, const N: usize> Firmware<L, C, E, M, S, N> {
    /// A booted firmware with motion disabled; call [`Firmware::boot`] to announce it.
    /// `key` is the link key from the board's key page; `None` (a blank page): the
    /// firmware takes only `EStop` and answers everything else `Nack(NoKey)`.
    pub fn new(link: L, clock: C, lines: SafetyLines<E, M, S>, key: Option<LinkKey>) -> Self {
        let mut fw = Self::unstarted(link, clock, lines);
        fw.start(key);
        fw
    }

    /// A firmware not started yet, with no key: `const`, so that a board builds it
    /// where it stays, in a `static`, and never on the stack (a `Firmware` holds the
    /// whole path: built at run time and moved into its static, it took a frame of its
    /// size, ~26 KB, at some optimisation levels). Call [`Firmware::start`] on it, in
    /// place, before anything else.
    pub const fn unstarted(link: L, clock: C, lines: SafetyLines<E, M, S>) -> Self {
        Self {
            app: App::new(),
            link,
            clock,
            lines,
            period: PeriodStats::new(),
            polled: false,
            last_step_us: None,
            pose_replies: 0,
            auth: Authenticator::new(None, 1),
            auth_refused: 0,
            out: Outbox::new(),
            frame: HostFrame::Plain(HostMessage::EStop),
        }
    }

    /// Starts the firmware in place, with motion disabled: takes `key` (the link key
    /// from the board's key page; `None`, a blank page: the firmware takes only `EStop`
    /// and answers everything else `Nack(NoKey)`) and drives motion-enable low. Then
    /// call [`Firmware::boot`] to announce it.
    pub fn start(&mut self, key: Option<LinkKey>) {
        // The device's counter starts at 1 at every boot; the host resets what it
        // expects when it sees `Ready`.
        self.auth = Authenticator::new(key, 1);
        self.lines.set_motion_enable(false);
    }

    /// Sends `Ready`.
    ///
    /// # Errors
    /// The link's error.
    pub fn boot(&mut self) -> Result<(), L::Error> {
        self.lines.set_motion_enable(false);
        self.send(&App::<N>::ready())
    }

    /// Sends one message, sealed with the link key (plain without one).
    ///
    /// # Errors
    /// The link's error.
    pub fn send(&mut self, message: &DeviceMessage) -> Result<(), L::Error> {
        seal_and_send(&mut self.auth, &mut self.link, message)
    }

    /// Sends the replies in `self.out`, in order.
    fn send_out(&mut self) -> Result<(), L::Error> {
        for m in &self.out {
            seal_and_send(&mut self.auth, &mut self.link, m)?;
        }
        Ok(())
    }

    /// After a reset the board did not expect, when it had recorded the tip past the
    /// incision point before it: no new approach until power is cycled
    /// ([`App::assume_tip_inside`]).
    pub fn assume_tip_inside(&mut self) {
        self.app.assume_tip_inside();
    }

    /// Frames refused by authentication since boot.
    pub fn auth_refused(&self) -> u32 {
        self.auth_refused
    }

    /// Reads the E-stop input first (an asserted input latches EStop before any message
    /// is looked at), then handles every message that has arrived, then drives the
    /// outputs.
    ///
    /// # Errors
    /// The link's error (the outputs are driven all the same).
    // Not inlined (nor `tick`): inlined into a board's main loop, the locals of every
    // message handler added up in its frame, below which the control step then ran.
    #[inline(never)]
    pub fn poll(&mut self) -> Result<(), L::Error> {
        let result = self.check_estop().and_then(|()| self.handle_messages());
        self.drive_outputs();
        self.polled |= result.is_ok();
        result
    }

    fn handle_messages(&mut self) -> Result<(), L::Error> {
        loop {
            let now = self.clock.now_us();
            if !receive(&mut self.link, now, &mut self.frame)? {
                return Ok(());
            }
            let was_controlling = self.controlling();
            self.out.clear();
            // Whatever it opens to is the message in the envelope (an `EStop` in any).
            let message = self.frame.message();
            let is_pose = matches!(message, HostMessage::Pose(_));
            match open_host(&mut self.auth, &self.frame, self.link.body()) {
                Ok(()) => self.app.handle(message, now, &mut self.clock, &mut self.out),
                Err(e) => {
                    // Not a message from the host: one `Nack`, nothing else, and it
                    // does not even count as a sign of life for the link watchdog.
                    self.auth_refused = self.auth_refused.saturating_add(1);
                    let reason = match e {
                        AuthError::Unauthenticated => NackReason::Unauthenticated,
                        AuthError::Replayed { last } => NackReason::Replayed { last_counter: last },
                        AuthError::NoKey => NackReason::NoKey,
                    };
                    let _ = self.out.push(DeviceMessage::Nack { what: message.what(), reason });
                }
            }
            self.on_state_change(was_controlling, now);
            let lockstep_pose = is_pose && self.app.supervision().is_none_or(|s| s.mode == Mode::Lockstep);
            self.send_out()?;
            if lockstep_pose && self.out.iter().any(|m| matches!(m, DeviceMessage::Twist(_))) {
                self.pose_replies = self.pose_replies.wrapping_add(1);
            }
        }
    }

    fn check_estop(&mut self) -> Result<(), L::Error> {
        let asserted = self.lines.estop_asserted();
        let now = self.clock.now_us();
        let was_controlling = self.controlling();
        self.out.clear();
        self.app.estop_input(asserted, now, &mut self.out);
        self.on_state_change(was_controlling, now);
        self.send_out()
    }

    /// Running or Hold: the states in which control steps are due.
    fn controlling(&self) -> bool {
        matches!(self.app.state(), State::Running | State::Hold)
    }

    fn on_state_change(&mut self, was_controlling: bool, now_us: u64) {
        match (was_controlling, self.controlling()) {
            (false, true) => self.last_step_us = Some(now_us),
            (true, false) => self.period.break_series(),
            _ => {}
        }
    }

    fn drive_outputs(&mut self) {
        let now = self.clock.now_us();
        self.lines.set_motion_enable(self.app.motion_allowed(now));
        self.lines.set_led(lines::led_on(self.app.state(), now));
    }

    /// The periodic tick (link watchdog; the control step in free-running mode), with
    /// the E-stop input read first and the outputs driven after.
    ///
    /// # Errors
    /// The link's error.
    #[inline(never)]
    pub fn tick(&mut self) -> Result<(), L::Error> {
        let result = self.check_estop().and_then(|()| self.run_tick());
        self.drive_outputs();
        result
    }

    fn run_tick(&mut self) -> Result<(), L::Error> {
        let now = self.clock.now_us();
        let free_running = self.app.supervision().is_some_and(|s| s.mode == Mode::FreeRunning);
        let was_controlling = self.controlling();
        if free_running && was_controlling {
            let period_ns = self.app.period_us().unwrap_or(0).saturating_mul(1000);
            let now_ns = self.clock.now_ns();
            self.period.step_started(now_ns, period_ns);
            self.last_step_us = Some(now);
        }
        self.out.clear();
        self.app.tick(now, &mut self.clock, &mut self.out);
        self.on_state_change(was_controlling, now);
        self.send_out()
    }

    /// Whether the hardware watchdog may be fed now: a poll ran to its end since the
    /// last check (the main loop and the link made progress) and, while a free-running
    /// run is controlling, its last control step started no more than one period plus
    /// [`CONTROL_LATE_US`] ago. Each call starts a new check.
    pub fn watchdog_may_feed(&mut self) -> bool {
        let polled = core::mem::take(&mut self.polled);
        let now = self.clock.now_us();
        let free_running = self.app.supervision().is_some_and(|s| s.mode == Mode::FreeRunning);
        let control_ok = !(free_running && self.controlling())
            || self.last_step_us.is_some_and(|t| {
                now.saturating_sub(t) <= self.app.period_us().unwrap_or(0).saturating_add(CONTROL_LATE_US)
            });
        polled && control_ok
    }

    /// Intervals between free-running control-step starts.
    pub fn period_stats(&self) -> &PeriodStats {
        &self.period
    }

    /// Lockstep poses answered with their twist since boot (wrapping): a board that
    /// times replies compares it before and after a poll.
    pub fn pose_replies(&self) -> u32 {
        self.pose_replies
    }

    /// Whether the host asked to end the session (`Shutdown`), once.
    pub fn take_shutdown_request(&mut self) -> bool {
        self.app.take_shutdown_request()
    }

    /// The application.
    pub fn app(&self) -> &App<N> {
        &self.app
    }

    /// The safety lines.
    pub fn lines(&self) -> &SafetyLines<E, M, S> {
        &self.lines
    }

    /// The safety lines, mutable (a test asserts the E-stop through them).
    pub fn lines_mut(&mut self) -> &mut SafetyLines<E, M, S> {
        &mut self.lines
    }

    /// The link.
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// The clock.
    pub fn clock_mut(&mut self) -> &mut C {
        &mut self.clock
    }
}
