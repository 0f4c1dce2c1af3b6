//! Virtual links between the host and the firmware, in memory: a byte pipe (serial)
//! and a CAN bus (classic or FD), plus the host's end of each. The firmware side uses
//! the firmware's own [`firmware::SerialLink`] and [`firmware::CanLink`] over the
//! `embedded-io` and `embedded-can` traits, exactly as on a board.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::convert::Infallible;
use std::rc::Rc;

use embedded_can::Frame;
use protocol::can::{Reassembler, segment};
use protocol::{DEVICE_FRAME_MAX, DeviceFrame, FrameDecoder, HOST_FRAME_MAX, HostFrame};

type Shared<T> = Rc<RefCell<VecDeque<T>>>;

/// One end of an in-memory full-duplex byte pipe.
#[derive(Debug)]
pub struct PipeEnd {
    rx: Shared<u8>,
    tx: Shared<u8>,
}

/// A connected pair of pipe ends.
#[must_use]
pub fn pipe_pair() -> (PipeEnd, PipeEnd) {
    let a: Shared<u8> = Rc::default();
    let b: Shared<u8> = Rc::default();
    (PipeEnd { rx: a.clone(), tx: b.clone() }, PipeEnd { rx: b, tx: a })
}

impl PipeEnd {
    /// Bytes waiting to be read.
    #[must_use]
    pub fn pending(&self) -> usize {
        self.rx.borrow().len()
    }
}

impl embedded_io::ErrorType for PipeEnd {
    type Error = Infallible;
}

impl embedded_io::Read for PipeEnd {
    /// Reads what is there; 0 when the pipe is empty (callers check `read_ready`).
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Infallible> {
        let mut rx = self.rx.borrow_mut();
        let n = buf.len().min(rx.len());
        for (slot, byte) in buf.iter_mut().zip(rx.drain(..n)) {
            *slot = byte;
        }
        Ok(n)
    }
}

impl embedded_io::ReadReady for PipeEnd {
    fn read_ready(&mut self) -> Result<bool, Infallible> {
        Ok(!self.rx.borrow().is_empty())
    }
}

impl embedded_io::Write for PipeEnd {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Infallible> {
        self.tx.borrow_mut().extend(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), Infallible> {
        Ok(())
    }
}

/// One node on an in-memory CAN bus with two nodes.
#[derive(Debug)]
pub struct BusEnd<F> {
    rx: Shared<F>,
    tx: Shared<F>,
}

/// A connected pair of bus nodes.
#[must_use]
pub fn bus_pair<F>() -> (BusEnd<F>, BusEnd<F>) {
    let a: Shared<F> = Rc::default();
    let b: Shared<F> = Rc::default();
    (BusEnd { rx: a.clone(), tx: b.clone() }, BusEnd { rx: b, tx: a })
}

impl<F: Frame + Clone> embedded_can::nb::Can for BusEnd<F> {
    type Frame = F;
    type Error = Infallible;

    fn transmit(&mut self, frame: &F) -> nb::Result<Option<F>, Infallible> {
        self.tx.borrow_mut().push_back(frame.clone());
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<F, Infallible> {
        self.rx.borrow_mut().pop_front().ok_or(nb::Error::WouldBlock)
    }
}

/// The host's end of a link: it carries envelopes (sealing and opening them is the
/// session's job).
pub trait HostEnd {
    /// Sends a frame to the device.
    fn send(&mut self, frame: &HostFrame);
    /// The next frame from the device, if one is complete.
    fn receive(&mut self, now_us: u64) -> Option<DeviceFrame>;
    /// Puts raw data on the wire, for fault injection: the bytes as they are on a
    /// serial link; on CAN, frames of up to the frame size on the host-control
    /// identifier carrying them.
    fn send_raw(&mut self, bytes: &[u8]);
}

/// The host end of a serial link.
#[derive(Debug)]
pub struct SerialHost {
    end: PipeEnd,
    decoder: FrameDecoder<DeviceFrame, DEVICE_FRAME_MAX>,
}

impl SerialHost {
    /// Wraps the host's pipe end.
    #[must_use]
    pub fn new(end: PipeEnd) -> Self {
        Self { end, decoder: FrameDecoder::new() }
    }
}

impl HostEnd for SerialHost {
    fn send(&mut self, frame: &HostFrame) {
        let mut buf = [0u8; HOST_FRAME_MAX];
        if let Ok(n) = protocol::encode(frame, &mut buf) {
            self.end.tx.borrow_mut().extend(&buf[..n]);
        }
    }

    fn send_raw(&mut self, bytes: &[u8]) {
        self.end.tx.borrow_mut().extend(bytes);
    }

    fn receive(&mut self, _now_us: u64) -> Option<DeviceFrame> {
        loop {
            let byte = self.end.rx.borrow_mut().pop_front()?;
            if let Some(Ok(m)) = self.decoder.feed(byte) {
                return Some(m);
            }
        }
    }
}

/// The host end of a CAN link.
#[derive(Debug)]
pub struct CanHost<F> {
    end: BusEnd<F>,
    capacity: usize,
    reassembler: Reassembler<DeviceFrame>,
}

impl<F> CanHost<F> {
    /// Wraps the host's bus node; `capacity` is 8 (classic) or 64 (FD).
    #[must_use]
    pub fn new(end: BusEnd<F>, capacity: usize) -> Self {
        Self { end, capacity, reassembler: Reassembler::new() }
    }
}

impl<F: Frame + Clone> HostEnd for CanHost<F> {
    fn send(&mut self, frame: &HostFrame) {
        if let Ok(frames) = segment::<HostFrame, F>(frame, self.capacity) {
            self.end.tx.borrow_mut().extend(frames);
        }
    }

    fn send_raw(&mut self, bytes: &[u8]) {
        let Some(id) = embedded_can::StandardId::new(protocol::can::ID_HOST_CONTROL) else { return };
        for chunk in bytes.chunks(self.capacity) {
            if let Some(f) = F::new(id, chunk) {
                self.end.tx.borrow_mut().push_back(f);
            }
        }
    }

    fn receive(&mut self, now_us: u64) -> Option<DeviceFrame> {
        loop {
            let frame = self.end.rx.borrow_mut().pop_front()?;
            if let Some(Ok(m)) = self.reassembler.push(&frame, now_us) {
                return Some(m);
            }
        }
    }
}
