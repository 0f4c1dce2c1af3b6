//! Helpers shared by the integration tests.

use controller_core::Method;
use host_sim::scenario::Scenario;
use host_sim::sim::{RunReport, run};

/// Runs the paper scenario with the given method, period (s) and tissue speed (m/s).
///
/// # Panics
/// If the scenario is refused: these are tests.
#[must_use]
pub fn paper_run(method: Method, ts: f32, v: f32) -> RunReport {
    let s = Scenario::paper().with(Some(method), Some(ts), Some(v));
    match run(&s) {
        Ok(r) => r,
        Err(e) => panic!("scenario refused: {e}"),
    }
}
