//! The closed loop on the paper's scenario: the accuracy claims of the README.

use controller_core::Method;
use host_sim::analysis::report::{GRID_PERIODS_S, GRID_SPEEDS_M_S, PAPER_PATH_STD_MM, PAPER_RCM_STD_MM};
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
/// path error RMS ≤ 1e-4 mm, in f32, at Ts = 0.1 s and 1 mm/s. It follows the smooth
/// curve through the points, so the error to the continuous line and helix is as small
/// (it was the chord error of the 0.5 mm sampling, 4.2e-3 mm RMS, on the polyline).
#[test]
fn precise_method_default_scenario() {
    let r = paper_run(Method::Precise, 0.1, 0.001);
    assert_eq!(r.fault, None);
    assert!(r.reached_end);
    assert!(r.rcm_error_mm.max <= 1e-4, "{:?}", r.rcm_error_mm);
    assert!(r.path_error_mm.rms <= 1e-4, "{:?}", r.path_error_mm);
    assert!(r.path_error_true_mm.rms <= 1e-4, "{:?}", r.path_error_true_mm);
}

/// With `path_shape = polyline` the precise method follows the chords, and the
/// continuous curve adds their error Δs²/(8ρ) (ρ = (r² + c²)/r the helix's radius of
/// curvature) and nothing else.
#[test]
fn precise_method_on_the_polyline_has_the_chord_error() {
    let mut s = host_sim::scenarios::scenario::Scenario::paper();
    s.config.path_shape = controller_core::PathShape::Polyline;
    let r = host_sim::closed_loop::sim::run(&s).unwrap();
    assert!(r.reached_end && r.fault.is_none());
    assert!(r.path_error_mm.rms <= 1e-4, "{:?}", r.path_error_mm);
    let rho_mm = (25.0 + (2.0 / std::f64::consts::TAU).powi(2)) / 5.0;
    let chord_mm = 0.25 / (8.0 * rho_mm);
    assert!(r.path_error_true_mm.max <= chord_mm + r.path_error_mm.max, "{:?}", r.path_error_true_mm);
    assert!(r.path_error_true_mm.max > 0.9 * chord_mm, "{:?}", r.path_error_true_mm);
}

/// The largest change of the commanded twist between consecutive insertion periods
/// away from the path's one corner (the paper's line meets the helix at 86°, so there
/// the tip's velocity must turn), m/s and rad/s, and the same at the corner (rad/s).
fn twist_change_away_from_the_corner(ts: f32, v: f32) -> (f64, f64, f64) {
    let s = host_sim::scenarios::scenario::Scenario::paper().with(Some(Method::Precise), Some(ts), Some(v));
    let out = host_sim::closed_loop::sim::simulate(&s, rcm_host::session::LinkKind::Direct, true).unwrap();
    let r = &out.report;
    assert!(r.reached_end && r.fault.is_none());
    assert!(
        r.rcm_error_mm.max <= 1e-4 && r.path_error_mm.rms <= 1e-4 && r.path_error_true_mm.rms <= 1e-4,
        "Ts {ts} v {v}: {r:?}"
    );
    let (mut linear, mut angular, mut at_corner) = (0.0_f64, 0.0_f64, 0.0_f64);
    let mut previous: Option<[f64; 6]> = None;
    for row in &out.rows {
        if row.phase != "insertion" {
            previous = None;
            continue;
        }
        if let Some(p) = previous {
            let d = |i: std::ops::Range<usize>| i.map(|j| (row.twist_ee[j] - p[j]).powi(2)).sum::<f64>().sqrt();
            let (dv, dw) = (d(0..3), d(3..6));
            if (row.tip_to_incision_m - 0.015).abs() < 1e-3 {
                at_corner = at_corner.max(dw);
            } else {
                linear = linear.max(dv);
                angular = angular.max(dw);
            }
        }
        previous = Some(row.twist_ee);
    }
    // The report's maximum is the corner's.
    assert!((r.twist_change_max.angular_rad_s - at_corner.max(angular)).abs() < 1e-9);
    (linear, angular, at_corner)
}

/// Smooth commands at 1 and 10 ms: away from the corner the twist changes by at most
/// 1e-3 rad/s and 1e-4 m/s from one period to the next, with the accuracy kept. Before,
/// the precise method re-aimed the f32 rounding of every pose and ω jumped by up to
/// 0.48 rad/s between periods at Ts = 1 ms.
#[test]
fn precise_commands_are_smooth_at_1_khz() {
    for ts in [0.001, 0.01] {
        let (linear, angular, _) = twist_change_away_from_the_corner(ts, 0.001);
        assert!(angular <= 1e-3 && linear <= 1e-4, "Ts {ts}: angular {angular} rad/s, linear {linear} m/s");
    }
}

/// Where the per-period change is larger (Ts = 0.1 s, or 10 mm/s), it is the twist's own
/// rate of change on the helix times Ts, not chatter: per second it is what it is at
/// 1 ms (1.25e-2 rad/s² at 1 mm/s, and ×100 at ×10 the speed, as v²).
#[test]
fn larger_changes_are_the_helix_not_chatter() {
    let (_, fine, _) = twist_change_away_from_the_corner(0.001, 0.001);
    let (_, coarse, _) = twist_change_away_from_the_corner(0.1, 0.001);
    let (fine_rate, coarse_rate) = (fine / 0.001, coarse / 0.1);
    assert!((coarse_rate / fine_rate - 1.0).abs() < 0.1, "{coarse_rate} vs {fine_rate} rad/s²");
    let (_, fast, _) = twist_change_away_from_the_corner(0.001, 0.01);
    let ratio = (fast / 0.001) / fine_rate;
    assert!(ratio > 80.0 && ratio < 120.0, "×{ratio} at ×10 the speed");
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
