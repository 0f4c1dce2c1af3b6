//! The main-context end of an interrupt-driven link: bounded lock-free queues
//! (heapless `spsc`) between the interrupt handlers and the application.
//!
//! A board's receive interrupt pushes each byte (serial) or frame (CAN) into an RX queue
//! as it arrives, so nothing is lost while the main context sends or computes a step; its
//! transmit interrupt pops the TX queue into the peripheral. The main context sees the
//! two other ends through these adapters, which implement the same `embedded-io` and
//! `embedded-can` traits as any polled device, so [`crate::SerialLink`] and
//! [`crate::CanLink`] work unchanged on top.
//!
//! Sending never waits: a reply that does not fit in the TX queue is dropped whole and
//! counted (the host sees no reply, as for a frame lost on the wire), never half-sent.
//! `kick` is called after each enqueue to start the transmitter if it is idle; it is the
//! board's (it touches the peripheral).

use core::convert::Infallible;

use heapless::spsc::{Consumer, Producer};

/// A byte stream over an RX and a TX queue.
pub struct QueuedSerial<'q, K> {
    rx: Consumer<'q, u8>,
    tx: Producer<'q, u8>,
    kick: K,
    dropped: u32,
    written: u32,
}

impl<K> core::fmt::Debug for QueuedSerial<'_, K> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("QueuedSerial").field("dropped", &self.dropped).finish_non_exhaustive()
    }
}

impl<'q, K: FnMut()> QueuedSerial<'q, K> {
    /// The main context's ends of the two queues, and the transmitter's kick.
    pub const fn new(rx: Consumer<'q, u8>, tx: Producer<'q, u8>, kick: K) -> Self {
        Self { rx, tx, kick, dropped: 0, written: 0 }
    }

    /// Writes that did not fit and were dropped whole.
    #[must_use]
    pub fn dropped(&self) -> u32 {
        self.dropped
    }

    /// Bytes enqueued for transmission since boot (wrapping): the index the next
    /// written byte will have, for a board that timestamps a given byte leaving.
    #[must_use]
    pub fn bytes_enqueued(&self) -> u32 {
        self.written
    }
}

impl<K> embedded_io::ErrorType for QueuedSerial<'_, K> {
    type Error = Infallible;
}

impl<K> embedded_io::ReadReady for QueuedSerial<'_, K> {
    fn read_ready(&mut self) -> Result<bool, Infallible> {
        Ok(self.rx.ready())
    }
}

impl<K> embedded_io::Read for QueuedSerial<'_, K> {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Infallible> {
        let mut n = 0;
        for slot in buf.iter_mut() {
            let Some(b) = self.rx.dequeue() else { break };
            *slot = b;
            n += 1;
        }
        Ok(n)
    }
}

impl<K: FnMut()> embedded_io::Write for QueuedSerial<'_, K> {
    /// All of `buf` or nothing: a frame that does not fit is dropped and counted.
    fn write(&mut self, buf: &[u8]) -> Result<usize, Infallible> {
        if self.tx.capacity() - self.tx.len() < buf.len() {
            self.dropped = self.dropped.saturating_add(1);
            return Ok(buf.len());
        }
        for &b in buf {
            // Cannot fail: the room was checked, and only this end enqueues.
            let _ = self.tx.enqueue(b);
        }
        self.written = self.written.wrapping_add(buf.len() as u32);
        (self.kick)();
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), Infallible> {
        (self.kick)();
        Ok(())
    }
}

/// A CAN controller seen through an RX and a TX queue of frames.
pub struct QueuedCan<'q, F, K> {
    rx: Consumer<'q, F>,
    tx: Producer<'q, F>,
    kick: K,
    dropped: u32,
}

impl<F, K> core::fmt::Debug for QueuedCan<'_, F, K> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("QueuedCan").field("dropped", &self.dropped).finish_non_exhaustive()
    }
}

impl<'q, F, K: FnMut()> QueuedCan<'q, F, K> {
    /// The main context's ends of the two queues, and the transmitter's kick.
    pub const fn new(rx: Consumer<'q, F>, tx: Producer<'q, F>, kick: K) -> Self {
        Self { rx, tx, kick, dropped: 0 }
    }

    /// Frames that did not fit and were dropped.
    #[must_use]
    pub fn dropped(&self) -> u32 {
        self.dropped
    }
}

impl<F: embedded_can::Frame + Clone, K: FnMut()> embedded_can::nb::Can for QueuedCan<'_, F, K> {
    type Frame = F;
    type Error = Infallible;

    /// Never blocks: a frame that does not fit is dropped and counted (the host's
    /// reassembler then times the message out).
    fn transmit(&mut self, frame: &F) -> nb::Result<Option<F>, Infallible> {
        if self.tx.enqueue(frame.clone()).is_err() {
            self.dropped = self.dropped.saturating_add(1);
        }
        (self.kick)();
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<F, Infallible> {
        self.rx.dequeue().ok_or(nb::Error::WouldBlock)
    }
}

#[cfg(test)]
mod tests {
    use embedded_io::{Read, ReadReady, Write};
    use heapless::spsc::Queue;

    use super::*;

    #[test]
    fn a_frame_that_does_not_fit_is_dropped_whole_and_counted() {
        let mut rxq: Queue<u8, 8> = Queue::new();
        let mut txq: Queue<u8, 8> = Queue::new();
        let (mut rx_in, rx_out) = rxq.split();
        let (tx_in, mut tx_out) = txq.split();
        let mut kicks = 0;
        {
            let mut s = QueuedSerial::new(rx_out, tx_in, || kicks += 1);
            // Capacity 7: 5 bytes fit, the next 3 do not (dropped whole), then 2 fit.
            assert_eq!(s.write(&[1, 2, 3, 4, 5]).unwrap(), 5);
            assert_eq!(s.write(&[6, 7, 8]).unwrap(), 3);
            assert_eq!(s.write(&[9, 10]).unwrap(), 2);
            assert_eq!((s.dropped(), s.bytes_enqueued()), (1, 7));
            assert!(!s.read_ready().unwrap());
            rx_in.enqueue(42).unwrap();
            let mut buf = [0u8; 4];
            assert_eq!(s.read(&mut buf).unwrap(), 1);
            assert_eq!(buf[0], 42);
        }
        assert_eq!(kicks, 2, "the transmitter is kicked after each enqueue");
        let sent: Vec<u8> = core::iter::from_fn(|| tx_out.dequeue()).collect();
        assert_eq!(sent, [1, 2, 3, 4, 5, 9, 10]);
    }
}
