//! Link faults, as middleware between the host and the device (smoltcp's fault
//! injector, in spirit): each host → device `Pose` frame may be lost, or arrive with
//! one bit flipped. The device must drop a damaged frame (its CRC-32 catches every
//! single-bit error) and the host re-sends a pose that got no twist, up to `retries`
//! times. Seeded, so a run is reproducible.
//!
//! In lockstep simulation a re-sent pose arrives within the same period, so a run with
//! faults and enough retries commands the very same twists as one without: the faults
//! test the framing and the host's recovery, not the controller.

use std::cell::Cell;
use std::rc::Rc;

use nalgebra::Vector3;
use protocol::{DeviceMessage, HOST_FRAME_MAX, HostMessage, State};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::session::Exchange;

/// What the link does to host → device pose frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkFaults {
    /// Chance a pose frame arrives with one bit flipped.
    pub corrupt_probability: f64,
    /// Chance a pose frame is lost.
    pub loss_probability: f64,
    /// How many times the host re-sends a pose that got no twist.
    pub retries: u32,
}

impl LinkFaults {
    /// A perfect link (3 retries, never needed).
    pub const NONE: Self = Self { corrupt_probability: 0.0, loss_probability: 0.0, retries: 3 };

    /// Whether the link is perfect.
    #[must_use]
    pub fn is_none(&self) -> bool {
        self.corrupt_probability == 0.0 && self.loss_probability == 0.0
    }

    /// Checks every field; the error names it.
    ///
    /// # Errors
    /// `(field, what is wrong)`.
    pub fn validate(&self) -> Result<(), (&'static str, &'static str)> {
        for (name, p) in
            [("corrupt_probability", self.corrupt_probability), ("loss_probability", self.loss_probability)]
        {
            if !(p.is_finite() && (0.0..1.0).contains(&p)) {
                return Err((name, "must be a probability in [0, 1)"));
            }
        }
        if self.retries > 100 {
            return Err(("retries", "must be at most 100"));
        }
        Ok(())
    }
}

/// Counts of what the faults did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FaultCounts {
    /// Pose frames that arrived damaged.
    pub damaged: u64,
    /// Pose frames lost.
    pub lost: u64,
}

/// An [`Exchange`] whose pose frames suffer [`LinkFaults`]. On a serial link a damaged
/// frame is delivered, damaged; on CAN the controller's own CRC drops it, so it is lost.
pub struct Faulty {
    inner: Box<dyn Exchange>,
    faults: LinkFaults,
    serial: bool,
    rng: ChaCha8Rng,
    counts: Rc<Cell<FaultCounts>>,
}

impl std::fmt::Debug for Faulty {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Faulty").field("faults", &self.faults).field("counts", &self.counts).finish()
    }
}

impl Faulty {
    /// Wraps `inner` (a serial link if `serial`, else CAN); the faults are drawn from
    /// `seed`. Returns it and a handle on its counts.
    #[must_use]
    pub fn new(inner: Box<dyn Exchange>, faults: LinkFaults, serial: bool, seed: u64) -> (Self, Rc<Cell<FaultCounts>>) {
        let counts = Rc::new(Cell::new(FaultCounts::default()));
        // Another stream than the tracker's, from the same seed.
        let rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6c69_6e6b);
        (Self { inner, faults, serial, rng, counts: counts.clone() }, counts)
    }

    fn count(&self, f: impl FnOnce(&mut FaultCounts)) {
        let mut c = self.counts.get();
        f(&mut c);
        self.counts.set(c);
    }
}

impl Exchange for Faulty {
    fn set_time(&mut self, t_us: u64) {
        self.inner.set_time(t_us);
    }

    fn exchange(&mut self, message: &HostMessage) -> Vec<DeviceMessage> {
        if !matches!(message, HostMessage::Pose(_)) {
            return self.inner.exchange(message);
        }
        let f = self.faults;
        if f.loss_probability > 0.0 && self.rng.random_bool(f.loss_probability) {
            self.count(|c| c.lost += 1);
            return Vec::new();
        }
        if f.corrupt_probability > 0.0 && self.rng.random_bool(f.corrupt_probability) {
            self.count(|c| c.damaged += 1);
            if !self.serial {
                return Vec::new();
            }
            let mut buf = [0u8; HOST_FRAME_MAX];
            if let Ok(n) = protocol::encode(message, &mut buf) {
                // A bit between the delimiters.
                let i = self.rng.random_range(1..n - 1);
                buf[i] ^= 1 << self.rng.random_range(0..8);
                return self.inner.exchange_raw(&buf[..n]);
            }
        }
        self.inner.exchange(message)
    }

    fn exchange_raw(&mut self, bytes: &[u8]) -> Vec<DeviceMessage> {
        self.inner.exchange_raw(bytes)
    }

    fn tick(&mut self) -> Vec<DeviceMessage> {
        self.inner.tick()
    }

    fn boot(&mut self) -> Vec<DeviceMessage> {
        self.inner.boot()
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
        self.inner.poll(wait)
    }

    fn send_only(&mut self, message: &HostMessage) -> bool {
        self.inner.send_only(message)
    }
}
