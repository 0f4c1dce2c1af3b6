//! `host-sim hil --serial` end to end, without a board: the firmware application runs
//! in a thread on one end of a pseudo-terminal pair, the host's serial-port code on the
//! other, exactly as with a board on /dev/ttyACM0. Also: a device that goes silent is
//! reported after the reply timeout, not waited for.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use firmware::{Clock, Firmware, SerialLink};
use host_sim::closed_loop::hil::{HilError, run_on_stream};
use host_sim::closed_loop::sim::{SimError, run_with};
use host_sim::scenarios::scenario::Scenario;
use protocol::{LinkKey, NackReason, What};
use rcm_host::keys::random_key;
use rcm_host::session::{LinkKind, SessionError};
use serialport::{SerialPort, TTYPort};

/// The device's end of the pseudo-terminal, as `embedded-io`.
struct Pty(TTYPort);

impl embedded_io::ErrorType for Pty {
    type Error = std::convert::Infallible;
}

impl embedded_io::ReadReady for Pty {
    fn read_ready(&mut self) -> Result<bool, Self::Error> {
        Ok(self.0.bytes_to_read().unwrap_or(0) > 0)
    }
}

impl embedded_io::Read for Pty {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Self::Error> {
        Ok(self.0.read(buf).unwrap_or(0))
    }
}

impl embedded_io::Write for Pty {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        let _ = self.0.write_all(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), Self::Error> {
        let _ = self.0.flush();
        Ok(())
    }
}

struct StdClock(Instant);

impl Clock for StdClock {
    fn now_us(&mut self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
}

/// Runs the firmware on the device end until `Shutdown`, or until `go_silent_after`
/// messages have been handled (then it stops answering).
fn device(end: TTYPort, go_silent_after: Option<usize>, key: Option<LinkKey>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let lines = firmware::lines::fixed::released();
        let mut fw = Firmware::<_, _, _, _, _>::new(SerialLink::new(Pty(end)), StdClock(Instant::now()), lines, key);
        let Ok(()) = fw.boot();
        let started = Instant::now();
        let mut handled = 0usize;
        while started.elapsed() < Duration::from_secs(60) && !fw.app().shutdown_requested() {
            if go_silent_after.is_some_and(|n| handled >= n) {
                std::thread::sleep(Duration::from_millis(10));
                continue;
            }
            if fw.link_mut().io_mut().0.bytes_to_read().unwrap_or(0) == 0 {
                std::thread::sleep(Duration::from_micros(50));
                continue;
            }
            let Ok(()) = fw.poll();
            handled += 1;
        }
    })
}

fn pair() -> (TTYPort, TTYPort) {
    let (mut host, mut dev) = TTYPort::pair().expect("a pseudo-terminal pair");
    host.set_timeout(Duration::from_millis(20)).unwrap();
    dev.set_timeout(Duration::from_millis(20)).unwrap();
    (host, dev)
}

#[test]
fn hil_over_a_serial_port_gives_the_host_bits() {
    let (host, dev) = pair();
    let key = random_key();
    let board = device(dev, None, Some(key.clone()));
    // A short run keeps the test quick: 10 mm/s.
    let scenario = Scenario::paper().with(None, None, Some(0.01));
    let hil = run_on_stream(&scenario, host, key).unwrap();
    board.join().unwrap();
    let serial = run_with(&scenario, LinkKind::Serial).unwrap();
    assert!(hil.run.reached_end && hil.run.fault.is_none());
    assert_eq!(hil.run.link, "serial-port");
    assert_eq!(hil.run.twist_digest, serial.twist_digest);
    assert_eq!(hil.run.path_error_mm, serial.path_error_mm);
}

#[test]
fn a_silent_device_is_reported_not_waited_for() {
    let (host, dev) = pair();
    let key = random_key();
    let _board = device(dev, Some(20), Some(key.clone()));
    let t0 = Instant::now();
    match run_on_stream(&Scenario::paper(), host, key) {
        Err(HilError::Sim(SimError::Session(SessionError::RetriesExhausted { attempts: 4, .. }))) => {}
        Err(HilError::Sim(e)) if e.to_string().contains("no answer") => {}
        // Silent in the middle of the run: the run stops there, with the reason.
        Ok(r) if r.run.fault.as_deref().is_some_and(|f| f.contains("no answer to Pose after sending it 4 times")) => {}
        other => panic!("expected no answer, got {other:?}"),
    }
    assert!(t0.elapsed() < Duration::from_secs(15), "{:?}", t0.elapsed());
}

/// A board holding another key, or none: the host is refused at `Hello`, by name, and
/// nothing is configured.
#[test]
fn a_board_with_another_key_or_none_refuses_the_host() {
    // Another key: the board refuses, and its refusal is sealed with a key the host
    // does not hold; the host says so.
    let (host, dev) = pair();
    let _board = device(dev, None, Some(random_key()));
    match run_on_stream(&Scenario::paper(), host, random_key()) {
        Err(HilError::Sim(SimError::Session(SessionError::KeyMismatch { what: What::Hello }))) => {}
        other => panic!("expected a key mismatch at Hello, got {other:?}"),
    }
    // No key: the board says so, unsealed.
    let (host, dev) = pair();
    let _board = device(dev, None, None);
    match run_on_stream(&Scenario::paper(), host, random_key()) {
        Err(HilError::Sim(SimError::Session(SessionError::Nack { what: What::Hello, reason: NackReason::NoKey }))) => {}
        other => panic!("expected Hello refused with NoKey, got {other:?}"),
    }
}
