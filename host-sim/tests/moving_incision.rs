//! A moving incision point (`breathing`): the controller filters and predicts R and
//! feeds its velocity forward; metrics are against the true moving R and the path in
//! the frame that translates with it.

use host_sim::closed_loop::sim::{run, run_with};
use host_sim::scenarios::scenario::Scenario;
use rcm_host::session::LinkKind;

fn breathing() -> Scenario {
    Scenario::built_in("breathing").unwrap()
}

/// The bounds: RCM RMS ≤ 0.05 mm and max ≤ 0.2 mm against the true R, path RMS
/// ≤ 0.05 mm in the moving frame, the end reached. Measured (seed 1): 0.030, 0.115 and
/// 0.038 mm.
#[test]
fn breathing_keeps_the_rcm_on_the_moving_incision_point() {
    for seed in [1, 2, 3] {
        let r = run(&Scenario { seed, ..breathing() }).unwrap();
        assert!(r.reached_end, "seed {seed}: {r:?}");
        assert!(r.rcm_error_mm.rms <= 0.05 && r.rcm_error_mm.max <= 0.2, "seed {seed}: {:?}", r.rcm_error_mm);
        assert!(r.path_error_mm.rms <= 0.05, "seed {seed}: {:?}", r.path_error_mm);
    }
}

/// The same scenario with the controller that takes the newest observation of R as it
/// is and does not feed its velocity forward: R is missed by its motion during the
/// observation's age (measured: RCM RMS 0.138 mm, path RMS 0.617 mm, the end not reached
/// in 600 s).
#[test]
fn without_prediction_and_feed_forward_the_rcm_follows_r_late() {
    let mut s = breathing();
    if let Some(i) = &mut s.config.incision {
        i.predict = false;
    }
    let r = run(&s).unwrap();
    assert!(r.rcm_error_mm.rms > 0.1, "{:?}", r.rcm_error_mm);
    assert!(r.path_error_mm.rms > 0.2, "{:?}", r.path_error_mm);
}

/// With R still, the moving-R machinery changes nothing: a scenario with R observed
/// but not moving gives the noisy-tracker errors (not the same bits: R is now filtered
/// from noisy observations instead of known).
#[test]
fn an_observed_still_incision_point_costs_little() {
    let mut s = breathing();
    if let Some(m) = &mut s.incision_motion {
        m.amplitude_m = [0.0; 3];
    }
    let r = run(&s).unwrap();
    assert!(r.reached_end && r.rcm_error_mm.rms <= 0.035, "{:?}", r.rcm_error_mm);
}

/// The firmware behind the serial and CAN links computes the in-process bits (the R
/// observation goes in each `Pose`).
#[test]
fn breathing_has_the_same_bits_over_every_link() {
    let direct = run(&breathing()).unwrap();
    for link in [LinkKind::Serial, LinkKind::Can] {
        let r = run_with(&breathing(), link).unwrap();
        assert_eq!(r.twist_digest, direct.twist_digest, "{link:?}");
        assert_eq!(r.rcm_error_mm, direct.rcm_error_mm, "{link:?}");
    }
}
