//! # host-sim
//!
//! The simulator of the RCM path-following project, and the researcher's tool on top of
//! it: an exact robot plant in f64, the built-in scenarios, ground-truth metrics, the
//! closed-loop runner and its reports. The controller under test is `controller-core`,
//! in f32 exactly as on the target; the host's side of the link (session, links, key,
//! QEMU, link faults) is the `rcm-host` crate, which a real host uses as well.
//!
//! The folders, each built only on those above it:
//!
//! | folder | what it holds |
//! |---|---|
//! | [`plant`] | the emulated robot and tracker, the moving incision point |
//! | [`scenarios`] | the scenario type, the built-in scenarios, scenario files, paths |
//! | [`closed_loop`] | the closed loop (in process, over a link, real time, host-in-the-loop) and its metrics |
//! | [`analysis`] | reports, time series, figures, sweeps |
//! | [`checks`] | the soak and the fault campaign |
//!
//! The command line is the binary (`main.rs`).

pub mod analysis;
pub mod checks;
pub mod closed_loop;
pub mod plant;
pub mod scenarios;
