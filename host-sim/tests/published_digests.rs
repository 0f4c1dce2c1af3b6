//! The twist digests the documentation quotes, each asserted here against the run it
//! is quoted for, in process (`--link direct`; other tests check that the firmware behind
//! a link, and under QEMU, computes the same bits). A digest that moves is a behaviour
//! change: the docs must move with it.

use host_sim::closed_loop::sim::run;
use host_sim::scenarios::scenario::Scenario;

fn digest(s: &Scenario) -> String {
    let r = run(s).unwrap();
    assert!(r.fault.is_none(), "{}: {r:?}", s.name);
    r.twist_digest
}

/// README.md, "What the main command prints" (`host-sim run`), and docs/FIRMWARE.md,
/// "Bit for bit" and the step-cost table: the paper's scenario, precise method.
#[test]
fn readme_and_firmware_md_the_default_run() {
    assert_eq!(digest(&Scenario::paper()), "0ebd10d3413f358f");
}

/// docs/FIRMWARE.md, "Bit for bit" and the step-cost table: `--method paper`.
#[test]
fn firmware_md_the_paper_method() {
    let s = Scenario::paper().with(Some(controller_core::Method::Paper), None, None);
    assert_eq!(digest(&s), "e86962a9f1494cce");
}

/// docs/SIMULATION.md (`hil --qemu --scenario noisy-tracker` gives the direct digest)
/// and docs/FIRMWARE.md's step-cost table: `noisy-tracker`.
#[test]
fn simulation_md_and_firmware_md_the_noisy_tracker() {
    assert_eq!(digest(&Scenario::built_in("noisy-tracker").unwrap()), "fdc269190c8473c7");
}

/// docs/FIRMWARE.md, the step cost after issue 11 and its table: `breathing`, to the end.
#[test]
fn firmware_md_breathing() {
    assert_eq!(digest(&Scenario::built_in("breathing").unwrap()), "e23850eaa329f09b");
}

/// docs/FIRMWARE.md, the step cost after issue 11: "the retraction run", the default
/// scenario with `--retract-at-s 120`.
#[test]
fn firmware_md_the_retraction_run() {
    let s = Scenario { retract_at_s: Some(120.0), ..Scenario::paper() };
    let r = run(&s).unwrap();
    assert!(r.retraction.as_ref().is_some_and(|x| x.retracted), "{:?}", r.retraction);
    assert_eq!(r.twist_digest, "dbc0a888666fb0b4");
}
