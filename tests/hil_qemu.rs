//! Host-in-the-loop under QEMU: the firmware binary, on the emulated Cortex-M4F board,
//! computes bit for bit what the host computes; a firmware that panics fails the run with
//! its exit status.
//!
//! Needs `qemu-system-arm`, the thumbv7em-none-eabihf target and flip-link. Without QEMU
//! the test says so and passes, unless `REQUIRE_QEMU=1` (as in CI), where it fails.

use std::process::Command;

use host_sim::hil::{HilError, build_qemu_firmware, run_qemu, workspace_root};
use host_sim::scenario::Scenario;
use host_sim::session::LinkKind;
use host_sim::sim::run_with;

fn qemu_present() -> bool {
    let found = Command::new("qemu-system-arm").arg("--version").output().is_ok_and(|o| o.status.success());
    if !found {
        assert_ne!(
            std::env::var("REQUIRE_QEMU").as_deref(),
            Ok("1"),
            "REQUIRE_QEMU=1 but qemu-system-arm is not installed"
        );
        eprintln!("qemu-system-arm not found: host-in-the-loop test not run (set REQUIRE_QEMU=1 to make this fail)");
    }
    found
}

#[test]
fn the_firmware_binary_under_qemu_computes_the_host_bits_and_a_panic_fails() {
    if !qemu_present() {
        return;
    }
    // A target directory of its own: no contention with the test build's lock.
    let target = workspace_root().join("target/hil-test");
    let scenario = Scenario::paper();

    let elf = build_qemu_firmware("board-mps2-an386", &target).unwrap();
    let hil = run_qemu(&scenario, &elf).unwrap();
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

    // The same firmware built to panic while running: the run fails, with status 1.
    let elf = build_qemu_firmware("board-mps2-an386,inject-panic", &target).unwrap();
    match run_qemu(&scenario, &elf) {
        Err(HilError::FirmwareFailed { code: Some(1), .. }) => {}
        other => panic!("expected the firmware's exit status 1, got {other:?}"),
    }
}
