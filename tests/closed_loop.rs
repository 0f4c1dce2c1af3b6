//! The closed loop on the paper's scenario: the accuracy claims of the README.

use controller_core::Method;
use host_sim::report::{GRID_PERIODS_S, GRID_SPEEDS_M_S, PAPER_PATH_STD_MM, PAPER_RCM_STD_MM};
use integration_tests::paper_run;

/// `--method paper`: the approach converges, insertion reaches the end of the path, and
/// the RCM and path standard deviations are below the paper's reported values.
#[test]
fn paper_method_beats_the_reported_values() {
    let r = paper_run(Method::Paper, 0.1, 0.001);
    assert_eq!(r.fault, None);
    // Converged: the phase switch happens only once ‖TR‖ < 1e-4 m; ~70 s at λγ = 0.09/s.
    assert!(r.approach_steps > 600 && r.approach_steps < 800, "{}", r.approach_steps);
    assert!(r.reached_end, "insertion reaches the end of the path");
    assert!(r.insertion_samples > 1000, "{}", r.insertion_samples);
    assert!(r.rcm_error_mm.std < PAPER_RCM_STD_MM, "{:?}", r.rcm_error_mm);
    assert!(r.path_error_mm.std < PAPER_PATH_STD_MM, "{:?}", r.path_error_mm);
    // And well below (measured: 7.2e-4 and 8.0e-4 mm); this guards against regressions.
    assert!(r.rcm_error_mm.std < 1.5e-3 && r.path_error_mm.std < 1.6e-3, "{r:?}");
}

/// The precise method (default) on the default scenario: RCM error max ≤ 1e-4 mm and
/// path error RMS ≤ 1e-4 mm, in f32, at Ts = 0.1 s and 1 mm/s.
#[test]
fn precise_method_default_scenario() {
    let r = paper_run(Method::Precise, 0.1, 0.001);
    assert_eq!(r.fault, None);
    assert!(r.reached_end);
    assert!(r.rcm_error_mm.max <= 1e-4, "{:?}", r.rcm_error_mm);
    assert!(r.path_error_mm.rms <= 1e-4, "{:?}", r.path_error_mm);
    // The continuous curve adds the chord error of the 0.5 mm sampling, Δs²/(8ρ) with
    // ρ = (r² + c²)/r the helix's radius of curvature, and nothing else.
    let rho_mm = (25.0 + (2.0 / std::f64::consts::TAU).powi(2)) / 5.0;
    let chord_mm = 0.25 / (8.0 * rho_mm);
    assert!(r.path_error_true_mm.max <= chord_mm + r.path_error_mm.max, "{:?}", r.path_error_true_mm);
    assert!(r.path_error_true_mm.max > 0.9 * chord_mm, "{:?}", r.path_error_true_mm);
}

/// The same bounds hold for every period and tissue speed of the README grid.
#[test]
fn precise_method_whole_grid() {
    for ts in GRID_PERIODS_S {
        for v in GRID_SPEEDS_M_S {
            let r = paper_run(Method::Precise, ts, v);
            assert!(r.reached_end && r.fault.is_none(), "Ts {ts} v {v}: {r:?}");
            assert!(r.rcm_error_mm.max <= 1e-4, "Ts {ts} v {v}: {:?}", r.rcm_error_mm);
            assert!(r.path_error_mm.rms <= 1e-4, "Ts {ts} v {v}: {:?}", r.path_error_mm);
        }
    }
}

/// The paper's method reaches the end everywhere on the grid, and its error shrinks
/// with the period (what holding a velocity for a period costs).
#[test]
fn paper_method_whole_grid() {
    for v in GRID_SPEEDS_M_S {
        let mut previous = f64::INFINITY;
        for ts in GRID_PERIODS_S {
            let r = paper_run(Method::Paper, ts, v);
            assert!(r.reached_end && r.fault.is_none(), "Ts {ts} v {v}: {r:?}");
            assert!(r.rcm_error_mm.max < previous, "Ts {ts} v {v}: {:?}", r.rcm_error_mm);
            previous = r.rcm_error_mm.max;
        }
    }
}

/// Same inputs, same bits; a different method, different twists.
#[test]
fn deterministic_digest() {
    let a = paper_run(Method::Precise, 0.1, 0.001);
    let b = paper_run(Method::Precise, 0.1, 0.001);
    let c = paper_run(Method::Paper, 0.1, 0.001);
    assert_eq!(a.twist_digest, b.twist_digest);
    assert_eq!(a.twist_digest.len(), 16);
    assert_ne!(a.twist_digest, c.twist_digest);
}
