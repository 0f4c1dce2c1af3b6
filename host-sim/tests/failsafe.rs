//! The firmware's failsafe ladder in a closed loop (the in-process firmware behind the
//! serial link): a tracker dropout of 2 s during insertion ends in a retraction by
//! default, with no motion but the action's.

use host_sim::scenario::Scenario;
use host_sim::session::LinkKind;
use host_sim::sim::run_with;

/// The default scenario (exact poses) with the tracker blind from 120 s to 122 s (mid
/// helix), a pose timeout of 100 ms. The device holds once the last frame is older than
/// the pose timeout,
/// takes the tracking-lost action (Retract) 0.5 s later, reports it once, and retracts
/// when the poses are fresh again, the tip 5 mm out. Every twist from the first stale
/// pose to the retraction is zero. The RCM error during the retraction stays at the f32
/// floor of the precise method (measured max 1.2e-4 mm: the periods before the frame
/// went stale commanded from a frame up to 100 ms old, which moved the axis ~1e-7 m,
/// about the rounding floor the re-aim leaves alone).
#[test]
fn a_two_second_dropout_during_insertion_retracts_by_default() {
    let paper = Scenario::paper();
    let supervision = host_sim::session::Supervision { pose_timeout_us: 100_000, ..paper.supervision };
    let s = Scenario { tracking_gap: Some((120.0, 2.0)), supervision, ..paper };
    let plain = run_with(&Scenario::paper(), LinkKind::Serial).unwrap();
    for link in [LinkKind::Serial, LinkKind::Can] {
        let r = run_with(&s, link).unwrap();
        assert!(r.fault.is_none(), "{link:?}: {:?}", r.fault);
        assert_eq!(r.failsafes.len(), 1, "{:?}", r.failsafes);
        assert!(r.failsafes[0].ends_with("TrackingLost -> Retract"), "{:?}", r.failsafes);
        let ret = r.retraction.as_ref().expect("retracted");
        assert!(ret.retracted && (ret.tip_outside_m - 0.005).abs() < 1e-6, "{ret:?}");
        assert!(ret.rcm_error_mm.max <= 2e-4, "{:?}", ret.rcm_error_mm);
        // Until 120 s the run is the plain one; from the first stale pose (120.2 s: its
        // frame 0.2 s old) to the retraction's first step, nothing moves.
        let k = |t_s: f64| (t_s / 0.1).round() as usize;
        assert_eq!(r.twist_bits[..k(120.0)], plain.twist_bits[..k(120.0)]);
        let held = &r.twist_bits[k(120.2)..k(122.0)];
        assert!(held.iter().all(|t| t.iter().all(|b| *b & 0x7fff_ffff == 0)), "held: {held:?}");
        assert!(r.twist_bits[k(122.5)].iter().any(|b| *b != 0), "retracting after the gap");
    }
}
