//! A host session with the firmware over a virtual link, as a real host runs it:
//! wait for `Ready`, `Hello`, `Configure`, upload the path in chunks, `PathCommit`,
//! `Start`, then one `Pose` per period, each answered by one `Twist`, and `Stop`.
//!
//! The firmware is the real `firmware::Firmware` (its `App`, its `SerialLink` or
//! `CanLink`), running in this process on the simulated clock.

use std::cell::Cell;
use std::convert::Infallible;
use std::rc::Rc;

use firmware::{CanLink, Clock, Firmware, Link, SerialLink};
use nalgebra::Vector3;
use protocol::can::{ClassicFrame, FdFrame};
use protocol::{
    Configure, DeviceMessage, HELLO, HostMessage, LinkKey, NackReason, PATH_CHUNK, PathPoints, PoseMsg, State,
    TelemetryMsg, TwistMsg, What, path_crc,
};

use crate::keys::{HostAuth, random_key};
use crate::link::{BusEnd, CanHost, HostEnd, PipeEnd, SerialHost, bus_pair, pipe_pair};

/// How the host reaches the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkKind {
    /// In-process `Controller::step`, no firmware, no link.
    Direct,
    /// The firmware over a byte pipe (CRC-32 + COBS frames).
    Serial,
    /// The firmware over classic CAN (8-byte frames).
    Can,
    /// The firmware over CAN FD (64-byte frames).
    CanFd,
}

impl LinkKind {
    /// Its name, in logs, in scenario files and on host-sim's command line.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Direct => "direct",
            Self::Serial => "serial",
            Self::Can => "can",
            Self::CanFd => "canfd",
        }
    }
}

/// The supervisor settings the host sends along with the controller configuration
/// (the firmware's own type, so both sides mean the same fields and defaults).
pub use firmware::wire::Supervision;

/// The `Configure` message for a controller configuration (the firmware's own mapping,
/// the inverse of the one it checks incoming messages with).
pub use firmware::wire::configure_message;

/// Why a session step failed.
#[derive(Debug, Clone, PartialEq)]
pub enum SessionError {
    /// The device refused a request.
    Nack {
        /// Which request.
        what: What,
        /// Why.
        reason: NackReason,
    },
    /// The device was built from another protocol version or other message definitions:
    /// the host refuses it rather than misread its fields.
    DeviceMismatch {
        /// What the device announced.
        device: protocol::Hello,
    },
    /// The device announced itself again (`Ready`) in the middle of the session: it
    /// rebooted (watchdog reset, power cycle) and has lost the session.
    DeviceRebooted {
        /// The request it was answering.
        what: What,
    },
    /// No final reply in time: the firmware is lost, hung or not running, or the link
    /// lost the request or its reply.
    NoAnswer {
        /// Which request.
        what: What,
    },
    /// No final reply came, but the device sent frames this host could not authenticate:
    /// it holds another link key.
    KeyMismatch {
        /// Which request.
        what: What,
    },
    /// No final reply to a request sent `attempts` times (the first and every retry):
    /// the link loses too much, or the device is gone.
    RetriesExhausted {
        /// Which request.
        what: What,
        /// How many times it was sent.
        attempts: u32,
    },
    /// The device did not answer as the protocol says.
    Unexpected {
        /// Which request.
        what: What,
        /// What came back.
        got: String,
    },
}

impl std::fmt::Display for SessionError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Nack { what, reason } => write!(f, "device refused {what:?}: {reason:?}"),
            Self::DeviceMismatch { device } => write!(
                f,
                "device speaks protocol {} with schema {:#018x}; this host speaks {} with {:#018x}: rebuild one of them",
                device.protocol_version, device.schema_hash, HELLO.protocol_version, HELLO.schema_hash
            ),
            Self::DeviceRebooted { what } => write!(
                f,
                "the device rebooted (it sent Ready again) while answering {what:?}: a watchdog reset or a power cycle; the session is lost"
            ),
            Self::NoAnswer { what } => {
                write!(f, "no answer to {what:?} from the firmware in time: is it running, or hung?")
            }
            Self::KeyMismatch { what } => write!(
                f,
                "the device answered {what:?} with frames this host cannot authenticate: it holds another link key (check --key-file or RCM_LINK_KEY)"
            ),
            Self::RetriesExhausted { what, attempts } => write!(
                f,
                "no answer to {what:?} after sending it {attempts} times: the link loses too much, or the device is gone"
            ),
            Self::Unexpected { what, got } => write!(f, "unexpected answer to {what:?}: {got}"),
        }
    }
}

/// How the simulated device's clock relates to the host's: `device = offset + host ·
/// (1 + drift)`. A real board's clock starts at its own boot and runs at its own crystal's
/// rate; the device must work the same whatever these are.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DeviceClock {
    /// The device clock's reading when the host's reads 0, µs.
    pub offset_us: u64,
    /// How much faster the device clock runs, parts per million (negative: slower).
    pub drift_ppm: f64,
}

impl DeviceClock {
    /// The device's reading at host time `host_us`.
    #[must_use]
    pub fn at(&self, host_us: u64) -> u64 {
        let drift = (host_us as f64 * self.drift_ppm * 1e-6).round() as i64;
        self.offset_us.saturating_add(host_us).saturating_add_signed(drift)
    }
}

/// The firmware's clock in simulation: the host's simulated time, through the device
/// clock's offset and drift.
#[derive(Debug, Clone, Default)]
pub struct SimClock {
    host_us: Rc<Cell<u64>>,
    model: DeviceClock,
}

impl Clock for SimClock {
    fn now_us(&mut self) -> u64 {
        self.model.at(self.host_us.get())
    }
}

/// The in-process firmware's safety lines: E-stop released, outputs that remember.
pub type SimLines =
    firmware::SafetyLines<firmware::lines::fixed::Level, firmware::lines::fixed::Latch, firmware::lines::fixed::Latch>;

/// A host end and the firmware, wired together.
pub trait Exchange {
    /// Sets the simulated time, µs.
    fn set_time(&mut self, t_us: u64);
    /// Sends a message, lets the firmware handle it, returns every reply.
    fn exchange(&mut self, message: &HostMessage) -> Vec<DeviceMessage>;
    /// Puts raw data on the wire (fault injection), lets the firmware poll, returns
    /// every reply.
    fn exchange_raw(&mut self, bytes: &[u8]) -> Vec<DeviceMessage>;
    /// Device frames opened, and dropped because they did not authenticate, since the
    /// start.
    fn auth_counts(&self) -> (u64, u64) {
        (0, 0)
    }
    /// The in-process firmware's motion-enable line; `None` for a remote device.
    fn motion_enabled(&self) -> Option<bool> {
        None
    }
    /// Sends a message whose frame the link delivers twice (fault injection): one
    /// sealed frame, two copies; returns every reply.
    fn exchange_duplicated(&mut self, message: &HostMessage) -> Vec<DeviceMessage> {
        let mut replies = self.exchange(message);
        replies.extend(self.exchange(message));
        replies
    }
    /// Sends an envelope exactly as given, not sealed by this host (a forged, replayed
    /// or unsigned frame, for tests of the authentication); returns every reply.
    fn exchange_frame(&mut self, frame: &protocol::HostFrame) -> Vec<DeviceMessage> {
        let mut buf = [0u8; protocol::HOST_FRAME_MAX];
        match protocol::encode(frame, &mut buf) {
            Ok(n) => self.exchange_raw(buf.get(..n).unwrap_or(&[])),
            Err(_) => Vec::new(),
        }
    }
    /// Runs the firmware's periodic tick, returns what it sent.
    fn tick(&mut self) -> Vec<DeviceMessage>;
    /// Boots the firmware, returns what it sent.
    fn boot(&mut self) -> Vec<DeviceMessage>;
    /// The firmware's supervisor state; `None` for a remote device, which cannot be
    /// inspected.
    fn state(&self) -> Option<State>;
    /// The firmware's committed path, if any; `None` for a remote device.
    fn committed_path(&self) -> Option<Vec<Vector3<f32>>>;
    /// Ends the session with `Shutdown`; a remote device answers with its `Report`. In
    /// process there is no board to report on.
    fn shutdown(&mut self) -> Option<protocol::BoardReport> {
        None
    }
    /// Whatever the device sends on its own within `wait` (free-running twists and
    /// telemetry); in process, nothing (use [`Exchange::tick`]).
    fn poll(&mut self, _wait: std::time::Duration) -> Vec<DeviceMessage> {
        Vec::new()
    }
    /// Sends a message without waiting for its reply (a free-running pose, an EStop in the
    /// middle of a stream of telemetry); whether it was written.
    fn send_only(&mut self, _message: &HostMessage) -> bool {
        false
    }
}

type SimFirmware<L> = Firmware<
    L,
    SimClock,
    firmware::lines::fixed::Level,
    firmware::lines::fixed::Latch,
    firmware::lines::fixed::Latch,
    { firmware::PATH_CAPACITY },
>;

struct Wired<H, L> {
    host: H,
    fw: SimFirmware<L>,
    clock: SimClock,
    auth: HostAuth,
}

impl<H: HostEnd, L: Link<Error = Infallible>> Wired<H, L> {
    /// What the device sent, opened: frames that do not authenticate are dropped.
    fn drain(&mut self) -> Vec<DeviceMessage> {
        let now = self.clock.host_us.get();
        let frames: Vec<_> = std::iter::from_fn(|| self.host.receive(now)).collect();
        frames.iter().filter_map(|f| self.auth.open(f)).collect()
    }
}

impl<H: HostEnd, L: Link<Error = Infallible>> Exchange for Wired<H, L> {
    fn set_time(&mut self, t_us: u64) {
        self.clock.host_us.set(t_us);
    }

    fn exchange(&mut self, message: &HostMessage) -> Vec<DeviceMessage> {
        let frame = self.auth.seal(message);
        self.host.send(&frame);
        let Ok(()) = self.fw.poll();
        self.drain()
    }

    fn exchange_raw(&mut self, bytes: &[u8]) -> Vec<DeviceMessage> {
        self.host.send_raw(bytes);
        let Ok(()) = self.fw.poll();
        self.drain()
    }

    fn exchange_frame(&mut self, frame: &protocol::HostFrame) -> Vec<DeviceMessage> {
        self.host.send(frame);
        let Ok(()) = self.fw.poll();
        self.drain()
    }

    fn auth_counts(&self) -> (u64, u64) {
        (self.auth.opened, self.auth.refused)
    }

    fn motion_enabled(&self) -> Option<bool> {
        Some(self.fw.lines().motion_enable_pin().0)
    }

    fn exchange_duplicated(&mut self, message: &HostMessage) -> Vec<DeviceMessage> {
        let frame = self.auth.seal(message);
        self.host.send(&frame);
        self.host.send(&frame);
        let Ok(()) = self.fw.poll();
        self.drain()
    }

    fn tick(&mut self) -> Vec<DeviceMessage> {
        let Ok(()) = self.fw.tick();
        self.drain()
    }

    fn boot(&mut self) -> Vec<DeviceMessage> {
        let Ok(()) = self.fw.boot();
        self.drain()
    }

    fn state(&self) -> Option<State> {
        Some(self.fw.app().state())
    }

    fn committed_path(&self) -> Option<Vec<Vector3<f32>>> {
        self.fw.app().path().map(|p| p.points().collect())
    }
}

/// Wires a fresh firmware to a host end over `kind` (not `Direct`), both provisioned
/// with a fresh random key.
#[must_use]
pub fn connect(kind: LinkKind) -> Box<dyn Exchange> {
    connect_with_clock(kind, DeviceClock::default())
}

/// As [`connect`], with the device's clock offset and drifting against the host's.
#[must_use]
pub fn connect_with_clock(kind: LinkKind, model: DeviceClock) -> Box<dyn Exchange> {
    let key = random_key();
    connect_keyed(kind, model, Some(key.clone()), key)
}

/// As [`connect_with_clock`], the device provisioned with `device_key` (`None`: a blank
/// key page) and the host holding `host_key`.
#[must_use]
pub fn connect_keyed(
    kind: LinkKind,
    model: DeviceClock,
    device_key: Option<LinkKey>,
    host_key: LinkKey,
) -> Box<dyn Exchange> {
    let clock = SimClock { host_us: Rc::default(), model };
    let lines = firmware::lines::fixed::released;
    let auth = HostAuth::new(host_key);
    let key = device_key;
    match kind {
        LinkKind::Direct | LinkKind::Serial => {
            let (host, device): (PipeEnd, PipeEnd) = pipe_pair();
            Box::new(Wired {
                host: SerialHost::new(host),
                fw: Firmware::new(SerialLink::new(device), clock.clone(), lines(), key),
                clock,
                auth,
            })
        }
        LinkKind::Can => {
            let (host, device): (BusEnd<ClassicFrame>, BusEnd<ClassicFrame>) = bus_pair();
            Box::new(Wired {
                host: CanHost::new(host, 8),
                fw: Firmware::new(CanLink::classic(device), clock.clone(), lines(), key),
                clock,
                auth,
            })
        }
        LinkKind::CanFd => {
            let (host, device): (BusEnd<FdFrame>, BusEnd<FdFrame>) = bus_pair();
            Box::new(Wired {
                host: CanHost::new(host, 64),
                fw: Firmware::new(CanLink::fd(device), clock.clone(), lines(), key),
                clock,
                auth,
            })
        }
    }
}

/// A session: requests that expect an `Ack`, and the pose/twist exchange.
///
/// Every request waits for its final reply (a remote wire for up to its reply timeout)
/// and is sent again, up to [`Session::retries`] times, when none came: the device
/// answers a repeat as it answered the first, so a lost request and a lost reply are
/// both recovered. Then it fails with [`SessionError::RetriesExhausted`].
///
/// A session ends with `Shutdown` however it ends: [`Session::shutdown`], or, when it
/// is dropped without it (the device refused it, the run failed, the caller gave up),
/// a best-effort `Shutdown` whose answer is not waited for beyond the wire's timeout
/// and whose failure is ignored. A device left in a session it was never told is over
/// holds its state (and, under QEMU, its process) until its own timeouts act.
pub struct Session {
    /// The wired host and firmware.
    pub wire: Box<dyn Exchange>,
    /// How many times a request without a final reply is sent again.
    pub retries: u32,
    /// `Shutdown` has been sent: none on drop.
    shut_down: bool,
}

impl Drop for Session {
    fn drop(&mut self) {
        if !self.shut_down {
            let _ = self.wire.shutdown();
        }
    }
}

/// The wire of a session whose wire has been taken ([`Session::map_wire`]): nothing.
struct Detached;

impl Exchange for Detached {
    fn set_time(&mut self, _t_us: u64) {}
    fn exchange(&mut self, _message: &HostMessage) -> Vec<DeviceMessage> {
        Vec::new()
    }
    fn exchange_raw(&mut self, _bytes: &[u8]) -> Vec<DeviceMessage> {
        Vec::new()
    }
    fn tick(&mut self) -> Vec<DeviceMessage> {
        Vec::new()
    }
    fn boot(&mut self) -> Vec<DeviceMessage> {
        Vec::new()
    }
    fn state(&self) -> Option<State> {
        None
    }
    fn committed_path(&self) -> Option<Vec<Vector3<f32>>> {
        None
    }
}

/// Retries a [`Session`] makes by default.
pub const DEFAULT_RETRIES: u32 = 3;

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session").field("state", &self.wire.state()).finish()
    }
}

fn expect_ack(what: What, replies: &[DeviceMessage]) -> Result<(), SessionError> {
    rebooted(what, replies)?;
    for r in replies {
        match r {
            DeviceMessage::Ack { what: w } if *w == what => return Ok(()),
            DeviceMessage::HelloAck(_) if what == What::Hello => return Ok(()),
            // The refusal of a duplicate of this request's frame (the link delivered it
            // twice), or of a frame someone else sent naming the same request: not the
            // answer to this one.
            DeviceMessage::Nack { reason: NackReason::Replayed { .. } | NackReason::Unauthenticated, .. } => {}
            DeviceMessage::Nack { what: w, reason } if *w == what => {
                return Err(SessionError::Nack { what, reason: *reason });
            }
            _ => {}
        }
    }
    // Whatever else came (a stray telemetry, an unsolicited twist), the final reply did
    // not: the request or its reply was lost.
    Err(SessionError::NoAnswer { what })
}

/// A `Ready` among the replies: the device rebooted.
///
/// # Errors
/// [`SessionError::DeviceRebooted`].
pub fn rebooted(what: What, replies: &[DeviceMessage]) -> Result<(), SessionError> {
    if replies.iter().any(|m| matches!(m, DeviceMessage::Ready(_))) {
        return Err(SessionError::DeviceRebooted { what });
    }
    Ok(())
}

/// Checks the device's boot announcement: exactly one `Ready` with this build's
/// protocol version and schema hash.
///
/// # Errors
/// [`SessionError::DeviceMismatch`] for another build, `Unexpected` for anything else.
pub fn check_ready(boot: &[DeviceMessage]) -> Result<(), SessionError> {
    match boot {
        [DeviceMessage::Ready(h)] if *h == HELLO => Ok(()),
        [DeviceMessage::Ready(h)] => Err(SessionError::DeviceMismatch { device: *h }),
        _ => Err(SessionError::Unexpected { what: What::Hello, got: format!("{boot:?}") }),
    }
}

/// What the device answered to one pose.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseReply {
    /// The one twist for this pose.
    pub twist: TwistMsg,
    /// Telemetry, if it came with it.
    pub telemetry: Option<TelemetryMsg>,
    /// Everything else that came back (Nack, Fault).
    pub others: Vec<DeviceMessage>,
}

impl Session {
    /// A session over a fresh firmware on `kind`; the firmware has booted and said
    /// `Ready`.
    ///
    /// # Errors
    /// If the firmware does not announce itself.
    pub fn connect(kind: LinkKind) -> Result<Self, SessionError> {
        Self::connect_with_clock(kind, DeviceClock::default())
    }

    /// As [`Session::connect`], with the device's clock offset and drifting.
    ///
    /// # Errors
    /// If the firmware does not announce itself.
    pub fn connect_with_clock(kind: LinkKind, clock: DeviceClock) -> Result<Self, SessionError> {
        Self::attach_booting(connect_with_clock(kind, clock))
    }

    /// As [`Session::connect_with_clock`], both ends holding `key` (`None`: a fresh
    /// random one).
    ///
    /// # Errors
    /// If the firmware does not announce itself.
    pub fn connect_with_key(kind: LinkKind, clock: DeviceClock, key: Option<LinkKey>) -> Result<Self, SessionError> {
        let key = key.unwrap_or_else(random_key);
        Self::attach_booting(connect_keyed(kind, clock, Some(key.clone()), key))
    }

    /// A session over an in-process firmware that has not booted yet: boots it and
    /// checks its `Ready`.
    ///
    /// # Errors
    /// A device from another build, or no `Ready`.
    pub fn attach_booting(wire: Box<dyn Exchange>) -> Result<Self, SessionError> {
        let mut session = Self { wire, retries: DEFAULT_RETRIES, shut_down: false };
        check_ready(&session.wire.boot())?;
        Ok(session)
    }

    /// A session over an already wired device (a remote board, or QEMU): checks its
    /// `Ready` if it sent one (a board that booted before the port was opened did not).
    ///
    /// # Errors
    /// A device from another build.
    pub fn attach(wire: Box<dyn Exchange>) -> Result<Self, SessionError> {
        // Refused, it is dropped: the device is told `Shutdown`.
        let mut session = Self { wire, retries: DEFAULT_RETRIES, shut_down: false };
        let boot = session.wire.boot();
        if !boot.is_empty() {
            check_ready(&boot)?;
        }
        Ok(session)
    }

    /// The same session over the wire `wrap` makes of this one's (a middleware: link
    /// faults).
    #[must_use]
    pub fn map_wire(mut self, wrap: impl FnOnce(Box<dyn Exchange>) -> Box<dyn Exchange>) -> Self {
        let wire = std::mem::replace(&mut self.wire, Box::new(Detached));
        Self { wire: wrap(wire), retries: self.retries, shut_down: self.shut_down }
    }

    /// Ends the session with `Shutdown`; a remote device answers with its `Report`. Once
    /// only: dropped afterwards, the session sends nothing.
    pub fn shutdown(&mut self) -> Option<protocol::BoardReport> {
        self.shut_down = true;
        self.wire.shutdown()
    }

    /// Sends `message` and expects its `Ack`.
    ///
    /// # Errors
    /// The `Nack`, or an unexpected answer.
    pub fn request(&mut self, message: &HostMessage, what: What) -> Result<Vec<DeviceMessage>, SessionError> {
        self.with_retries(what, |s| {
            let replies = s.wire.exchange(message);
            expect_ack(what, &replies).map(|()| replies)
        })
    }

    /// `attempt` until it gives something but [`SessionError::NoAnswer`], at most
    /// `1 + retries` times.
    fn with_retries<T>(
        &mut self,
        what: What,
        mut attempt: impl FnMut(&mut Self) -> Result<T, SessionError>,
    ) -> Result<T, SessionError> {
        let mut sent = 0;
        let (opened_before, refused_before) = self.wire.auth_counts();
        loop {
            sent += 1;
            match attempt(self) {
                Err(SessionError::NoAnswer { .. }) if sent > self.retries => {
                    // Frames came, and not one opened: the device holds another key.
                    let (opened, refused) = self.wire.auth_counts();
                    return Err(if refused > refused_before && opened == opened_before {
                        SessionError::KeyMismatch { what }
                    } else if self.retries == 0 {
                        SessionError::NoAnswer { what }
                    } else {
                        SessionError::RetriesExhausted { what, attempts: sent }
                    });
                }
                Err(SessionError::NoAnswer { .. }) => {}
                other => return other,
            }
        }
    }

    /// `GetStatus`: the device's state, phase, whether the tip is inside, and the last
    /// accepted pose's `seq` (it changes nothing on the device).
    ///
    /// # Errors
    /// The `Nack` (`NoHello`), or no `Status` came.
    pub fn status(&mut self) -> Result<protocol::StatusMsg, SessionError> {
        self.with_retries(What::GetStatus, |s| {
            let replies = s.wire.exchange(&HostMessage::GetStatus);
            rebooted(What::GetStatus, &replies)?;
            if let Some(status) = replies.iter().find_map(|m| match m {
                DeviceMessage::Status(status) => Some(*status),
                _ => None,
            }) {
                return Ok(status);
            }
            // No `Status`: its `Nack` if one came (`expect_ack` returns it), else no answer.
            expect_ack(What::GetStatus, &replies)?;
            Err(SessionError::NoAnswer { what: What::GetStatus })
        })
    }

    /// Uploads a path (insertion frame, m) in chunks and commits it.
    ///
    /// # Errors
    /// The first `Nack`.
    pub fn upload(&mut self, points: &[Vector3<f32>]) -> Result<(), SessionError> {
        let n = u16::try_from(points.len()).unwrap_or(u16::MAX);
        self.request(&HostMessage::PathBegin { points: n }, What::PathBegin)?;
        for (i, chunk) in points.chunks(PATH_CHUNK).enumerate() {
            let mut msg = PathPoints {
                offset: (i * PATH_CHUNK) as u16,
                count: chunk.len() as u8,
                points: [[0.0; 3]; PATH_CHUNK],
            };
            for (slot, p) in msg.points.iter_mut().zip(chunk) {
                *slot = [p.x, p.y, p.z];
            }
            self.request(&HostMessage::PathPoints(msg), What::PathPoints)?;
        }
        let crc = path_crc(points.iter().map(|p| [p.x, p.y, p.z]));
        self.request(&HostMessage::PathCommit { crc }, What::PathCommit)?;
        Ok(())
    }

    /// Hello, Configure, the path upload, Start.
    ///
    /// # Errors
    /// The first `Nack`.
    pub fn open(&mut self, configure: &Configure, points: &[Vector3<f32>]) -> Result<(), SessionError> {
        self.request(&HostMessage::Hello(HELLO), What::Hello)?;
        self.request(&HostMessage::Configure(*configure), What::Configure)?;
        self.upload(points)?;
        self.request(&HostMessage::Start, What::Start)?;
        Ok(())
    }

    /// Sends one pose at `t_us` (also the device's clock) and returns the one twist that
    /// answers it, re-sending the pose while no twist came back.
    ///
    /// # Errors
    /// When the answer is not exactly one `Twist` with this `seq` (copies of the same
    /// twist, from a duplicated frame, count as one), or none came in `1 + retries`
    /// attempts.
    pub fn pose(&mut self, pose: PoseMsg) -> Result<PoseReply, SessionError> {
        self.pose_until(pose, |_| true)
    }

    /// As [`Session::pose`], and also re-sends while the `Telemetry` of an accepted pose
    /// did not come (the device answers a repeated pose with its very replies,
    /// telemetry included). A refused pose (a `Nack` came) has no telemetry to wait for.
    ///
    /// # Errors
    /// As [`Session::pose`].
    pub fn pose_with_telemetry(&mut self, pose: PoseMsg) -> Result<PoseReply, SessionError> {
        // Refused (a `Nack`) or faulted (a latched `Fault`): no telemetry will come.
        self.pose_until(pose, |r| {
            r.telemetry.is_some()
                || r.others.iter().any(|m| {
                    matches!(
                        m,
                        DeviceMessage::Nack { what: What::Pose, .. }
                            | DeviceMessage::Fault { .. }
                            | DeviceMessage::Failsafe { .. }
                    )
                })
        })
    }

    fn pose_until(&mut self, pose: PoseMsg, complete: impl Fn(&PoseReply) -> bool) -> Result<PoseReply, SessionError> {
        self.with_retries(What::Pose, |s| {
            let r = s.pose_once(pose)?;
            if complete(&r) { Ok(r) } else { Err(SessionError::NoAnswer { what: What::Pose }) }
        })
    }

    fn pose_once(&mut self, pose: PoseMsg) -> Result<PoseReply, SessionError> {
        self.wire.set_time(pose.t_us);
        let replies = self.wire.exchange(&HostMessage::Pose(pose));
        rebooted(What::Pose, &replies)?;
        let mut twists = replies.iter().filter_map(|r| match r {
            DeviceMessage::Twist(t) if t.seq == pose.seq => Some(*t),
            _ => None,
        });
        let Some(twist) = twists.next() else {
            return Err(SessionError::NoAnswer { what: What::Pose });
        };
        if twists.any(|t| t != twist) {
            return Err(SessionError::Unexpected {
                what: What::Pose,
                got: format!("two different twists: {replies:?}"),
            });
        }
        let telemetry = replies.iter().find_map(|r| match r {
            DeviceMessage::Telemetry(t) if t.seq == pose.seq => Some(*t),
            _ => None,
        });
        // A twist or telemetry for an earlier `seq` is a late answer to an earlier pose
        // that was sent again (its first answer was slow, not lost): already used.
        let mut others: Vec<DeviceMessage> = replies
            .into_iter()
            .filter(|r| match r {
                DeviceMessage::Twist(t) => t.seq > pose.seq,
                DeviceMessage::Telemetry(t) => t.seq > pose.seq,
                // A duplicate of the pose's frame, or someone else's frame, refused.
                DeviceMessage::Nack { reason: NackReason::Replayed { .. } | NackReason::Unauthenticated, .. } => false,
                _ => true,
            })
            .collect();
        // A duplicated frame delivers the same reply twice: one is news.
        others.dedup();
        Ok(PoseReply { twist, telemetry, others })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A device that says `Ready` (with `hello`), accepts `Hello` and refuses every other
    /// request; it counts the `Shutdown`s it is told.
    struct Refusing {
        hello: protocol::Hello,
        shutdowns: Rc<Cell<u32>>,
    }

    impl Exchange for Refusing {
        fn set_time(&mut self, _t_us: u64) {}
        fn exchange(&mut self, message: &HostMessage) -> Vec<DeviceMessage> {
            match message {
                HostMessage::Hello(_) => vec![DeviceMessage::HelloAck(self.hello)],
                other => vec![DeviceMessage::Nack { what: other.what(), reason: NackReason::NoHello }],
            }
        }
        fn exchange_raw(&mut self, _bytes: &[u8]) -> Vec<DeviceMessage> {
            Vec::new()
        }
        fn tick(&mut self) -> Vec<DeviceMessage> {
            Vec::new()
        }
        fn boot(&mut self) -> Vec<DeviceMessage> {
            vec![DeviceMessage::Ready(self.hello)]
        }
        fn state(&self) -> Option<State> {
            None
        }
        fn committed_path(&self) -> Option<Vec<Vector3<f32>>> {
            None
        }
        fn shutdown(&mut self) -> Option<protocol::BoardReport> {
            self.shutdowns.set(self.shutdowns.get() + 1);
            None
        }
    }

    fn device(hello: protocol::Hello) -> (Box<dyn Exchange>, Rc<Cell<u32>>) {
        let shutdowns = Rc::new(Cell::new(0));
        (Box::new(Refusing { hello, shutdowns: shutdowns.clone() }), shutdowns)
    }

    /// A session the device refuses (`Nack` on `Configure`) still ends with `Shutdown`.
    #[test]
    fn a_refused_session_sends_shutdown() {
        let (wire, shutdowns) = device(HELLO);
        let mut session = Session::attach(wire).unwrap();
        let configure = configure_message(&controller_core::Config::default(), &Supervision::default());
        let err = session.open(&configure, &[Vector3::new(0.0, 0.01, 0.0)]).unwrap_err();
        assert!(matches!(err, SessionError::Nack { what: What::Configure, .. }), "{err}");
        drop(session);
        assert_eq!(shutdowns.get(), 1);
    }

    /// A device from another build (its `Ready` names another schema) is told `Shutdown`.
    #[test]
    fn a_device_of_another_build_is_told_shutdown() {
        let (wire, shutdowns) = device(protocol::Hello { schema_hash: HELLO.schema_hash ^ 1, ..HELLO });
        assert!(matches!(Session::attach(wire), Err(SessionError::DeviceMismatch { .. })));
        assert_eq!(shutdowns.get(), 1);
    }

    /// Shut down once, a session sends no second `Shutdown` when dropped; a wire taken by
    /// a middleware is shut down once, through it.
    #[test]
    fn shutdown_is_sent_once() {
        let (wire, shutdowns) = device(HELLO);
        let mut session = Session::attach(wire).unwrap().map_wire(|w| w);
        assert_eq!(shutdowns.get(), 0);
        let _ = session.shutdown();
        drop(session);
        assert_eq!(shutdowns.get(), 1);
    }
}
