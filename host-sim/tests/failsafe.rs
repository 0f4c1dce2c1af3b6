//! The firmware's failsafe ladder in a closed loop (the in-process firmware behind the
//! serial and CAN links): every trigger with every action, and none produces motion
//! other than its action's.
//!
//! - Tracking lost: a tracker dropout of 2 s mid-helix (120 s to 122 s), a pose timeout
//!   of 50 ms (under the period, so the first frame the tracker misses is already stale:
//!   with 100 ms, the period at 120.1 s commands from a frame 0.1 s old, and the path
//!   error after the gap reaches 2e-3 mm). Retract (the default) ends in a retraction, Hold goes on to the end
//!   after the gap, EStop latches a Fault.
//! - Link silent: the host says nothing for 4 s mid-helix (the device's default link
//!   timeout of 1 s gives Hold, and 2 s later the action).
//! - RCM error limit: the `noisy-tracker` scenario with a limit of 1 µm, below its
//!   estimator's RCM error, so that it trips where insertion begins (70.3 s, seed 1).

use host_sim::closed_loop::sim::{RunReport, run_with};
use host_sim::scenarios::scenario::Scenario;
use protocol::FailsafeAction;
use rcm_host::session::{LinkKind, Supervision};

const LINKS: [LinkKind; 2] = [LinkKind::Serial, LinkKind::Can];

fn zero(t: &[u32; 6]) -> bool {
    t.iter().all(|b| *b & 0x7fff_ffff == 0)
}

/// The period index of a control step at `t_s` (Ts = 0.1 s).
fn k(t_s: f64) -> usize {
    (t_s / 0.1).round() as usize
}

fn dropout(action: FailsafeAction) -> Scenario {
    let paper = Scenario::paper();
    let failsafe = protocol::Failsafe { tracking_lost: action, ..protocol::Failsafe::DEFAULT };
    let supervision = Supervision { pose_timeout_us: 50_000, failsafe, ..paper.supervision };
    Scenario { tracking_gap: Some((120.0, 2.0)), supervision, ..paper }
}

/// The default: the device holds once the last frame is older than the pose timeout,
/// takes the tracking-lost action (Retract) 0.5 s later, reports it once, and retracts
/// when the poses are fresh again, the tip 5 mm out. Every twist from the first stale
/// pose to the retraction is zero. The RCM error during the retraction stays at the f32
/// floor of the precise method.
#[test]
fn a_two_second_dropout_during_insertion_retracts_by_default() {
    let s = dropout(protocol::Failsafe::DEFAULT.tracking_lost);
    let plain = run_with(&Scenario::paper(), LinkKind::Serial).unwrap();
    for link in LINKS {
        let r = run_with(&s, link).unwrap();
        assert!(r.fault.is_none(), "{link:?}: {:?}", r.fault);
        assert_eq!(r.failsafes.len(), 1, "{:?}", r.failsafes);
        assert!(r.failsafes[0].ends_with("TrackingLost -> Retract"), "{:?}", r.failsafes);
        let ret = r.retraction.as_ref().expect("retracted");
        assert!(ret.retracted && (ret.tip_outside_m - 0.005).abs() < 1e-6, "{ret:?}");
        assert!(ret.rcm_error_mm.max <= 1e-4, "{:?}", ret.rcm_error_mm);
        // Until 120 s the run is the plain one; from the first stale pose (by 120.1 s)
        // to the retraction's first step, nothing moves.
        assert!(r.twist_bits[..k(120.0)] == plain.twist_bits[..k(120.0)]);
        let held = &r.twist_bits[k(120.1)..k(122.0)];
        assert!(held.iter().all(zero), "held: {held:?}");
        assert!(!zero(&r.twist_bits[k(122.5)]), "retracting after the gap");
    }
}

/// Tracking lost with the action Hold: held through the gap, reported once, and the
/// insertion goes on when the poses are fresh again, to the end of the path, within the
/// uninterrupted run's bounds (RCM max and path RMS ≤ 1e-4 mm; measured 1.3e-5 and
/// 2.5e-5).
#[test]
fn a_dropout_with_the_hold_action_holds_then_goes_on() {
    let s = dropout(FailsafeAction::Hold);
    for link in LINKS {
        let r = run_with(&s, link).unwrap();
        assert!(r.fault.is_none() && r.reached_end, "{link:?}: {:?}", r.fault);
        assert_eq!(r.failsafes.len(), 1, "{:?}", r.failsafes);
        assert!(r.failsafes[0].ends_with("TrackingLost -> Hold"), "{:?}", r.failsafes);
        assert!(r.retraction.is_none());
        assert!(r.twist_bits[k(120.1)..k(122.0)].iter().all(zero));
        assert!(!zero(&r.twist_bits[k(122.5)]), "inserting after the gap");
        within_the_uninterrupted_bounds(&r);
    }
}

/// Tracking lost with the action EStop: a latched `Fault(TrackingLost)`, the run ends
/// there with the reason, and nothing moved from the first stale pose on.
#[test]
fn a_dropout_with_the_estop_action_latches_a_fault() {
    let s = dropout(FailsafeAction::EStop);
    for link in LINKS {
        let r = run_with(&s, link).unwrap();
        assert!(r.failsafes.len() == 1 && r.failsafes[0].ends_with("TrackingLost -> EStop"), "{:?}", r.failsafes);
        let fault = r.fault.as_deref().unwrap_or_default();
        assert!(fault.contains("Fault { code: TrackingLost }"), "{link:?}: {fault}");
        assert!(!r.reached_end && r.retraction.is_none());
        assert!(r.twist_bits.len() < k(121.0) && r.twist_bits[k(120.1)..].iter().all(zero), "{}", r.twist_bits.len());
    }
}

fn silence(action: FailsafeAction) -> Scenario {
    let paper = Scenario::paper();
    let failsafe = protocol::Failsafe { link_silent: action, ..protocol::Failsafe::DEFAULT };
    let supervision = Supervision { failsafe, ..paper.supervision };
    Scenario { link_silence: Some((120.0, 4.0)), supervision, ..paper }
}

/// A silent host for 4 s mid-helix, the defaults: Hold after the link timeout (1 s),
/// Retract 2 s later, each reported once; the device sends nothing but zero twists
/// meanwhile (the run would fail otherwise); when the host speaks again the device
/// retracts, the tip ends 5 mm out, the RCM error at the f32 floor (measured max
/// 1.2e-5 mm).
#[test]
fn a_silent_link_holds_then_retracts_by_default() {
    let s = silence(protocol::Failsafe::DEFAULT.link_silent);
    let plain = run_with(&Scenario::paper(), LinkKind::Serial).unwrap();
    for link in LINKS {
        let r = run_with(&s, link).unwrap();
        assert!(r.fault.is_none(), "{link:?}: {:?}", r.fault);
        assert_eq!(r.failsafes, ["121.00 s: LinkSilent -> Hold", "123.00 s: LinkSilent -> Retract"], "{link:?}");
        let ret = r.retraction.as_ref().expect("retracted");
        assert!(ret.retracted && (ret.tip_outside_m - 0.005).abs() < 1e-6, "{ret:?}");
        assert!(ret.rcm_error_mm.max <= 1e-4, "{:?}", ret.rcm_error_mm);
        // The same twists as the plain run up to the silence (its periods are not
        // recorded), and the first after it is already the retraction's.
        assert!(r.twist_bits[..k(120.0)] == plain.twist_bits[..k(120.0)]);
        assert!(!zero(&r.twist_bits[k(120.0)]) && (ret.requested_at_s - 124.0).abs() < 1e-3, "{ret:?}");
    }
}

/// A silent host with the action Hold: held, reported once, never escalated; when the
/// host speaks again the insertion goes on to the end within the uninterrupted run's
/// bounds.
#[test]
fn a_silent_link_with_the_hold_action_goes_on_after() {
    let s = silence(FailsafeAction::Hold);
    for link in LINKS {
        let r = run_with(&s, link).unwrap();
        assert!(r.fault.is_none() && r.reached_end, "{link:?}: {:?}", r.fault);
        assert_eq!(r.failsafes, ["121.00 s: LinkSilent -> Hold"], "{link:?}");
        assert!(r.retraction.is_none());
        within_the_uninterrupted_bounds(&r);
    }
}

/// A silent host with the action EStop: Hold at the link timeout, then the EStop and
/// a latched `Fault(LinkSilent)`, reported while the host is silent; the run ends with
/// it.
#[test]
fn a_silent_link_with_the_estop_action_latches_a_fault() {
    let s = silence(FailsafeAction::EStop);
    for link in LINKS {
        let r = run_with(&s, link).unwrap();
        assert_eq!(r.failsafes, ["121.00 s: LinkSilent -> Hold", "123.00 s: LinkSilent -> EStop"], "{link:?}");
        let fault = r.fault.as_deref().unwrap_or_default();
        assert!(fault.contains("Fault { code: LinkSilent }"), "{link:?}: {fault}");
        assert!(!r.reached_end && r.retraction.is_none());
    }
}

/// The noisy tracker with a 1 µm RCM limit, and the RCM action.
fn rcm_limit(action: FailsafeAction) -> Scenario {
    let noisy = Scenario::built_in("noisy-tracker").unwrap();
    let failsafe = protocol::Failsafe { rcm_error_limit: action, ..protocol::Failsafe::DEFAULT };
    let supervision = Supervision { rcm_fault_limit_m: 1e-6, failsafe, ..noisy.supervision };
    Scenario { supervision, ..noisy }
}

fn tripped_at(r: &RunReport) -> usize {
    let t: f64 = r.failsafes[0].split(" s:").next().unwrap().parse().unwrap();
    k(t)
}

/// The default Hold: the pose that tripped it is answered with a zero twist and the
/// run ends there with the reason, nothing recorded after it (the device moves only on
/// an axial `Retract` now).
#[test]
fn the_rcm_error_limit_holds_by_default() {
    for link in LINKS {
        let r = run_with(&rcm_limit(protocol::Failsafe::DEFAULT.rcm_error_limit), link).unwrap();
        assert!(r.failsafes.len() == 1 && r.failsafes[0].ends_with("RcmErrorLimit -> Hold"), "{:?}", r.failsafes);
        assert!(r.fault.as_deref().unwrap_or_default().contains("only a Retract along the tool axis"), "{:?}", r.fault);
        assert_eq!(r.twist_bits.len(), tripped_at(&r));
    }
}

/// Retract: the device withdraws at once, along the tool axis only (no rotation, no
/// lateral velocity in the end-effector frame, whose y axis is the tool's), until the
/// tip is out by the clearance.
#[test]
fn the_rcm_error_limit_with_the_retract_action_withdraws_along_the_axis() {
    for link in LINKS {
        let r = run_with(&rcm_limit(FailsafeAction::Retract), link).unwrap();
        assert!(r.failsafes.len() == 1 && r.failsafes[0].ends_with("RcmErrorLimit -> Retract"), "{:?}", r.failsafes);
        assert!(r.fault.is_none(), "{:?}", r.fault);
        let ret = r.retraction.as_ref().expect("retracted");
        assert!(ret.retracted && ret.tip_outside_m >= 0.005 - 1e-4, "{ret:?}");
        let at = tripped_at(&r);
        assert!(zero(&r.twist_bits[at]));
        for t in &r.twist_bits[at + 1..] {
            let [vx, vy, vz, wx, wy, wz] = t.map(f32::from_bits);
            assert!(vx == 0.0 && vz == 0.0 && [wx, wy, wz] == [0.0; 3] && vy <= 0.0, "{t:?}");
        }
    }
}

/// EStop: a latched `Fault(RcmErrorLimit)`, the run ends there (nothing recorded after
/// the pose that tripped it).
#[test]
fn the_rcm_error_limit_with_the_estop_action_latches_a_fault() {
    for link in LINKS {
        let r = run_with(&rcm_limit(FailsafeAction::EStop), link).unwrap();
        assert!(r.failsafes.len() == 1 && r.failsafes[0].ends_with("RcmErrorLimit -> EStop"), "{:?}", r.failsafes);
        assert!(r.fault.as_deref().unwrap_or_default().contains("Fault { code: RcmErrorLimit }"), "{:?}", r.fault);
        assert_eq!(r.twist_bits.len(), tripped_at(&r));
    }
}

/// The bounds of the uninterrupted paper run (`tests/closed_loop.rs`): an interruption
/// that ends with the insertion going on costs no accuracy.
fn within_the_uninterrupted_bounds(r: &host_sim::closed_loop::sim::RunReport) {
    assert!(r.rcm_error_mm.max <= 1e-4 && r.path_error_mm.rms <= 1e-4, "{:?} {:?}", r.rcm_error_mm, r.path_error_mm);
}
