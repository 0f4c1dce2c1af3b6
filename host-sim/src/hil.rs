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

use protocol::{BoardReport, LinkKey, Mode};
use serde::Serialize;

use crate::remote::{REPLY_TIMEOUT, RemoteWire};
use crate::scenario::Scenario;
use crate::session::{Exchange, Session, SessionError};
use crate::sim::{DeviceFigures, RunReport, SimError, run_on_device};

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
    /// The device sent `Ready` again in the middle of the run: it was reset (by its
    /// watchdog, or a power cycle).
    DeviceRebooted(String),
    /// A board on a serial port, and no key given for it.
    NoKey,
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
            Self::NoKey => write!(
                f,
                "the board's link key is needed: --key-file FILE or {} (64 hexadecimal characters)",
                crate::keys::KEY_ENV
            ),
            Self::FirmwareFailed { code, during } => match code {
                Some(c) => write!(f, "the firmware exited with status {c} (panic or HardFault) {during}"),
                None => write!(f, "the firmware was killed (no exit status) {during}"),
            },
            Self::Port(e) => write!(f, "cannot open the serial port: {e}"),
            Self::Sim(e) => write!(f, "{e}"),
            Self::DeviceRebooted(during) => {
                write!(f, "the firmware rebooted during the run ({during}): its watchdog reset it, or it lost power")
            }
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
    // What the build needs, said by name before cargo fails on it deep in a link.
    let on_path = |exe: &str| {
        std::env::var_os("PATH").is_some_and(|paths| std::env::split_paths(&paths).any(|d| d.join(exe).is_file()))
    };
    if !on_path("flip-link") {
        return Err(HilError::Build(
            "flip-link, the firmware's linker, is not installed: `cargo install flip-link --locked`".into(),
        ));
    }
    let rustc = std::env::var_os("RUSTC").unwrap_or_else(|| "rustc".into());
    let sysroot = Command::new(rustc).args(["--print", "sysroot"]).output().ok();
    let target_installed = sysroot.is_some_and(|o| {
        Path::new(String::from_utf8_lossy(&o.stdout).trim()).join("lib/rustlib/thumbv7em-none-eabihf").is_dir()
    });
    if !target_installed {
        return Err(HilError::Build(
            "the Cortex-M4F target is not installed: `rustup target add thumbv7em-none-eabihf`".into(),
        ));
    }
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
pub fn run_qemu(scenario: &Scenario, elf: &Path, options: HilOptions) -> Result<HilReport, HilError> {
    let key = options.key.clone().unwrap_or_else(crate::keys::random_key);
    let (mut child, stream) = start_qemu(elf, options.mode == Mode::Lockstep, Some(&key))?;
    std::thread::sleep(options.connect_after);
    let outcome = drive(scenario, Box::new(RemoteWire::new(stream, REPLY_TIMEOUT, key)), "qemu", options.mode);
    if matches!(outcome, Err(HilError::DeviceRebooted(_))) {
        let _ = child.kill();
        let _ = child.wait();
        return outcome;
    }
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

/// A QEMU process running the firmware, and the socket its UART0 is connected to.
///
/// `count_instructions`: `-icount shift=0`, one instruction one virtual nanosecond, so
/// the board's clock counts instructions (lockstep: exact, repeatable step costs). Off,
/// the board's clock is the host's real time, as the free-running loop needs: under
/// `-icount` an idle guest's virtual time falls behind real time (about 10 % here).
///
/// `key`: written to the board's key page at start, as a flasher would (QEMU's generic
/// loader); `None` leaves the page blank (an unprovisioned board).
///
/// # Errors
/// QEMU missing, or the firmware failing before it connects.
pub fn start_qemu(
    elf: &Path,
    count_instructions: bool,
    key: Option<&LinkKey>,
) -> Result<(Child, std::net::TcpStream), HilError> {
    let listener = TcpListener::bind("127.0.0.1:0").map_err(|e| HilError::Io(e.to_string()))?;
    let port = listener.local_addr().map_err(|e| HilError::Io(e.to_string()))?.port();
    let defmt_log = std::fs::File::create(elf.with_extension("defmt")).map_err(|e| HilError::Io(e.to_string()))?;
    let key_file = key.map(|key| write_key_page(elf, key)).transpose()?;
    let key_page = match &key_file {
        Some(path) => {
            vec!["-device".to_owned(), format!("loader,file={},addr={KEY_PAGE_MPS2:#x},force-raw=on", path.display())]
        }
        None => Vec::new(),
    };
    let mut child = Command::new("qemu-system-arm")
        .args(["-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none"])
        .args(["-semihosting-config", "enable=on,target=native"])
        .args(if count_instructions { &["-icount", "shift=0"][..] } else { &[] })
        .arg("-chardev")
        .arg(format!("socket,id=u0,host=127.0.0.1,port={port},server=off,nodelay=on"))
        .args(["-serial", "chardev:u0"])
        .args(&key_page)
        .arg("-kernel")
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
    // QEMU reads the key page image when it resets the machine, which may come after it
    // connects the UART: the copy of the key on disk goes once the firmware has sent
    // something (so it ran), or QEMU has failed.
    let forget_key = || {
        if let Some(path) = &key_file {
            let _ = std::fs::remove_file(path);
        }
    };
    let stream = loop {
        match listener.accept() {
            Ok((s, _)) => {
                let _ = s.set_read_timeout(Some(Duration::from_secs(5)));
                let _ = s.peek(&mut [0u8; 1]);
                forget_key();
                break s;
            }
            Err(_) if Instant::now() < deadline => {
                if let Ok(Some(status)) = child.try_wait() {
                    forget_key();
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
                forget_key();
                let _ = child.kill();
                return Err(HilError::Io(format!("QEMU did not connect within 10 s: {e}")));
            }
        }
    };
    let setup = stream
        .set_nonblocking(false)
        .and_then(|()| stream.set_nodelay(true))
        // Short reads: a free-running host polls between its pose instants.
        .and_then(|()| stream.set_read_timeout(Some(Duration::from_millis(1))));
    if let Err(e) = setup {
        let _ = child.kill();
        return Err(HilError::Io(e.to_string()));
    }
    Ok((child, stream))
}

/// The mps2-an386 board's key page (`firmware/src/bin/rcm-mps2-an386/key_page.rs`).
pub const KEY_PAGE_MPS2: u32 = 0x003F_F000;

/// Writes `key` as the raw 32-byte key page image beside `elf` (readable by its owner
/// only), for QEMU's loader; its path. One file per process, so parallel runs never
/// share one.
fn write_key_page(elf: &Path, key: &LinkKey) -> Result<PathBuf, HilError> {
    let path = elf.with_extension(format!("key-{}.bin", std::process::id()));
    let io = |e: std::io::Error| HilError::Io(format!("{}: {e}", path.display()));
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
    let mut file = options.open(&path).map_err(io)?;
    std::io::Write::write_all(&mut file, key.bytes()).map_err(io)?;
    Ok(path)
}

/// Waits for QEMU to exit within `within`, else kills it; its exit status.
pub fn finish_qemu(mut child: Child, within: Duration) -> Option<i32> {
    wait_exit(&mut child, within)
}

/// Runs `scenario` against a board on a serial port.
///
/// # Errors
/// [`HilError`]: the port, the session, a lost board.
pub fn run_serial(scenario: &Scenario, port: &str, baud: u32, options: HilOptions) -> Result<HilReport, HilError> {
    let io = serialport::new(port, baud)
        .timeout(Duration::from_millis(1))
        .open()
        .map_err(|e| HilError::Port(format!("{port}: {e}")))?;
    let key = options.key.ok_or(HilError::NoKey)?;
    std::thread::sleep(options.connect_after);
    drive(scenario, Box::new(RemoteWire::new(io, REPLY_TIMEOUT, key)), "serial-port", options.mode)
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
        Mode::FreeRunning => crate::realtime::run_free_running(scenario, session, link),
    }
    .map_err(sim_error)?;
    let board = session.wire.shutdown();
    Ok(HilReport {
        run,
        device,
        stack_used_bytes: board.map(|r| r.stack_used_bytes),
        stack_size_bytes: board.map(|r| r.stack_size_bytes),
        mode: match mode {
            Mode::Lockstep => "lockstep",
            Mode::FreeRunning => "free-running",
        },
        device_period_us: board.and_then(|b| MeanMaxUs::from(b.period)),
        pose_to_twist_us: board.and_then(|b| MeanMaxUs::from(b.pose_to_twist)),
        board,
        exit_code: None,
    })
}
