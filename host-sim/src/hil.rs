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

use std::io::Read;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::remote::{REPLY_TIMEOUT, RemoteWire};
use crate::scenario::Scenario;
use crate::session::{Exchange, Session};
use crate::sim::{DeviceFigures, RunReport, SimError, run_on_device};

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
    /// QEMU's exit status (the firmware's semihosting exit); `None` on a real board.
    pub exit_code: Option<i32>,
}

/// Why a host-in-the-loop run failed.
#[derive(Debug)]
pub enum HilError {
    /// `qemu-system-arm` could not be started.
    QemuMissing(String),
    /// Building the firmware failed.
    Build(String),
    /// The firmware exited with a failure (panic, HardFault) or was killed.
    FirmwareFailed {
        /// QEMU's exit status.
        code: Option<i32>,
        /// What went wrong on the way.
        during: String,
    },
    /// The serial port could not be opened.
    Port(String),
    /// The session or the closed loop failed.
    Sim(SimError),
    /// Anything else on the host side.
    Io(String),
}

impl std::fmt::Display for HilError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::QemuMissing(e) => {
                write!(f, "cannot start qemu-system-arm ({e}): install it, e.g. `apt-get install qemu-system-arm`")
            }
            Self::Build(e) => write!(f, "building the firmware failed: {e}"),
            Self::FirmwareFailed { code, during } => match code {
                Some(c) => write!(f, "the firmware exited with status {c} (panic or HardFault) {during}"),
                None => write!(f, "the firmware was killed (no exit status) {during}"),
            },
            Self::Port(e) => write!(f, "cannot open the serial port: {e}"),
            Self::Sim(e) => write!(f, "{e}"),
            Self::Io(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for HilError {}

/// The workspace's root (this crate's parent directory).
#[must_use]
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// Builds the emulated board's firmware with `features` (e.g. `board-mps2-an386`) into
/// `target_dir`, and returns the ELF's path.
///
/// # Errors
/// [`HilError::Build`] with cargo's exit status.
pub fn build_qemu_firmware(features: &str, target_dir: &Path) -> Result<PathBuf, HilError> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = Command::new(cargo)
        .current_dir(workspace_root())
        .args(["build", "--release", "-p", "firmware", "--bin", "rcm-mps2-an386", "--target", "thumbv7em-none-eabihf"])
        .args(["--features", features])
        .arg("--target-dir")
        .arg(target_dir)
        .status()
        .map_err(|e| HilError::Build(e.to_string()))?;
    if !status.success() {
        return Err(HilError::Build(format!("cargo build exited with {status}")));
    }
    Ok(target_dir.join("thumbv7em-none-eabihf/release/rcm-mps2-an386"))
}

fn wait_exit(child: &mut Child, within: Duration) -> Option<i32> {
    let deadline = Instant::now() + within;
    while Instant::now() < deadline {
        if let Ok(Some(status)) = child.try_wait() {
            return status.code();
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

/// Runs `scenario` against the firmware ELF under QEMU.
///
/// # Errors
/// [`HilError`]: QEMU missing, the firmware failing (with its exit status) or hanging,
/// the session refused.
pub fn run_qemu(scenario: &Scenario, elf: &Path) -> Result<HilReport, HilError> {
    let listener = TcpListener::bind("127.0.0.1:0").map_err(|e| HilError::Io(e.to_string()))?;
    let port = listener.local_addr().map_err(|e| HilError::Io(e.to_string()))?.port();
    let defmt_log = std::fs::File::create(elf.with_extension("defmt")).map_err(|e| HilError::Io(e.to_string()))?;
    let mut child = Command::new("qemu-system-arm")
        .args(["-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none"])
        .args(["-semihosting-config", "enable=on,target=native", "-icount", "shift=0"])
        .arg("-chardev")
        .arg(format!("socket,id=u0,host=127.0.0.1,port={port},server=off,nodelay=on"))
        .args(["-serial", "chardev:u0", "-kernel"])
        .arg(elf)
        // Extra QEMU arguments for profiling, e.g. `-d exec,nochain -D qemu.log`.
        .args(std::env::var("RCM_QEMU_ARGS").unwrap_or_default().split_whitespace())
        .stdin(Stdio::null())
        .stdout(defmt_log)
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| HilError::QemuMissing(e.to_string()))?;

    listener.set_nonblocking(true).map_err(|e| HilError::Io(e.to_string()))?;
    let deadline = Instant::now() + Duration::from_secs(10);
    let stream = loop {
        match listener.accept() {
            Ok((s, _)) => break s,
            Err(_) if Instant::now() < deadline => {
                if let Ok(Some(status)) = child.try_wait() {
                    let mut err = String::new();
                    if let Some(mut e) = child.stderr.take() {
                        let _ = e.read_to_string(&mut err);
                    }
                    return Err(HilError::FirmwareFailed {
                        code: status.code(),
                        during: format!("before connecting: {err}"),
                    });
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => {
                let _ = child.kill();
                return Err(HilError::Io(format!("QEMU did not connect within 10 s: {e}")));
            }
        }
    };
    let setup = stream
        .set_nonblocking(false)
        .and_then(|()| stream.set_nodelay(true))
        .and_then(|()| stream.set_read_timeout(Some(Duration::from_millis(50))));
    if let Err(e) = setup {
        let _ = child.kill();
        return Err(HilError::Io(e.to_string()));
    }
    let outcome = drive(scenario, Box::new(RemoteWire::new(stream, REPLY_TIMEOUT)), "qemu");
    // The firmware exits after `Shutdown`; the socket stays open until it has (closing
    // it early loses bytes QEMU has not read yet).
    let code = wait_exit(&mut child, Duration::from_secs(5));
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
pub fn run_serial(scenario: &Scenario, port: &str, baud: u32) -> Result<HilReport, HilError> {
    let io = serialport::new(port, baud)
        .timeout(Duration::from_millis(50))
        .open()
        .map_err(|e| HilError::Port(format!("{port}: {e}")))?;
    run_on_stream(scenario, io)
}

/// Runs `scenario` against a device on an open byte stream whose reads time out (a
/// serial port, a pseudo-terminal).
///
/// # Errors
/// [`HilError`]: the session, a lost device.
pub fn run_on_stream<T: std::io::Read + std::io::Write + 'static>(
    scenario: &Scenario,
    io: T,
) -> Result<HilReport, HilError> {
    drive(scenario, Box::new(RemoteWire::new(io, REPLY_TIMEOUT)), "serial-port")
}

fn drive(scenario: &Scenario, wire: Box<dyn Exchange>, link: &'static str) -> Result<HilReport, HilError> {
    let session = Session::attach(wire).map_err(|e| HilError::Sim(SimError::Session(e)))?;
    let (run, device, mut session) = run_on_device(scenario, session, link).map_err(HilError::Sim)?;
    let report = session.wire.shutdown();
    Ok(HilReport {
        run,
        device,
        stack_used_bytes: report.map(|r| r.0),
        stack_size_bytes: report.map(|r| r.1),
        exit_code: None,
    })
}
