//! Retraction: back along the path to R, then along the tool axis to the clearance,
//! keeping the RCM; the same bits in process and behind the links.

use controller_core::Method;
use host_sim::closed_loop::sim::{RunReport, run, run_with};
use host_sim::scenarios::scenario::Scenario;
use rcm_host::session::LinkKind;

fn retracting_at(s: Scenario, at_s: f64) -> Scenario {
    Scenario { retract_at_s: Some(at_s), ..s }
}

/// Retracted, the tip outside R by the clearance within `within_m`, and the RCM error
/// during the retraction at most `rcm_max_mm`.
fn check_retracted(r: &RunReport, clearance_m: f64, within_m: f64, rcm_max_mm: f64) {
    let ret = r.retraction.as_ref().expect("a retraction report");
    assert!(r.fault.is_none() && ret.retracted, "{r:?}");
    assert!((ret.tip_outside_m - clearance_m).abs() < within_m, "tip outside by {} m", ret.tip_outside_m);
    assert!(ret.rcm_error_mm.max <= rcm_max_mm, "{:?}", ret.rcm_error_mm);
}

/// The figure: `host-sim run --retract-at-s 120` (mid-helix) with exact poses:
/// the tip ends outside R by the clearance, RCM max ≤ 1e-4 mm during the retraction
/// (measured 1.3e-5 mm, precise). The paper's method retracts the same way, from the
/// RCM error its insertion left (its insertion max, 2.6e-3 mm; measured 1.04e-3 at the
/// first retraction period, then the precise increments' floor).
#[test]
fn retraction_mid_path_keeps_the_rcm_and_ends_outside() {
    for method in [Method::Precise, Method::Paper] {
        let s = retracting_at(Scenario::paper().with(Some(method), None, None), 120.0);
        let r = run(&s).unwrap();
        let bound = if method == Method::Precise { 1e-4 } else { r.rcm_error_mm.max };
        check_retracted(&r, f64::from(s.config.retract_clearance_m), 1e-6, bound);
        assert!(!r.reached_end, "{method:?}: retracted before the end");
        // 50 mm back at 2 mm/s, then 5 mm along the axis: about 27.5 s.
        let steps = r.retraction.as_ref().unwrap().steps;
        assert!((260..=300).contains(&steps), "{method:?}: {steps} periods");
    }
}

/// After the end of the path the retraction is what comes next; at 1 kHz too.
#[test]
fn retraction_after_the_end_and_at_1_khz() {
    let s = retracting_at(Scenario::paper(), 999.0);
    let r = run(&s).unwrap();
    assert!(r.reached_end);
    check_retracted(&r, 0.005, 1e-6, 1e-4);
    let fast = retracting_at(Scenario::paper().with(None, Some(0.001), None), 120.0);
    check_retracted(&run(&fast).unwrap(), 0.005, 1e-6, 1e-4);
}

/// With the moving incision point and the noisy tracker the retraction stays within
/// `breathing`'s bounds, and ends at the clearance to within the tracker's error of R
/// (measured 0.014 mm short).
#[test]
fn retraction_with_a_moving_incision_point() {
    let s = retracting_at(Scenario::built_in("breathing").unwrap(), 120.0);
    let r = run(&s).unwrap();
    check_retracted(&r, 0.005, 5e-5, 0.2);
    assert!(r.retraction.as_ref().unwrap().rcm_error_mm.rms <= 0.05, "{:?}", r.retraction);
}

/// The firmware behind serial and CAN retracts with the in-process bits.
#[test]
fn retraction_has_the_same_bits_over_every_link() {
    for s in [retracting_at(Scenario::paper(), 120.0), retracting_at(Scenario::built_in("breathing").unwrap(), 100.0)] {
        let direct = run(&s).unwrap();
        for link in [LinkKind::Serial, LinkKind::Can] {
            let r = run_with(&s, link).unwrap();
            assert_eq!(r.twist_digest, direct.twist_digest, "{} over {link:?}", s.name);
            assert_eq!(r.retraction, direct.retraction, "{} over {link:?}", s.name);
        }
    }
}
