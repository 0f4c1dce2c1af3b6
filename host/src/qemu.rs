//! The firmware binary under QEMU, as a host process sees it: build (or find) the
//! emulated board's ELF, start `qemu-system-arm` with the board's UART on a loopback
//! socket and its key page provisioned, and wait for (or end) the process.
//!
//! The host binds a loopback socket on port 0 (no fixed ports, no races), QEMU's UART
//! connects to it with `nodelay=on` (without it a lockstep loop drops to ~23 round
//! trips/s), and `-icount shift=0` makes the SysTick count instructions. After a run the
//! host sends `Shutdown`; the firmware reports its stack use and exits through
//! semihosting, and QEMU's exit status is the firmware's: 0, or 1 after a panic or a
//! HardFault. QEMU's stdout (the defmt log, binary) is kept next to the ELF as
//! `<elf>.defmt`, for `defmt-print -e <elf> < <elf>.defmt`.
//!
//! QEMU dies with the thread that started it (on Linux, by `PR_SET_PDEATHSIG`): a host
//! killed in the middle of a run leaves no emulator spinning at full CPU behind it.

use std::io::Read;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use protocol::LinkKey;

/// Why QEMU, or the firmware under it, could not be started.
#[derive(Debug, thiserror::Error)]
pub enum QemuError {
    /// `qemu-system-arm` could not be started.
    #[error("cannot start qemu-system-arm ({0}): install it, e.g. `apt-get install qemu-system-arm`")]
    Missing(String),
    /// Building the firmware failed.
    #[error("building the firmware failed: {0}")]
    Build(String),
    /// The firmware exited (panic, HardFault) or was killed before it connected.
    #[error("{}", firmware_failed(*.code, during))]
    FirmwareFailed {
        /// QEMU's exit status, `None` if it was killed.
        code: Option<i32>,
        /// What went wrong on the way.
        during: String,
    },
    /// Anything else on the host side (the socket, the files beside the ELF).
    #[error("{0}")]
    Io(String),
}

/// What a firmware that failed under QEMU is reported as: its exit status (a panic or a
/// HardFault exits with 1) or that it was killed, and `during` what.
#[must_use]
pub fn firmware_failed(code: Option<i32>, during: &str) -> String {
    match code {
        Some(c) => format!("the firmware exited with status {c} (panic or HardFault) {during}"),
        None => format!("the firmware was killed (no exit status) {during}"),
    }
}

/// The workspace's root (this crate's parent directory).
#[must_use]
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// Builds the emulated board's firmware with `features` (e.g. `board-mps2-an386`) into
/// `target_dir`, and returns the ELF's path.
///
/// # Errors
/// [`QemuError::Build`] with cargo's exit status.
pub fn build_qemu_firmware(features: &str, target_dir: &Path) -> Result<PathBuf, QemuError> {
    // What the build needs, said by name before cargo fails on it deep in a link.
    let on_path = |exe: &str| {
        std::env::var_os("PATH").is_some_and(|paths| std::env::split_paths(&paths).any(|d| d.join(exe).is_file()))
    };
    if !on_path("flip-link") {
        return Err(QemuError::Build(
            "flip-link, the firmware's linker, is not installed: `cargo install flip-link --locked`".into(),
        ));
    }
    let rustc = std::env::var_os("RUSTC").unwrap_or_else(|| "rustc".into());
    let sysroot = Command::new(rustc).args(["--print", "sysroot"]).output().ok();
    let target_installed = sysroot.is_some_and(|o| {
        Path::new(String::from_utf8_lossy(&o.stdout).trim()).join("lib/rustlib/thumbv7em-none-eabihf").is_dir()
    });
    if !target_installed {
        return Err(QemuError::Build(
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
        .map_err(|e| QemuError::Build(e.to_string()))?;
    if !status.success() {
        return Err(QemuError::Build(format!("cargo build exited with {status}")));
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
) -> Result<(Child, std::net::TcpStream), QemuError> {
    let listener = TcpListener::bind("127.0.0.1:0").map_err(|e| QemuError::Io(e.to_string()))?;
    let port = listener.local_addr().map_err(|e| QemuError::Io(e.to_string()))?.port();
    let defmt_log = std::fs::File::create(elf.with_extension("defmt")).map_err(|e| QemuError::Io(e.to_string()))?;
    let key_file = key.map(|key| write_key_page(elf, key)).transpose()?;
    let key_page = match &key_file {
        Some(path) => {
            vec!["-device".to_owned(), format!("loader,file={},addr={KEY_PAGE_MPS2:#x},force-raw=on", path.display())]
        }
        None => Vec::new(),
    };
    let mut command = Command::new("qemu-system-arm");
    die_with_parent(&mut command);
    let mut child = command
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
        .map_err(|e| QemuError::Missing(e.to_string()))?;

    listener.set_nonblocking(true).map_err(|e| QemuError::Io(e.to_string()))?;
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
                    return Err(QemuError::FirmwareFailed {
                        code: status.code(),
                        during: format!("before connecting: {err}"),
                    });
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => {
                forget_key();
                let _ = child.kill();
                return Err(QemuError::Io(format!("QEMU did not connect within 10 s: {e}")));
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
        return Err(QemuError::Io(e.to_string()));
    }
    Ok((child, stream))
}

/// Has the process `command` starts killed (`SIGKILL`) when the thread that started it
/// ends: with the host that ran it, however the host ends (a `SIGKILL` included). QEMU
/// left behind spins at full CPU on a socket no one reads.
#[cfg(target_os = "linux")]
#[allow(unsafe_code)]
fn die_with_parent(command: &mut Command) {
    use std::os::unix::process::CommandExt;
    let parent = std::process::id();
    // SAFETY: the closure runs in the forked child before `exec`, where only
    // async-signal-safe calls are allowed: it calls `prctl` and `getppid` (both are) and
    // allocates nothing (`last_os_error` and `from_raw_os_error` do not allocate).
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The parent died between the fork and `prctl`: no signal will come.
            if u32::try_from(libc::getppid()).ok() != Some(parent) {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
}

/// Elsewhere QEMU outlives a host that is killed (one that exits kills it itself).
#[cfg(not(target_os = "linux"))]
fn die_with_parent(_command: &mut Command) {}

/// The mps2-an386 board's key page (`firmware/src/bin/rcm-mps2-an386/key_page.rs`).
pub const KEY_PAGE_MPS2: u32 = 0x003F_F000;

/// Writes `key` as the raw 32-byte key page image beside `elf` (readable by its owner
/// only), for QEMU's loader; its path. One file per process, so parallel runs never
/// share one.
fn write_key_page(elf: &Path, key: &LinkKey) -> Result<PathBuf, QemuError> {
    let path = elf.with_extension(format!("key-{}.bin", std::process::id()));
    let io = |e: std::io::Error| QemuError::Io(format!("{}: {e}", path.display()));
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
