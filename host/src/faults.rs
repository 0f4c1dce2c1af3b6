//! Link faults, as middleware between the host and the device (smoltcp's fault
//! injector, in spirit), in both directions and on every message kind.
//!
//! Each message host → device (`Hello`, `Configure`, path chunks, `Start`, `Pose`, …)
//! and each reply device → host (`Ack`, `Twist`, `Telemetry`, …) may, independently:
//! - be lost;
//! - arrive damaged: on a serial link one bit of its frame is flipped and the frame is
//!   delivered so, to the firmware's or the host's decoder, whose CRC-32 catches every
//!   single-bit error; on CAN the controller's own CRC drops the frame, so it is lost;
//! - arrive twice: the same frame, whose copy the receiver refuses by its counter
//!   (the device answers it `Nack(Replayed)`, the host drops it).
//!
//! Where it sits: above the host's sealing and opening (the session's `Exchange`), so
//! host → device duplicates are the very same sealed frame (the in-process wire sends it
//! twice; over a remote wire, two sealings of one message), a damaged frame is the
//! message's frame with a bit flipped for the device's CRC to judge, and device → host
//! faults act on the opened replies: a lost or damaged reply is dropped (a damaged one
//! after the host's own decoder has judged it), a duplicated one is delivered once, as
//! the host's counter check would drop the copy. A fault below the envelopes (a
//! bit flipped in a sealed frame) is the CRC's to catch, as here; what authentication
//! refuses is tested on its own (`tests/authentication.rs`).
//!
//! The host re-sends a request that got no final reply, up to `retries` times, and the
//! device answers a repeat as it answered the first (idempotent exchanges). Seeded, so a
//! run is reproducible. In lockstep simulation a re-sent message arrives within the same
//! period, so a run with faults and enough retries commands the very same twists as one
//! without: the faults test the framing and both sides' recovery, not the controller.

use std::cell::Cell;
use std::rc::Rc;

use crate::session::Exchange;
use nalgebra::Vector3;
use protocol::{
    DEVICE_FRAME_MAX, DeviceFrame, DeviceMessage, FrameDecoder, HOST_FRAME_MAX, HostFrame, HostMessage, State,
};

/// Where the faults' chances come from. A simulation gives a seeded generator, so that a
/// run is reproducible; this crate has none of its own (a real host injects no faults).
pub trait Dice {
    /// `true` with probability `p`, in (0, 1).
    fn chance(&mut self, p: f64) -> bool;
    /// An index in `1..len - 1` (a byte between a frame's delimiters), `len` > 2.
    fn inner_index(&mut self, len: usize) -> usize;
    /// A bit of a byte, 0 to 7.
    fn bit(&mut self) -> u8;
}

/// What the link does to the messages of one direction, per message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DirectionFaults {
    /// Chance a message is lost.
    pub loss_probability: f64,
    /// Chance a message arrives with one bit of its frame flipped (on CAN: dropped by
    /// the controller's CRC, so lost).
    pub corrupt_probability: f64,
    /// Chance a message arrives twice.
    pub duplicate_probability: f64,
}

impl DirectionFaults {
    /// A perfect direction.
    pub const NONE: Self = Self { loss_probability: 0.0, corrupt_probability: 0.0, duplicate_probability: 0.0 };

    /// Whether this direction is perfect.
    #[must_use]
    pub fn is_none(&self) -> bool {
        *self == Self::NONE
    }

    fn fields(&self) -> [(&'static str, f64); 3] {
        [
            ("loss_probability", self.loss_probability),
            ("corrupt_probability", self.corrupt_probability),
            ("duplicate_probability", self.duplicate_probability),
        ]
    }
}

/// What the link does in each direction, and how often the host retries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkFaults {
    /// Host → device messages.
    pub host_to_device: DirectionFaults,
    /// Device → host messages.
    pub device_to_host: DirectionFaults,
    /// How many times the host re-sends a request that got no final reply.
    pub retries: u32,
}

impl LinkFaults {
    /// The most retries a scenario may ask for.
    pub const MAX_RETRIES: u32 = 100;

    /// A perfect link (3 retries, never needed).
    pub const NONE: Self =
        Self { host_to_device: DirectionFaults::NONE, device_to_host: DirectionFaults::NONE, retries: 3 };

    /// The same faults in both directions.
    #[must_use]
    pub fn symmetric(each_direction: DirectionFaults, retries: u32) -> Self {
        Self { host_to_device: each_direction, device_to_host: each_direction, retries }
    }

    /// Whether the link is perfect.
    #[must_use]
    pub fn is_none(&self) -> bool {
        self.host_to_device.is_none() && self.device_to_host.is_none()
    }

    /// Checks every field; the error names it (`host_to_device.loss_probability`).
    ///
    /// # Errors
    /// `(field, what is wrong)`.
    pub fn validate(&self) -> Result<(), (String, &'static str)> {
        for (dir, faults) in [("host_to_device", &self.host_to_device), ("device_to_host", &self.device_to_host)] {
            for (name, p) in faults.fields() {
                if !(p.is_finite() && (0.0..1.0).contains(&p)) {
                    return Err((format!("{dir}.{name}"), "must be a probability in [0, 1)"));
                }
            }
        }
        if self.retries > Self::MAX_RETRIES {
            return Err(("retries".into(), "must be at most 100"));
        }
        if self.retries == 0 && !self.is_none() {
            // With nothing re-sent, the first lost message would read as a hung device.
            return Err(("retries".into(), "must be at least 1 when messages can be lost, damaged or duplicated"));
        }
        Ok(())
    }
}

/// What the faults did in one direction, messages.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DirectionCounts {
    /// Lost (including damaged CAN frames, which the controller drops).
    pub lost: u64,
    /// Delivered with a bit flipped (serial).
    pub damaged: u64,
    /// Delivered twice.
    pub duplicated: u64,
    /// Damaged frames that the receiver's decoder accepted anyway (a CRC escape; a
    /// single flipped bit never escapes CRC-32, so this must stay 0).
    pub escaped: u64,
}

/// Counts of what the faults did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FaultCounts {
    /// Host → device.
    pub host_to_device: DirectionCounts,
    /// Device → host.
    pub device_to_host: DirectionCounts,
}

impl FaultCounts {
    /// Every message the faults touched, both directions.
    #[must_use]
    pub fn total(&self) -> u64 {
        let d = |c: &DirectionCounts| c.lost + c.damaged + c.duplicated;
        d(&self.host_to_device) + d(&self.device_to_host)
    }
}

/// What happens to one message.
enum Fate {
    Delivered,
    Lost,
    Damaged,
    Duplicated,
}

/// An [`Exchange`] whose messages suffer [`LinkFaults`] in both directions.
pub struct Faulty {
    inner: Box<dyn Exchange>,
    faults: LinkFaults,
    serial: bool,
    dice: Box<dyn Dice>,
    counts: Rc<Cell<FaultCounts>>,
}

impl std::fmt::Debug for Faulty {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Faulty").field("faults", &self.faults).field("counts", &self.counts).finish()
    }
}

impl Faulty {
    /// Wraps `inner` (a serial link if `serial`, else CAN); the faults are drawn with
    /// `dice`. Returns it and a handle on its counts.
    #[must_use]
    pub fn new(
        inner: Box<dyn Exchange>,
        faults: LinkFaults,
        serial: bool,
        dice: Box<dyn Dice>,
    ) -> (Self, Rc<Cell<FaultCounts>>) {
        let counts = Rc::new(Cell::new(FaultCounts::default()));
        (Self { inner, faults, serial, dice, counts: counts.clone() }, counts)
    }

    fn count(&self, f: impl FnOnce(&mut FaultCounts)) {
        let mut c = self.counts.get();
        f(&mut c);
        self.counts.set(c);
    }

    fn fate(&mut self, f: DirectionFaults) -> Fate {
        let mut draw = |p: f64| p > 0.0 && self.dice.chance(p);
        if draw(f.loss_probability) {
            Fate::Lost
        } else if draw(f.corrupt_probability) {
            Fate::Damaged
        } else if draw(f.duplicate_probability) {
            Fate::Duplicated
        } else {
            Fate::Delivered
        }
    }

    /// `frame` with one bit between its delimiters flipped.
    fn flip_a_bit(&mut self, frame: &mut [u8]) {
        if frame.len() > 2 {
            let i = self.dice.inner_index(frame.len());
            frame[i] ^= 1 << self.dice.bit();
        }
    }

    /// Host → device: the replies to `message` as it arrives (or not), before the
    /// device → host faults.
    fn deliver(&mut self, message: &HostMessage) -> Vec<DeviceMessage> {
        match self.fate(self.faults.host_to_device) {
            Fate::Delivered => self.inner.exchange(message),
            Fate::Lost => {
                self.count(|c| c.host_to_device.lost += 1);
                Vec::new()
            }
            Fate::Damaged if !self.serial => {
                self.count(|c| c.host_to_device.lost += 1);
                Vec::new()
            }
            Fate::Damaged => {
                self.count(|c| c.host_to_device.damaged += 1);
                // The message's frame with a bit flipped (the session seals below this
                // middleware, so the plain envelope stands for it): the CRC judges a
                // damaged frame before anything else looks at it.
                let mut buf = [0u8; HOST_FRAME_MAX];
                let Ok(n) = protocol::encode(&HostFrame::Plain(*message), &mut buf) else { return Vec::new() };
                self.flip_a_bit(&mut buf[..n]);
                // Whether it escaped the CRC is the device's to tell: a message that
                // decodes would get a reply. Count what the device's decoder accepts.
                let mut decoder = FrameDecoder::<HostFrame, HOST_FRAME_MAX>::new();
                if buf[..n].iter().any(|b| matches!(decoder.feed(*b), Some(Ok(_)))) {
                    self.count(|c| c.host_to_device.escaped += 1);
                }
                self.inner.exchange_raw(&buf[..n])
            }
            Fate::Duplicated => {
                // The same frame twice: the device refuses the copy as a replay.
                self.count(|c| c.host_to_device.duplicated += 1);
                self.inner.exchange_duplicated(message)
            }
        }
    }

    /// Device → host: `replies` as the host receives them.
    fn receive(&mut self, replies: Vec<DeviceMessage>) -> Vec<DeviceMessage> {
        if self.faults.device_to_host.is_none() {
            return replies;
        }
        let mut got = Vec::with_capacity(replies.len());
        for reply in replies {
            match self.fate(self.faults.device_to_host) {
                Fate::Delivered => got.push(reply),
                Fate::Lost => self.count(|c| c.device_to_host.lost += 1),
                Fate::Damaged if !self.serial => self.count(|c| c.device_to_host.lost += 1),
                Fate::Damaged => {
                    self.count(|c| c.device_to_host.damaged += 1);
                    let mut buf = [0u8; DEVICE_FRAME_MAX];
                    let Ok(n) = protocol::encode(&DeviceFrame::Plain(reply), &mut buf) else { continue };
                    self.flip_a_bit(&mut buf[..n]);
                    // The host's own decoder judges the damaged frame.
                    let mut decoder = FrameDecoder::<DeviceFrame, DEVICE_FRAME_MAX>::new();
                    for b in &buf[..n] {
                        if let Some(Ok(frame)) = decoder.feed(*b) {
                            self.count(|c| c.device_to_host.escaped += 1);
                            got.push(*frame.message());
                        }
                    }
                }
                Fate::Duplicated => {
                    // The same frame twice: the host's counter check drops the copy.
                    self.count(|c| c.device_to_host.duplicated += 1);
                    got.push(reply);
                }
            }
        }
        got
    }
}

impl Exchange for Faulty {
    fn set_time(&mut self, t_us: u64) {
        self.inner.set_time(t_us);
    }

    fn exchange(&mut self, message: &HostMessage) -> Vec<DeviceMessage> {
        let replies = self.deliver(message);
        self.receive(replies)
    }

    fn exchange_raw(&mut self, bytes: &[u8]) -> Vec<DeviceMessage> {
        let replies = self.inner.exchange_raw(bytes);
        self.receive(replies)
    }

    fn exchange_frame(&mut self, frame: &HostFrame) -> Vec<DeviceMessage> {
        let replies = self.inner.exchange_frame(frame);
        self.receive(replies)
    }

    fn exchange_duplicated(&mut self, message: &HostMessage) -> Vec<DeviceMessage> {
        let replies = self.inner.exchange_duplicated(message);
        self.receive(replies)
    }

    fn tick(&mut self) -> Vec<DeviceMessage> {
        let replies = self.inner.tick();
        self.receive(replies)
    }

    fn boot(&mut self) -> Vec<DeviceMessage> {
        self.inner.boot()
    }

    fn auth_counts(&self) -> (u64, u64) {
        self.inner.auth_counts()
    }

    fn motion_enabled(&self) -> Option<bool> {
        self.inner.motion_enabled()
    }

    fn state(&self) -> Option<State> {
        self.inner.state()
    }

    fn committed_path(&self) -> Option<Vec<Vector3<f32>>> {
        self.inner.committed_path()
    }

    fn shutdown(&mut self) -> Option<protocol::BoardReport> {
        self.inner.shutdown()
    }

    fn poll(&mut self, wait: std::time::Duration) -> Vec<DeviceMessage> {
        let replies = self.inner.poll(wait);
        self.receive(replies)
    }

    fn send_only(&mut self, message: &HostMessage) -> bool {
        self.inner.send_only(message)
    }
}
