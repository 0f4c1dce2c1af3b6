//! Host-in-the-loop: the same session and closed loop against the firmware *binary* —
//! under QEMU (the emulated Cortex-M4F board, mps2-an386) or on a real board over a
//! serial port.
//!
//! QEMU: the host binds a loopback socket on port 0 (no fixed ports, no races), QEMU's
//! UART connects to it with `nodelay=on` (without it a lockstep loop drops to ~23 round
//! trips/s), and `-icount shift=0` makes the SysTick count instructions. After the run
//! the host sends `Shutdown`; the firmware reports its stack use and exits through
//! semihosting, and QEMU's exit status is the firmware's: 0, or 1 after a panic or a
//! HardFault. A firmware that stops answering is reported after a timeout, never waited
//! for forever. QEMU's stdout (the defmt log, binary) is kept next to the ELF as
//! `<elf>.defmt`, for `defmt-print -e <elf> < <elf>.defmt`.

use std::path::Path;
use std::time::Duration;

use protocol::{BoardReport, LinkKey, Mode};
use rcm_host::qemu::{QemuError, finish_qemu, firmware_failed, start_qemu};
use rcm_host::remote::{REPLY_TIMEOUT, RemoteWire, open_port};
use rcm_host::session::{Exchange, Session, SessionError};
use serde::Serialize;

use crate::closed_loop::sim::{DeviceFigures, RunReport, SimError, run_on_device};
use crate::scenarios::names::Named;
use crate::scenarios::scenario::Scenario;

/// How a host-in-the-loop run is driven.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HilOptions {
    /// Lockstep (one twist per pose, bit for bit) or free-running (the device's timer,
    /// real time).
    pub mode: Mode,
    /// How long the host waits after the device is up before it says `Hello` (a board
    /// that was powered long before the host connected).
    pub connect_after: Duration,
    /// The link key. Under QEMU it is written to the board's key page at start (`None`:
    /// a fresh random key); a board on a serial port has its own, which must be given.
    pub key: Option<LinkKey>,
}

impl Default for HilOptions {
    /// Lockstep, connecting at once, a random key (QEMU).
    fn default() -> Self {
        Self { mode: Mode::Lockstep, connect_after: Duration::ZERO, key: None }
    }
}

/// A mean and a worst figure, µs.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct MeanMaxUs {
    /// How many were measured.
    pub count: u32,
    /// Mean, µs.
    pub mean: f64,
    /// For the period: the largest |interval − Ts|; for a latency: the largest, µs.
    pub max_abs_error: f64,
}

impl MeanMaxUs {
    fn from(t: protocol::TimingStats) -> Option<Self> {
        (t.count > 0).then(|| Self {
            count: t.count,
            mean: f64::from(t.mean_ns) / 1e3,
            max_abs_error: f64::from(t.max_ns) / 1e3,
        })
    }
}

/// Everything a host-in-the-loop run measured.
#[derive(Debug, Clone, Serialize)]
pub struct HilReport {
    /// The closed loop's report, as `host-sim run` gives it.
    #[serde(flatten)]
    pub run: RunReport,
    /// Step cost and round trips.
    pub device: DeviceFigures,
    /// Deepest stack use of the firmware, bytes (from its `Report`).
    pub stack_used_bytes: Option<u32>,
    /// Its stack size, bytes.
    pub stack_size_bytes: Option<u32>,
    /// `lockstep` or `free-running`.
    pub mode: &'static str,
    /// Everything the board reported about itself (`Report`): overrun counters, period
    /// and latency statistics.
    pub board: Option<BoardReport>,
    /// Free-running: the intervals between the device's control-step starts on its own
    /// clock (`max_abs_error` the largest |interval − Ts|), µs.
    pub device_period_us: Option<MeanMaxUs>,
    /// Lockstep: from the last byte of a `Pose` received to the first byte of its `Twist`
    /// sent, on the device's clock (`max_abs_error` the largest), µs.
    pub pose_to_twist_us: Option<MeanMaxUs>,
    /// QEMU's exit status (the firmware's semihosting exit); `None` on a real board.
    pub exit_code: Option<i32>,
}

/// Why a host-in-the-loop run failed.
#[derive(Debug, thiserror::Error)]
pub enum HilError {
    /// QEMU or the firmware under it could not be started.
    #[error(transparent)]
    Qemu(#[from] QemuError),
    /// The firmware exited with a failure (panic, HardFault) or was killed.
    #[error("{}", firmware_failed(*.code, during))]
    FirmwareFailed {
        /// QEMU's exit status.
        code: Option<i32>,
        /// What went wrong on the way.
        during: String,
    },
    /// The serial port could not be opened.
    #[error("cannot open the serial port: {0}")]
    Port(String),
    /// The CAN interface could not be opened.
    #[error("cannot open the CAN interface {0}")]
    Can(String),
    /// The session or the closed loop failed.
    #[error(transparent)]
    Sim(SimError),
    /// The device sent `Ready` again in the middle of the run: it was reset (by its
    /// watchdog, or a power cycle).
    #[error("the firmware rebooted during the run ({0}): its watchdog reset it, or it lost power")]
    DeviceRebooted(String),
    /// A board on a serial port or a CAN bus, and no key given for it.
    #[error(
        "the board's link key is needed: --key-file FILE or {} (64 hexadecimal characters)",
        rcm_host::keys::KEY_ENV
    )]
    NoKey,
}

/// Runs `scenario` against the firmware ELF under QEMU.
///
/// # Errors
/// [`HilError`]: QEMU missing, the firmware failing (with its exit status) or hanging,
/// the session refused.
pub fn run_qemu(scenario: &Scenario, elf: &Path, options: HilOptions) -> Result<HilReport, HilError> {
    let key = options.key.clone().unwrap_or_else(rcm_host::keys::random_key);
    let (child, stream) = start_qemu(elf, options.mode == Mode::Lockstep, Some(&key))?;
    std::thread::sleep(options.connect_after);
    let outcome = drive(scenario, Box::new(RemoteWire::new(stream, REPLY_TIMEOUT, key)), "qemu", options.mode);
    if matches!(outcome, Err(HilError::DeviceRebooted(_))) {
        let _ = finish_qemu(child, Duration::ZERO);
        return outcome;
    }
    // The firmware exits after `Shutdown`; the socket stays open until it has (closing
    // it early loses bytes QEMU has not read yet).
    let code = finish_qemu(child, Duration::from_secs(5));
    match outcome {
        Ok(mut report) if code == Some(0) => {
            report.exit_code = code;
            Ok(report)
        }
        Ok(_) => Err(HilError::FirmwareFailed { code, during: "at shutdown".into() }),
        Err(HilError::Sim(e)) if code != Some(0) => {
            Err(HilError::FirmwareFailed { code, during: format!("during the run: {e}") })
        }
        Err(e) => Err(e),
    }
}

/// Runs `scenario` against a board on a serial port.
///
/// # Errors
/// [`HilError`]: the port, the session, a lost board.
pub fn run_serial(scenario: &Scenario, port: &str, baud: u32, options: HilOptions) -> Result<HilReport, HilError> {
    let io = open_port(port, baud).map_err(|e| HilError::Port(format!("{port}: {e}")))?;
    let key = options.key.ok_or(HilError::NoKey)?;
    std::thread::sleep(options.connect_after);
    drive(scenario, Box::new(RemoteWire::new(io, REPLY_TIMEOUT, key)), "serial-port", options.mode)
}

/// Runs `scenario` against a board on a Linux SocketCAN interface (classic CAN).
///
/// # Errors
/// [`HilError`]: the interface (missing, down), the session, a lost board.
#[cfg(target_os = "linux")]
pub fn run_socketcan(scenario: &Scenario, interface: &str, options: HilOptions) -> Result<HilReport, HilError> {
    let bus = rcm_host::can_bus::open_socketcan(interface).map_err(|e| {
        HilError::Can(format!("{interface}: {e} (is it up? `ip link set {interface} up type can bitrate 500000`)"))
    })?;
    let key = options.key.ok_or(HilError::NoKey)?;
    std::thread::sleep(options.connect_after);
    drive(scenario, Box::new(RemoteWire::over(bus, REPLY_TIMEOUT, key)), "socketcan", options.mode)
}

/// SocketCAN is Linux's: elsewhere `--can` says so.
///
/// # Errors
/// Always.
#[cfg(not(target_os = "linux"))]
pub fn run_socketcan(_scenario: &Scenario, interface: &str, _options: HilOptions) -> Result<HilReport, HilError> {
    Err(HilError::Can(format!("{interface}: SocketCAN is only on Linux")))
}

/// Runs `scenario` against a device holding `key` on an open byte stream whose reads
/// time out (a serial port, a pseudo-terminal).
///
/// # Errors
/// [`HilError`]: the session, a lost device.
pub fn run_on_stream<T: std::io::Read + std::io::Write + 'static>(
    scenario: &Scenario,
    io: T,
    key: LinkKey,
) -> Result<HilReport, HilError> {
    drive(scenario, Box::new(RemoteWire::new(io, REPLY_TIMEOUT, key)), "serial-port", Mode::Lockstep)
}

fn drive(scenario: &Scenario, wire: Box<dyn Exchange>, link: &'static str, mode: Mode) -> Result<HilReport, HilError> {
    let sim_error = |e: SimError| match e {
        SimError::Session(SessionError::DeviceRebooted { what }) => {
            HilError::DeviceRebooted(format!("while answering {what:?}"))
        }
        other => HilError::Sim(other),
    };
    let session = Session::attach(wire).map_err(|e| sim_error(SimError::Session(e)))?;
    let (run, device, mut session) = match mode {
        Mode::Lockstep => run_on_device(scenario, session, link),
        Mode::FreeRunning => crate::closed_loop::realtime::run_free_running(scenario, session, link),
    }
    .map_err(sim_error)?;
    let board = session.shutdown();
    Ok(HilReport {
        run,
        device,
        stack_used_bytes: board.map(|r| r.stack_used_bytes),
        stack_size_bytes: board.map(|r| r.stack_size_bytes),
        mode: mode.name(),
        device_period_us: board.and_then(|b| MeanMaxUs::from(b.period)),
        pose_to_twist_us: board.and_then(|b| MeanMaxUs::from(b.pose_to_twist)),
        board,
        exit_code: None,
    })
}
