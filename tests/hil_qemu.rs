//! Host-in-the-loop under QEMU: the firmware binary on the emulated Cortex-M4F board.
//!
//! - Lockstep: it computes the host's bits, also when the host connects 5 s after boot;
//!   its pose → twist latency is measured; a firmware that panics fails the run with its
//!   exit status.
//! - Free-running: the device's own timer paces the closed loop in real time to the end
//!   of the default path, with its period measured on its own clock.
//! - An `EStop` sent while the device streams telemetry on every step: the very next
//!   twist is zero and the state latched.
//! - A build whose control step stalls is reset by its watchdog, and the host sees it;
//!   reset in the middle of an insertion, the board still refuses a new approach.
//! - No new approach from inside (after Stop, Reset, a new path, or in Done).
//! - The board authenticates every frame: forged, replayed and unsigned ones are
//!   refused and counted, an unsigned EStop stops it, another key and a blank key page
//!   are reported.
//!
//! - QEMU dies with the host that started it, killed (`SIGKILL`) or not.
//!
//! Needs `qemu-system-arm`, the thumbv7em-none-eabihf target and flip-link. Without QEMU
//! each test says so on the terminal (`SKIPPED: ...`, past the harness's capture) and
//! passes, unless `REQUIRE_QEMU=1` (as in CI), where it fails. The
//! tests take turns (a lock): the real-time ones must not share the two cores.

use std::io::{BufRead, Write};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use host_sim::closed_loop::hil::{HilError, HilOptions, run_qemu};
use host_sim::closed_loop::sim::run_with;
use host_sim::scenarios::scenario::Scenario;
use protocol::{DeviceMessage, HostMessage, Mode, NackReason, PoseMsg, What};
use rcm_host::qemu::{build_qemu_firmware, finish_qemu, start_qemu, workspace_root};
use rcm_host::remote::{REPLY_TIMEOUT, RemoteWire};
use rcm_host::session::{LinkKind, Session, Supervision, configure_message};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn qemu_present() -> bool {
    let found = Command::new("qemu-system-arm").arg("--version").output().is_ok_and(|o| o.status.success());
    if !found {
        assert_ne!(
            std::env::var("REQUIRE_QEMU").as_deref(),
            Ok("1"),
            "REQUIRE_QEMU=1 but qemu-system-arm is not installed"
        );
        // Straight to the terminal: the test harness keeps what `eprintln!` says from a
        // test that passes, and a skip it hides reads as a pass.
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED: qemu-system-arm not found: host-in-the-loop test not run (set REQUIRE_QEMU=1 to make this fail)"
        );
    }
    found
}

/// The firmware with `features`, in a target directory of its own (no contention with
/// the test build's lock). One directory for every variant: the tests take turns, and
/// each uses its ELF before the next build overwrites it.
fn firmware(features: &str) -> std::path::PathBuf {
    build_qemu_firmware(features, &workspace_root().join("target/hil-test")).unwrap()
}

/// A moving incision point on the Cortex-M4F: the R observations in each `Pose`, the
/// filter and the feed-forward compute the host's bits (70 s: the approach and the
/// first 7 s of insertion, where the lever is short and the limits bind).
#[test]
fn breathing_and_retraction_compute_the_host_bits_on_the_board() {
    if !qemu_present() {
        return;
    }
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let scenario = Scenario { max_duration_s: 70.0, ..Scenario::built_in("breathing").unwrap() };
    let elf = firmware("board-mps2-an386");
    let hil = run_qemu(&scenario, &elf, HilOptions::default()).unwrap();
    let serial = run_with(&scenario, LinkKind::Serial).unwrap();
    assert!(hil.run.fault.is_none() && hil.run.insertion_steps > 500, "{:?}", hil.run);
    assert_eq!(hil.run.twist_digest, serial.twist_digest, "the Cortex-M4F computes the host's bits");
    // A retraction run (`--retract-at-s 120` on the default scenario): the same bits.
    let retract = Scenario { retract_at_s: Some(120.0), ..Scenario::paper() };
    let hil = run_qemu(&retract, &elf, HilOptions::default()).unwrap();
    let serial = run_with(&retract, LinkKind::Serial).unwrap();
    assert!(hil.run.retraction.as_ref().is_some_and(|r| r.retracted), "{:?}", hil.run.retraction);
    assert_eq!(hil.run.twist_digest, serial.twist_digest, "retraction on the board");
}

#[test]
fn lockstep_computes_the_host_bits_even_when_the_host_connects_late_and_a_panic_fails() {
    if !qemu_present() {
        return;
    }
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let scenario = Scenario::paper();
    let elf = firmware("board-mps2-an386");
    let hil = run_qemu(&scenario, &elf, HilOptions::default()).unwrap();
    let serial = run_with(&scenario, LinkKind::Serial).unwrap();
    assert_eq!(hil.exit_code, Some(0));
    assert!(hil.run.reached_end && hil.run.fault.is_none());
    assert_eq!(hil.run.twist_digest, serial.twist_digest, "the Cortex-M4F computes the host's bits");
    assert_eq!(hil.run.rcm_error_mm, serial.rcm_error_mm);
    assert_eq!(hil.run.path_error_mm, serial.path_error_mm);
    assert!(hil.device.step_cycles_insertion.mean > hil.device.step_cycles_approach.mean);
    assert!(hil.device.step_cycles_approach.mean > 100.0, "{:?}", hil.device);
    // A clock read that raced a counter wrap once made one step 1 ms (10^6 instructions)
    // long: no step of this scenario takes more than 10^5.
    assert!(hil.device.step_cycles_insertion.max < 100_000.0, "{:?}", hil.device);
    assert!(hil.device.step_cycles_approach.max < 100_000.0, "{:?}", hil.device);
    assert!(hil.stack_used_bytes.is_some_and(|u| u > 0 && Some(u) < hil.stack_size_bytes));
    // The latency of many poses was measured, in virtual time (instructions): tens of
    // µs. A pose handled in the same poll as the one before it shares one measurement;
    // how often that happens depends on how fast the host answers (seen: 517 to 1,700
    // of 1,797 poses measured, fewer when another process keeps the second core busy).
    let latency = hil.pose_to_twist_us.unwrap();
    let steps = hil.run.approach_steps + hil.run.insertion_steps + 1;
    assert!(u64::from(latency.count) * 4 >= steps, "{latency:?} for {steps} poses");
    assert!(latency.mean > 1.0 && latency.max_abs_error < 1_000.0, "{latency:?}");
    let board = hil.board.unwrap();
    assert_eq!((board.rx_overruns, board.tx_frames_dropped), (0, 0), "{board:?}");

    // A board up for 5 s before the host says Hello: the same bits (the device never
    // compares the host's clock with its own).
    // With a key given (as `hil --qemu --key-file K` does), written to the key page.
    let key = rcm_host::keys::random_key();
    let late = HilOptions { connect_after: Duration::from_secs(5), key: Some(key), ..HilOptions::default() };
    let hil = run_qemu(&scenario, &elf, late).unwrap();
    assert!(hil.run.reached_end && hil.run.fault.is_none());
    assert_eq!(hil.run.twist_digest, serial.twist_digest);

    // The same firmware built to panic while running: the run fails, with status 1.
    let elf = firmware("board-mps2-an386,inject-panic");
    match run_qemu(&scenario, &elf, HilOptions::default()) {
        Err(HilError::FirmwareFailed { code: Some(1), .. }) => {}
        other => panic!("expected the firmware's exit status 1, got {other:?}"),
    }
}

/// The default path in real time (3 min), paced by the device's timer. Its period,
/// measured on its own clock, is Ts on average within 0.1 %. The errors are bounded
/// loosely: the host's plant runs on wall time, QEMU's thread is scheduled by a loaded
/// 2-core machine (the worst period error seen was 9–15 ms), and poses reach the device
/// up to 10 ms before its step. Measured: RCM max 4.7e-5 mm, path max 7.7e-3 mm.
#[test]
fn free_running_on_the_device_timer_reaches_the_end() {
    if !qemu_present() {
        return;
    }
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let elf = firmware("board-mps2-an386");
    let options = HilOptions { mode: Mode::FreeRunning, ..HilOptions::default() };
    let hil = run_qemu(&Scenario::paper(), &elf, options).unwrap();
    assert_eq!(hil.mode, "free-running");
    assert!(hil.run.reached_end && hil.run.fault.is_none(), "{:?}", hil.run.fault);
    let period = hil.device_period_us.unwrap();
    let ts_us = hil.run.ts * 1e6;
    assert!(period.count > 1_500, "{period:?}");
    assert!((period.mean - ts_us).abs() < 1e-3 * ts_us, "mean period {} µs against Ts {ts_us} µs", period.mean);
    assert!(hil.run.rcm_error_mm.max < 0.05, "{:?}", hil.run.rcm_error_mm);
    assert!(hil.run.path_error_mm.max < 0.1, "{:?}", hil.run.path_error_mm);
    assert_eq!(hil.board.unwrap().rx_overruns, 0);
}

/// EStop in the middle of a stream of twists and telemetry (free-running, Ts = 10 ms,
/// telemetry every step): the interrupt-driven UART takes it while the device sends, the
/// twist just before its `Ack` is zero, nothing moves after, and the state is latched.
#[test]
fn estop_while_the_device_streams_telemetry_stops_at_once() {
    if !qemu_present() {
        return;
    }
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let elf = firmware("board-mps2-an386");
    let key = rcm_host::keys::random_key();
    let (child, stream) = start_qemu(&elf, false, Some(&key)).unwrap();
    let mut session = Session::attach(Box::new(RemoteWire::new(stream, REPLY_TIMEOUT, key))).unwrap();
    let scenario = Scenario::paper().with(None, Some(0.01), None);
    let sup = Supervision { mode: Mode::FreeRunning, telemetry_every: 1, ..Supervision::default() };
    let points = scenario.path.points().unwrap();
    session.open(&configure_message(&scenario.config, &sup), &points).unwrap();
    let (position_m, orientation_wxyz) = scenario.initial_pose.measured_raw();
    let started = Instant::now();
    let mut seq = 0;
    let mut pose = |wire: &mut dyn rcm_host::session::Exchange| {
        seq += 1;
        let t_us = started.elapsed().as_micros() as u64;
        assert!(wire.send_only(&HostMessage::Pose(PoseMsg {
            seq,
            t_us,
            age_us: 0,
            position_m,
            orientation_wxyz,
            incision: None
        })));
    };
    // One second of streaming.
    let (mut twists, mut telemetry) = (0, 0);
    while started.elapsed() < Duration::from_secs(1) {
        pose(session.wire.as_mut());
        for m in session.wire.poll(Duration::from_millis(5)) {
            twists += usize::from(matches!(m, DeviceMessage::Twist(t) if t.v_ee.iter().any(|c| *c != 0.0)));
            telemetry += usize::from(matches!(m, DeviceMessage::Telemetry(_)));
        }
    }
    assert!(twists > 50 && telemetry > 50, "streaming: {twists} moving twists, {telemetry} telemetry");
    assert!(session.wire.send_only(&HostMessage::EStop));
    let until_ack = session.wire.poll(Duration::from_millis(500));
    let ack =
        until_ack.iter().position(|m| *m == DeviceMessage::Ack { what: What::EStop }).expect("EStop acknowledged");
    assert!(
        matches!(&until_ack[ack - 1], DeviceMessage::Twist(t) if t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0)),
        "the twist just before the Ack is zero: {:?}",
        &until_ack[ack.saturating_sub(3)..=ack]
    );
    // After it: poses are refused as latched, no twist moves, no step runs.
    let mut after: Vec<DeviceMessage> = until_ack[ack + 1..].to_vec();
    for _ in 0..20 {
        pose(session.wire.as_mut());
        after.extend(session.wire.poll(Duration::from_millis(10)));
    }
    assert!(!after.iter().any(|m| matches!(m, DeviceMessage::Telemetry(_))), "{after:?}");
    assert!(
        after.iter().all(|m| match m {
            DeviceMessage::Twist(t) => t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0),
            DeviceMessage::Nack { what: What::Pose, reason } => *reason == NackReason::Latched,
            _ => false,
        }),
        "{after:?}"
    );
    assert!(after.iter().any(|m| matches!(m, DeviceMessage::Nack { reason: NackReason::Latched, .. })));
    let start = session.wire.exchange(&HostMessage::Start);
    assert!(start.contains(&DeviceMessage::Nack { what: What::Start, reason: NackReason::Latched }), "{start:?}");
    let board = session.shutdown().expect("report");
    assert_eq!((board.rx_overruns, board.tx_frames_dropped), (0, 0), "{board:?}");
    assert_eq!(finish_qemu(child, Duration::from_secs(5)), Some(0));
}

/// A build whose main loop stops serving its control timer after 200 steps (the loop and
/// the link still run): the watchdog is no longer fed, its NMI turns motion off, its
/// reset reboots the board, and the host reports the reboot (`Ready` mid-run).
#[test]
fn the_watchdog_resets_a_stalled_control_step_and_the_host_sees_it() {
    if !qemu_present() {
        return;
    }
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let elf = firmware("board-mps2-an386,inject-stall");
    let scenario = Scenario::paper().with(None, Some(0.01), None);
    let options = HilOptions { mode: Mode::FreeRunning, ..HilOptions::default() };
    match run_qemu(&scenario, &elf, options.clone()) {
        Err(HilError::DeviceRebooted(_)) => {}
        other => panic!("expected a watchdog reboot, got {other:?}"),
    }
    // The same scenario on the normal build runs without a reboot.
    let elf = firmware("board-mps2-an386");
    let fast = Scenario { max_duration_s: 3.0, ..scenario };
    let hil = run_qemu(&fast, &elf, options).unwrap();
    assert!(hil.run.fault.is_none() && !hil.run.reached_end, "3 s of the approach: {:?}", hil.run.fault);
}

/// The restart rule on the Cortex-M4F binary: with the tip past R, `Start` resumes the
/// insertion or is refused (`TipPastIncision`), never a new approach; in `Done` it is
/// refused. (Each half on a freshly booted board: nothing but a reboot forgets that the
/// tip went in.)
#[test]
fn no_new_approach_from_inside_on_the_board() {
    if !qemu_present() {
        return;
    }
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let elf = firmware("board-mps2-an386");
    let config = controller_core::Config::default();
    let configure = configure_message(&config, &Supervision::default());
    for case in ["inside", "done", "retracted"] {
        let key = rcm_host::keys::random_key();
        let (child, stream) = start_qemu(&elf, false, Some(&key)).unwrap();
        let mut session = Session::attach(Box::new(RemoteWire::new(stream, REPLY_TIMEOUT, key))).unwrap();
        session.open(&configure, &integration_tests::straight_path(40)).unwrap();
        if case == "done" {
            integration_tests::check_no_new_approach_from_done(&mut session);
        } else if case == "retracted" {
            integration_tests::check_retraction_lets_a_new_approach_begin(&mut session);
        } else {
            let another = controller_core::Config { lambda_per_s: 2.0, ..config };
            let another = configure_message(&another, &Supervision::default());
            integration_tests::check_no_new_approach_from_inside(&mut session, &another);
        }
        assert!(session.shutdown().is_some());
        assert_eq!(finish_qemu(child, Duration::from_secs(5)), Some(0));
    }
}

/// The board authenticates every frame: with its key a session runs; unsigned, forged
/// and replayed frames get one `Nack` each and are counted in its `Report`; an unsigned
/// `EStop` stops it; a host with another key is told so; a board whose key page is blank
/// takes nothing but `EStop` and says `NoKey`.
#[test]
fn the_board_authenticates_every_frame() {
    use protocol::{Authenticator, HELLO, HostFrame};
    if !qemu_present() {
        return;
    }
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let elf = firmware("board-mps2-an386");
    let key = rcm_host::keys::random_key();
    let (child, stream) = start_qemu(&elf, false, Some(&key)).unwrap();
    let mut s = Session::attach(Box::new(RemoteWire::new(stream, REPLY_TIMEOUT, key.clone()))).unwrap();
    let configure = configure_message(&controller_core::Config::default(), &Supervision::default());
    s.open(&configure, &integration_tests::straight_path(40)).unwrap();
    let mut stranger = Authenticator::new(Some(rcm_host::keys::random_key()), u64::MAX / 2);
    let mut old = Authenticator::new(Some(key.clone()), 1);
    let pose = integration_tests::aligned_pose(1, 100_000, -2e-3, 0.0);
    let attacks = [
        (HostFrame::Plain(HostMessage::Reset), NackReason::Unauthenticated),
        (stranger.seal_host(HostMessage::Pose(pose)), NackReason::Unauthenticated),
        (old.seal_host(HostMessage::Start), NackReason::Replayed { last_counter: 0 }),
    ];
    for (frame, reason) in &attacks {
        let replies = s.wire.exchange_frame(frame);
        let what = frame.message().what();
        assert!(
            matches!(replies.as_slice(), [DeviceMessage::Nack { what: w, reason: r }]
                if *w == what && std::mem::discriminant(r) == std::mem::discriminant(reason)),
            "{frame:?}: {replies:?}"
        );
    }
    // The genuine host is still served, and moves.
    let r = s.pose(pose).unwrap();
    assert!(r.twist.v_ee.iter().any(|c| *c != 0.0), "{r:?}");
    // Anyone may stop it.
    let replies = s.wire.exchange_frame(&HostFrame::Plain(HostMessage::EStop));
    assert!(replies.contains(&DeviceMessage::Ack { what: What::EStop }), "{replies:?}");
    let start = s.wire.exchange(&HostMessage::Start);
    assert!(start.contains(&DeviceMessage::Nack { what: What::Start, reason: NackReason::Latched }), "{start:?}");
    let board = s.shutdown().expect("report");
    assert_eq!(board.auth_refused, 3, "{board:?}");
    assert_eq!(finish_qemu(child, Duration::from_secs(5)), Some(0));

    // A host with another key: told so at Hello.
    let (child, stream) = start_qemu(&elf, false, Some(&key)).unwrap();
    let mut s =
        Session::attach(Box::new(RemoteWire::new(stream, Duration::from_millis(500), rcm_host::keys::random_key())))
            .unwrap();
    s.retries = 1;
    assert_eq!(
        s.request(&HostMessage::Hello(HELLO), What::Hello).map(|_| ()),
        Err(rcm_host::session::SessionError::KeyMismatch { what: What::Hello })
    );
    drop(s);
    let _ = finish_qemu(child, Duration::from_millis(100));

    // A blank key page: nothing but EStop, and it says why.
    let (child, stream) = start_qemu(&elf, false, None).unwrap();
    let mut s = Session::attach(Box::new(RemoteWire::new(stream, REPLY_TIMEOUT, key))).unwrap();
    assert_eq!(
        s.request(&HostMessage::Hello(HELLO), What::Hello).map(|_| ()),
        Err(rcm_host::session::SessionError::Nack { what: What::Hello, reason: NackReason::NoKey })
    );
    drop(s);
    let _ = finish_qemu(child, Duration::from_millis(100));
}

/// A watchdog reset in the middle of the insertion does not make the board forget that
/// the tip went in: the build that stalls its control step is started with the tip at
/// R (insertion from the first step), its watchdog resets it, and the rebooted board
/// refuses the new approach a fresh session asks for (`TipPastIncision`), from the
/// record it keeps in `.uninit` RAM.
#[test]
fn a_watchdog_reset_inside_the_tissue_refuses_a_new_approach() {
    use host_sim::closed_loop::sim::SimError;
    use nalgebra::{UnitQuaternion, Vector3};
    use rcm_host::session::SessionError;
    if !qemu_present() {
        return;
    }
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let elf = firmware("board-mps2-an386,inject-stall");
    let mut scenario = Scenario::paper().with(None, Some(0.01), None);
    let axis_down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2);
    let r = scenario.incision_point();
    let tool = f64::from(scenario.config.tool_length_m);
    scenario.initial_pose = host_sim::plant::robot::RobotPose {
        position_world_m: r - (axis_down * Vector3::y()) * tool,
        orientation_world: axis_down,
    };
    let key = rcm_host::keys::random_key();
    let (child, stream) = start_qemu(&elf, false, Some(&key)).unwrap();
    let after_reset = stream.try_clone().unwrap();
    let session = Session::attach(Box::new(RemoteWire::new(stream, REPLY_TIMEOUT, key.clone()))).unwrap();
    match host_sim::closed_loop::realtime::run_free_running(&scenario, session, "qemu") {
        Err(SimError::Session(SessionError::DeviceRebooted { .. })) => {}
        other => panic!("expected a watchdog reboot, got {:?}", other.map(|(r, ..)| r.fault)),
    }
    // A fresh host on the rebooted board (what the first host's last poses got back is
    // read and dropped first).
    let mut wire = RemoteWire::new(after_reset, REPLY_TIMEOUT, key);
    // Until half a second of silence (at most 10 s): under load the last replies come
    // late, and one arriving during `attach` would read as an unexpected boot message.
    for _ in 0..20 {
        if rcm_host::session::Exchange::poll(&mut wire, Duration::from_millis(500)).is_empty() {
            break;
        }
    }
    let mut s = Session::attach(Box::new(wire)).unwrap();
    let sup = Supervision { mode: Mode::FreeRunning, ..Supervision::default() };
    let points = scenario.path.points().unwrap();
    assert_eq!(
        s.open(&configure_message(&scenario.config, &sup), &points),
        Err(SessionError::Nack { what: What::Start, reason: NackReason::TipPastIncision })
    );
    drop(s);
    let _ = finish_qemu(child, Duration::from_millis(100));
}

/// Without QEMU the skip is said on the terminal, not only in the harness's captured
/// output (which it drops for a test that passes): this binary, run again with no
/// `qemu-system-arm` on its `PATH`, says `SKIPPED`.
#[test]
fn without_qemu_the_skip_is_visible() {
    let out = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "breathing_and_retraction_compute_the_host_bits_on_the_board", "--test-threads=1"])
        .env("PATH", "/nonexistent")
        .env_remove("REQUIRE_QEMU")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("SKIPPED: qemu-system-arm not found"), "stderr: {stderr}");
}

/// Set for the child of [`qemu_dies_with_its_host`]: the ELF it runs.
const HOST_CHILD_ELF: &str = "RCM_TEST_QEMU_HOST_CHILD_ELF";

/// The host process [`qemu_dies_with_its_host`] kills: starts QEMU, says its pid, and
/// waits to be killed. Does nothing unless run so.
#[test]
#[ignore = "the child process of qemu_dies_with_its_host"]
fn qemu_host_child() {
    let Some(elf) = std::env::var_os(HOST_CHILD_ELF) else { return };
    let key = rcm_host::keys::random_key();
    let (child, _stream) = start_qemu(std::path::Path::new(&elf), false, Some(&key)).unwrap();
    let _ = writeln!(std::io::stdout(), "QEMU_PID={}", child.id());
    let _ = std::io::stdout().flush();
    std::thread::sleep(Duration::from_secs(60));
}

/// A host killed with `SIGKILL` (no chance to clean up) takes its QEMU with it: the
/// emulator does not go on spinning at full CPU.
#[test]
fn qemu_dies_with_its_host() {
    if !qemu_present() {
        return;
    }
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let elf = firmware("board-mps2-an386");
    let mut host = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "qemu_host_child", "--ignored", "--test-threads=1"])
        .env(HOST_CHILD_ELF, &elf)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = std::io::BufReader::new(host.stdout.take().unwrap());
    let pid: u32 = stdout
        .lines()
        .map_while(Result::ok)
        .find_map(|l| l.split("QEMU_PID=").nth(1).map(|p| p.trim().parse().unwrap()))
        .expect("the child started QEMU");
    let alive = || {
        std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .is_ok_and(|stat| stat.rsplit(')').next().is_some_and(|rest| !rest.trim_start().starts_with('Z')))
    };
    assert!(alive(), "QEMU {pid} runs");
    host.kill().unwrap();
    host.wait().unwrap();
    let deadline = Instant::now() + Duration::from_secs(3);
    while alive() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let survived = alive();
    if survived {
        // Not left behind by the test either.
        let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
    }
    assert!(!survived, "QEMU {pid} outlived its killed host by 3 s");
}
