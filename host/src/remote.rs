//! The host's end of a link to a device outside this process: the firmware binary under
//! QEMU (its UART on a loopback socket), a real board on a serial port, or a board on a
//! CAN bus (Linux SocketCAN, [`crate::can_bus`]). The wire is the same for all of them;
//! only its [`Transport`] differs: a blocking `Read + Write` byte stream with a read
//! timeout ([`ByteStream`]: COBS frames), or CAN frames ([`crate::can_bus::CanBus`]:
//! segments).
//!
//! Replies are read until the message's *final* reply (the firmware sends it last): the
//! `Twist` for a `Pose`, `HelloAck`/`Ack`/`Nack` for anything else. A device that says
//! nothing within the timeout gives an empty answer, which the session reports as
//! lost or hung, never as a hang here.

use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use protocol::{
    BoardReport, DEVICE_FRAME_MAX, DeviceFrame, DeviceMessage, FrameDecoder, HOST_FRAME_MAX, HostFrame, HostMessage,
    LinkKey, State, What,
};

use crate::keys::HostAuth;
use crate::session::Exchange;

/// How long to wait for a reply before sending the request again (the session retries
/// [`crate::session::DEFAULT_RETRIES`] times, then declares the device lost). A round
/// trip takes milliseconds, even under QEMU with `-icount`.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(2);

/// What carries envelopes to a device outside this process and back.
pub trait Transport {
    /// Sends one envelope; `false` if the medium refused it (a closed socket, a bus off).
    fn send_frame(&mut self, frame: &HostFrame) -> bool;
    /// Puts raw data on the medium as it is (fault injection): bytes on a stream, frames
    /// of them on the host-control identifier on CAN.
    fn send_raw(&mut self, bytes: &[u8]) -> bool;
    /// The next envelope that decodes, if one comes before `deadline`. Data after it is
    /// kept for the next call, never dropped.
    fn receive(&mut self, deadline: Instant) -> Option<DeviceFrame>;
}

/// A byte stream whose reads time out (a socket, a serial port): COBS frames with a CRC.
pub struct ByteStream<T> {
    io: T,
    decoder: FrameDecoder<DeviceFrame, DEVICE_FRAME_MAX>,
    /// Bytes read past the last envelope returned: one read can carry the end of one
    /// answer and the start of the next message (a `Report` right after an `Ack`).
    pending: VecDeque<u8>,
}

impl<T> std::fmt::Debug for ByteStream<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ByteStream").field("pending", &self.pending.len()).finish()
    }
}

impl<T> ByteStream<T> {
    /// Wraps a stream whose reads time out.
    pub fn new(io: T) -> Self {
        Self { io, decoder: FrameDecoder::new(), pending: VecDeque::new() }
    }
}

impl<T: Read + Write> Transport for ByteStream<T> {
    fn send_frame(&mut self, frame: &HostFrame) -> bool {
        let mut buf = [0u8; HOST_FRAME_MAX];
        match protocol::encode(frame, &mut buf) {
            Ok(n) => self.send_raw(buf.get(..n).unwrap_or(&[])),
            Err(_) => false,
        }
    }

    fn send_raw(&mut self, bytes: &[u8]) -> bool {
        self.io.write_all(bytes).and_then(|()| self.io.flush()).is_ok()
    }

    fn receive(&mut self, deadline: Instant) -> Option<DeviceFrame> {
        let mut buf = [0u8; 256];
        loop {
            while let Some(b) = self.pending.pop_front() {
                if let Some(Ok(frame)) = self.decoder.feed(b) {
                    return Some(frame);
                }
            }
            if Instant::now() >= deadline {
                return None;
            }
            match self.io.read(&mut buf) {
                Ok(0) => return None,
                Ok(n) => self.pending.extend(buf.get(..n).unwrap_or(&[])),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
                Err(_) => return None,
            }
        }
    }
}

/// A device outside this process, over a [`Transport`].
pub struct RemoteWire<T> {
    transport: T,
    /// Seals every request, opens every reply (a forged one is dropped and counted).
    pub auth: HostAuth,
    timeout: Duration,
    /// Frames sent and answered (round trips).
    pub round_trips: u64,
}

impl<T> std::fmt::Debug for RemoteWire<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RemoteWire").field("round_trips", &self.round_trips).finish()
    }
}

fn is_final(request: &HostMessage, reply: &DeviceMessage) -> bool {
    match (request, reply) {
        // The device rebooted (a watchdog reset, a power cycle): nothing else will come.
        (_, DeviceMessage::Ready(_)) => true,
        (HostMessage::Pose(p), DeviceMessage::Twist(t)) => t.seq == p.seq,
        (HostMessage::Pose(_), _) => false,
        (HostMessage::Hello(_), DeviceMessage::HelloAck(_)) => true,
        (HostMessage::GetStatus, DeviceMessage::Status(_)) => true,
        // Matched by `what`: an unsolicited report never ends the wait for another reply.
        (r, DeviceMessage::Ack { what } | DeviceMessage::Nack { what, .. }) => *what == r.what(),
        _ => false,
    }
}

impl<T: Read + Write> RemoteWire<ByteStream<T>> {
    /// Wraps a stream whose reads time out (a socket or a serial port with a timeout
    /// set); `timeout` bounds the wait for each answer; `key` is the device's link key.
    pub fn new(io: T, timeout: Duration, key: LinkKey) -> Self {
        Self::over(ByteStream::new(io), timeout, key)
    }
}

impl<T: Transport> RemoteWire<T> {
    /// A device reached over `transport`; `timeout` bounds the wait for each answer;
    /// `key` is the device's link key.
    pub fn over(transport: T, timeout: Duration, key: LinkKey) -> Self {
        Self { transport, auth: HostAuth::new(key), timeout, round_trips: 0 }
    }

    /// Reads messages until `done` says so or the timeout passes.
    fn read_until(&mut self, mut done: impl FnMut(&DeviceMessage) -> bool) -> Vec<DeviceMessage> {
        let deadline = Instant::now() + self.timeout;
        let mut got = Vec::new();
        while let Some(frame) = self.transport.receive(deadline) {
            if let Some(m) = self.auth.open(&frame) {
                let stop = done(&m);
                got.push(m);
                if stop {
                    break;
                }
            }
        }
        got
    }

    /// Sends one message, sealed, without waiting.
    pub fn send(&mut self, message: &HostMessage) -> bool {
        let frame = self.auth.seal(message);
        self.transport.send_frame(&frame)
    }

    /// Reads whatever arrives within `wait` (for the `Report` after `Shutdown`).
    pub fn read_for(&mut self, wait: Duration, want: impl FnMut(&DeviceMessage) -> bool) -> Vec<DeviceMessage> {
        let saved = self.timeout;
        self.timeout = wait;
        let got = self.read_until(want);
        self.timeout = saved;
        got
    }
}

impl<T: Transport> Exchange for RemoteWire<T> {
    /// The device keeps its own clock.
    fn set_time(&mut self, _t_us: u64) {}

    fn exchange(&mut self, message: &HostMessage) -> Vec<DeviceMessage> {
        if !self.send(message) {
            return Vec::new();
        }
        let got = self.read_until(|m| is_final(message, m));
        if got.last().is_some_and(|m| is_final(message, m)) {
            self.round_trips += 1;
        }
        got
    }

    fn exchange_raw(&mut self, bytes: &[u8]) -> Vec<DeviceMessage> {
        let _ = self.transport.send_raw(bytes);
        Vec::new()
    }

    fn auth_counts(&self) -> (u64, u64) {
        (self.auth.opened, self.auth.refused)
    }

    /// Writes the envelope as given and reads until its final reply or the `Nack` that
    /// refuses it.
    fn exchange_frame(&mut self, frame: &protocol::HostFrame) -> Vec<DeviceMessage> {
        if !self.transport.send_frame(frame) {
            return Vec::new();
        }
        let message = *frame.message();
        self.read_until(|m| {
            is_final(&message, m) || matches!(m, DeviceMessage::Nack { what, .. } if *what == message.what())
        })
    }

    /// A remote device ticks on its own timer.
    fn tick(&mut self) -> Vec<DeviceMessage> {
        Vec::new()
    }

    /// The `Ready` a device sent when it booted, if it comes within a second.
    fn boot(&mut self) -> Vec<DeviceMessage> {
        self.read_for(Duration::from_secs(1), |m| matches!(m, DeviceMessage::Ready(_)))
    }

    fn state(&self) -> Option<State> {
        None
    }

    fn committed_path(&self) -> Option<Vec<Vector3<f32>>> {
        None
    }

    fn shutdown(&mut self) -> Option<BoardReport> {
        shutdown(self)
    }

    fn poll(&mut self, wait: Duration) -> Vec<DeviceMessage> {
        self.read_for(wait, |_| false)
    }

    fn send_only(&mut self, message: &HostMessage) -> bool {
        self.send(message)
    }
}

/// Opens a board's serial port (`/dev/ttyACM0`, `COM3`) at `baud`, its reads timing
/// out after 1 ms as [`RemoteWire`] wants: `RemoteWire::new(open_port(..)?, ..)`.
///
/// # Errors
/// The port cannot be opened.
pub fn open_port(port: &str, baud: u32) -> Result<Box<dyn serialport::SerialPort>, serialport::Error> {
    serialport::new(port, baud).timeout(Duration::from_millis(1)).open()
}

fn board_report(replies: &[DeviceMessage]) -> Option<BoardReport> {
    replies.iter().find_map(|m| match m {
        DeviceMessage::Report(r) => Some(*r),
        _ => None,
    })
}

/// Sends `Shutdown`, returns the device's `Report` if it sends one.
pub fn shutdown<T: Transport>(wire: &mut RemoteWire<T>) -> Option<BoardReport> {
    let replies = wire.exchange(&HostMessage::Shutdown);
    let mut report = board_report(&replies);
    if report.is_none() && replies.iter().any(|m| matches!(m, DeviceMessage::Ack { what: What::Shutdown })) {
        report = board_report(&wire.read_for(Duration::from_secs(2), |m| matches!(m, DeviceMessage::Report(_))));
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stream that hands out everything in one read, then times out.
    struct OneChunk(std::io::Cursor<Vec<u8>>, Vec<u8>);

    impl Read for OneChunk {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            match self.0.read(buf)? {
                0 => Err(ErrorKind::TimedOut.into()),
                n => Ok(n),
            }
        }
    }

    impl Write for OneChunk {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.1.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    /// The `Report` that arrives in the same read as the `Ack` to `Shutdown` is kept.
    #[test]
    fn bytes_after_the_final_reply_are_kept() {
        let key = crate::keys::random_key();
        let mut device = protocol::Authenticator::new(Some(key.clone()), 1);
        let mut bytes = Vec::new();
        let mut frame = [0u8; DEVICE_FRAME_MAX];
        for m in [
            DeviceMessage::Ack { what: What::Shutdown },
            DeviceMessage::Report(BoardReport { stack_used_bytes: 1500, stack_size_bytes: 9000, ..Default::default() }),
        ] {
            let n = protocol::encode(&device.seal_device(m), &mut frame).unwrap();
            bytes.extend_from_slice(&frame[..n]);
        }
        let mut wire =
            RemoteWire::new(OneChunk(std::io::Cursor::new(bytes), Vec::new()), Duration::from_millis(50), key);
        let report = shutdown(&mut wire).unwrap();
        assert_eq!((report.stack_used_bytes, report.stack_size_bytes), (1500, 9000));
    }
}
