//! Links: how messages reach the application. One small trait, two adapters.
//!
//! - [`SerialLink`]: any byte stream with `embedded-io` `Read + ReadReady + Write`
//!   (a UART, a USB CDC port, an in-memory pipe), framed with CRC-32 + COBS.
//! - [`CanLink`]: any `embedded-can` `nb::Can` controller, classic (8-byte frames) or
//!   FD (64-byte frames), with the protocol's segmentation.

use protocol::can::{Reassembler, segment_serialized};
use protocol::{DEVICE_FRAME_MAX, FrameDecoder, HOST_FRAME_MAX, HostFrame};

/// One device → host envelope, serialised: the postcard encoding of a
/// [`protocol::DeviceFrame`] (as [`protocol::Authenticator::seal_device_into`] writes
/// it), and the CAN identifier of the message in it. The firmware serialises each
/// message once, for its tag and its frame both; a link only frames the bytes (and so
/// the firmware carries one serialiser of the messages, not one per framing).
#[derive(Debug, Clone, Copy)]
pub struct Envelope<'a> {
    /// The envelope's postcard bytes.
    pub bytes: &'a [u8],
    /// [`protocol::can::CanMessage::can_id`] of the message in it.
    pub can_id: u16,
}

/// A message link, polled: never blocks waiting for input. It carries the wire's
/// envelopes ([`HostFrame`] in, [`Envelope`]s of `DeviceFrame`s out); authenticating
/// them is the [`crate::Firmware`]'s job, not the link's.
pub trait Link {
    /// The transport's error.
    type Error;
    /// The next complete message, if one has arrived; damaged input is dropped and
    /// counted by the decoder, not returned.
    ///
    /// # Errors
    /// The transport's error.
    fn receive(&mut self, now_us: u64) -> Result<Option<HostFrame>, Self::Error>;
    /// The bytes the frame that the last [`Link::receive`] returned was decoded from,
    /// its canonical postcard encoding (`postcard(frame)`), until the next `receive`:
    /// the firmware checks a sealed frame's tag over them
    /// ([`protocol::Authenticator::open_host_received`]) instead of encoding the frame
    /// again. Empty after a `receive` that returned nothing.
    fn body(&self) -> &[u8];
    /// Sends one envelope.
    ///
    /// # Errors
    /// The transport's error.
    fn send(&mut self, envelope: Envelope<'_>) -> Result<(), Self::Error>;
}

/// A link over a byte stream.
#[derive(Debug)]
pub struct SerialLink<T> {
    io: T,
    decoder: FrameDecoder<HostFrame, HOST_FRAME_MAX>,
    rx: [u8; 32],
    rx_start: usize,
    rx_end: usize,
}

impl<T> SerialLink<T> {
    /// Wraps a byte stream.
    pub const fn new(io: T) -> Self {
        Self { io, decoder: FrameDecoder::new(), rx: [0; 32], rx_start: 0, rx_end: 0 }
    }

    /// Decoder error counts.
    pub fn stats(&self) -> protocol::DecoderStats {
        self.decoder.stats()
    }

    /// The byte stream.
    pub fn io_mut(&mut self) -> &mut T {
        &mut self.io
    }
}

impl<T: embedded_io::Read + embedded_io::ReadReady + embedded_io::Write> Link for SerialLink<T> {
    type Error = T::Error;

    fn receive(&mut self, _now_us: u64) -> Result<Option<HostFrame>, Self::Error> {
        loop {
            while self.rx_start < self.rx_end {
                let byte = self.rx.get(self.rx_start).copied().unwrap_or(0);
                self.rx_start += 1;
                if let Some(Ok(m)) = self.decoder.feed(byte) {
                    return Ok(Some(m));
                }
            }
            if !self.io.read_ready()? {
                return Ok(None);
            }
            self.rx_end = self.io.read(&mut self.rx)?;
            self.rx_start = 0;
            if self.rx_end == 0 {
                return Ok(None);
            }
        }
    }

    fn body(&self) -> &[u8] {
        self.decoder.body()
    }

    fn send(&mut self, envelope: Envelope<'_>) -> Result<(), Self::Error> {
        let mut buf = [0u8; DEVICE_FRAME_MAX];
        // Cannot fail: the buffer is sized from MaxSize.
        if let Ok(n) = protocol::encode_serialized(envelope.bytes, &mut buf) {
            self.io.write_all(buf.get(..n).unwrap_or(&[]))?;
        }
        Ok(())
    }
}

/// A link over a CAN controller whose frames hold `capacity` bytes (8 or 64).
#[derive(Debug)]
pub struct CanLink<T> {
    can: T,
    capacity: usize,
    reassembler: Reassembler<HostFrame>,
}

impl<T> CanLink<T> {
    /// Classic CAN (8-byte frames).
    pub const fn classic(can: T) -> Self {
        Self { can, capacity: 8, reassembler: Reassembler::new() }
    }

    /// CAN FD (64-byte frames).
    pub const fn fd(can: T) -> Self {
        Self { can, capacity: 64, reassembler: Reassembler::new() }
    }

    /// Reassembly error counts.
    pub fn stats(&self) -> protocol::can::CanStats {
        self.reassembler.stats()
    }

    /// The CAN controller.
    pub fn can_mut(&mut self) -> &mut T {
        &mut self.can
    }
}

impl<T: embedded_can::nb::Can> Link for CanLink<T> {
    type Error = T::Error;

    fn receive(&mut self, now_us: u64) -> Result<Option<HostFrame>, Self::Error> {
        self.reassembler.expire(now_us);
        loop {
            let frame = match self.can.receive() {
                Ok(f) => f,
                Err(nb::Error::WouldBlock) => return Ok(None),
                Err(nb::Error::Other(e)) => return Err(e),
            };
            if let Some(Ok(m)) = self.reassembler.push(&frame, now_us) {
                return Ok(Some(m));
            }
        }
    }

    fn body(&self) -> &[u8] {
        self.reassembler.body()
    }

    fn send(&mut self, envelope: Envelope<'_>) -> Result<(), Self::Error> {
        let Ok(frames) = segment_serialized::<T::Frame>(envelope.can_id, envelope.bytes, self.capacity) else {
            return Ok(());
        };
        for frame in &frames {
            // A controller may hand back a lower-priority frame it displaced from its
            // mailbox; send that one again after ours.
            if let Some(displaced) = nb::block!(self.can.transmit(frame))? {
                nb::block!(self.can.transmit(&displaced))?;
            }
        }
        Ok(())
    }
}
