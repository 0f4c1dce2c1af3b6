//! The real firmware, in this process, as a device on a TCP connection: what
//! `host-sim device --connect` runs.
//!
//! Why: a host written in another language (the Python package in `clients/python`)
//! must be testable against the firmware where QEMU is not installed, and against the
//! very firmware code the in-process links run. Here `firmware::Firmware` sits on a
//! [`firmware::SerialLink`] over the socket (the serial framing, sealed envelopes, the
//! link key) with the host's monotonic clock as its clock, exactly as a board's UART
//! would carry it; only the safety lines are fixed (E-stop released, outputs
//! remembered). It connects to the host, as QEMU's UART does, so a test harness listens
//! on a port of its choosing and needs no port number back.
//!
//! One session: it sends `Ready`, serves until the host's `Shutdown` (answered, then a
//! `Report`, then it ends) or until the host closes the connection. Lockstep twists
//! depend only on the poses (their `t_us`, not the device clock), so a host that sends
//! the poses of a `host-sim run` gets that run's twists bit for bit.

use std::io::{Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

use firmware::{Firmware, SerialLink};
use protocol::{BoardReport, DeviceMessage, LinkKey};

/// How long one poll waits for bytes before the loop goes round (ticks, shutdown).
const POLL_WAIT: Duration = Duration::from_millis(1);

/// The firmware's tick, when the configuration sets no period: the link watchdog's.
const IDLE_TICK: Duration = Duration::from_millis(10);

/// Why the device stopped serving.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// The host could not be reached.
    #[error("cannot connect to {addr}: {source}")]
    Connect {
        /// The address given.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
    /// The connection failed while serving.
    #[error("the connection failed: {0}")]
    Io(#[from] std::io::Error),
}

/// How a session with the host ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceEnd {
    /// The host sent `Shutdown`: answered, and the `Report` sent.
    Shutdown,
    /// The host closed the connection.
    HostClosed,
}

/// A TCP stream as the byte stream a [`SerialLink`] reads: `read_ready` waits up to
/// [`POLL_WAIT`] for bytes. An I/O error is kept for the caller (the link's error type
/// is `embedded-io`'s kind only).
#[derive(Debug)]
struct SocketIo {
    stream: TcpStream,
    buf: [u8; 512],
    start: usize,
    end: usize,
    closed: bool,
    failed: Option<std::io::Error>,
}

impl SocketIo {
    fn fail(&mut self, e: std::io::Error) -> embedded_io::ErrorKind {
        self.failed = Some(e);
        embedded_io::ErrorKind::Other
    }
}

impl embedded_io::ErrorType for SocketIo {
    type Error = embedded_io::ErrorKind;
}

impl embedded_io::ReadReady for SocketIo {
    fn read_ready(&mut self) -> Result<bool, Self::Error> {
        if self.start < self.end {
            return Ok(true);
        }
        if self.closed {
            return Ok(false);
        }
        match self.stream.read(&mut self.buf) {
            Ok(0) => {
                self.closed = true;
                Ok(false)
            }
            Ok(n) => {
                (self.start, self.end) = (0, n);
                Ok(true)
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted
                ) =>
            {
                Ok(false)
            }
            Err(e) => Err(self.fail(e)),
        }
    }
}

impl embedded_io::Read for SocketIo {
    fn read(&mut self, out: &mut [u8]) -> Result<usize, Self::Error> {
        let waiting = self.buf.get(self.start..self.end).unwrap_or(&[]);
        let n = out.len().min(waiting.len());
        out[..n].copy_from_slice(&waiting[..n]);
        self.start += n;
        Ok(n)
    }
}

impl embedded_io::Write for SocketIo {
    fn write(&mut self, data: &[u8]) -> Result<usize, Self::Error> {
        match self.stream.write_all(data) {
            Ok(()) => Ok(data.len()),
            Err(e) => Err(self.fail(e)),
        }
    }

    fn flush(&mut self) -> Result<(), Self::Error> {
        self.stream.flush().map_err(|e| self.fail(e))
    }
}

/// The host's monotonic clock, µs since the device started.
#[derive(Debug, Clone, Copy)]
struct WallClock(Instant);

impl firmware::Clock for WallClock {
    fn now_us(&mut self) -> u64 {
        u64::try_from(self.0.elapsed().as_micros()).unwrap_or(u64::MAX)
    }
}

type SocketFirmware = Firmware<
    SerialLink<SocketIo>,
    WallClock,
    firmware::lines::fixed::Level,
    firmware::lines::fixed::Latch,
    firmware::lines::fixed::Latch,
    { firmware::PATH_CAPACITY },
>;

/// Connects to the host at `addr` and serves it one session with `key` in the key page.
///
/// # Errors
/// The connection could not be made, or failed while serving.
pub fn connect_and_serve(addr: &str, key: LinkKey) -> Result<DeviceEnd, DeviceError> {
    let connect = || -> std::io::Result<TcpStream> {
        let mut last = std::io::Error::new(std::io::ErrorKind::InvalidInput, "no address");
        for a in addr.to_socket_addrs()? {
            match TcpStream::connect_timeout(&a, Duration::from_secs(5)) {
                Ok(s) => return Ok(s),
                Err(e) => last = e,
            }
        }
        Err(last)
    };
    let stream = connect().map_err(|source| DeviceError::Connect { addr: addr.to_string(), source })?;
    serve(stream, key)
}

/// Serves one session on `stream` (see the module documentation).
///
/// # Errors
/// The connection failed while serving.
pub fn serve(stream: TcpStream, key: LinkKey) -> Result<DeviceEnd, DeviceError> {
    stream.set_nodelay(true)?;
    stream.set_read_timeout(Some(POLL_WAIT))?;
    let io = SocketIo { stream, buf: [0; 512], start: 0, end: 0, closed: false, failed: None };
    // Boxed: a firmware holds its whole path (tens of KB).
    let mut fw: Box<SocketFirmware> = Box::new(Firmware::new(
        SerialLink::new(io),
        WallClock(Instant::now()),
        firmware::lines::fixed::released(),
        Some(key),
    ));
    let failed = |fw: &mut SocketFirmware| {
        fw.link_mut().io_mut().failed.take().unwrap_or_else(|| std::io::Error::other("link error"))
    };
    fw.boot().map_err(|_| failed(&mut fw))?;
    let mut next_tick = Instant::now();
    loop {
        fw.poll().map_err(|_| failed(&mut fw))?;
        if fw.take_shutdown_request() {
            let report =
                DeviceMessage::Report(BoardReport { auth_refused: fw.auth_refused(), ..BoardReport::default() });
            fw.send(&report).map_err(|_| failed(&mut fw))?;
            return Ok(DeviceEnd::Shutdown);
        }
        if fw.link_mut().io_mut().closed {
            return Ok(DeviceEnd::HostClosed);
        }
        let now = Instant::now();
        if now >= next_tick {
            fw.tick().map_err(|_| failed(&mut fw))?;
            let period = fw.app().period_us().map_or(IDLE_TICK, Duration::from_micros);
            next_tick = now + period;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::remote::RemoteWire;
    use crate::session::Session;
    use std::net::TcpListener;

    /// A session over a real socket with the device served by this module: the
    /// handshake, a state query, and a `Shutdown` answered with a `Report`.
    #[test]
    fn a_session_over_a_socket() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap().to_string();
        let key = crate::keys::random_key();
        let device_key = key.clone();
        let device = std::thread::spawn(move || connect_and_serve(&addr, device_key));
        let (stream, _) = listener.accept().unwrap();
        stream.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        let wire = RemoteWire::new(stream, Duration::from_secs(2), key);
        let mut s = Session::attach_booting(Box::new(wire)).unwrap();
        s.request(&protocol::HostMessage::Hello(protocol::HELLO), protocol::What::Hello).unwrap();
        assert_eq!(s.status().map(|m| m.state), Ok(protocol::State::Idle));
        assert!(s.shutdown().is_some(), "a Report after Shutdown");
        assert_eq!(device.join().unwrap().unwrap(), DeviceEnd::Shutdown);
    }
}
