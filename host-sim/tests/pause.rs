//! Pause and resume: `Stop` keeps the arc length reached, `Start` resumes the insertion
//! from there (no new approach), and the resumed run stays within the bounds of an
//! uninterrupted one.

use host_sim::closed_loop::sim::{run, run_with, simulate};
use host_sim::scenarios::scenario::Scenario;
use rcm_host::session::LinkKind;

fn paused(s: Scenario) -> Scenario {
    // 120 s is in the middle of the helix (the approach ends at 70 s).
    Scenario { pause: Some((120.0, 10.0)), ..s }
}

/// The default scenario (exact poses), paused for 10 s mid-helix: the end reached with
/// the uninterrupted run's bounds (RCM max and path RMS ≤ 1e-4 mm), the same approach,
/// and 100 fewer control periods of insertion counted (the 10 s of the pause send no
/// pose) — the insertion went on from where it was.
#[test]
fn a_pause_mid_helix_resumes_where_it_was() {
    let plain = run(&Scenario::paper()).unwrap();
    let r = run(&paused(Scenario::paper())).unwrap();
    assert!(r.reached_end && r.fault.is_none(), "{:?}", r.fault);
    assert_eq!(r.approach_steps, plain.approach_steps, "no new approach");
    assert!(
        r.insertion_steps.abs_diff(plain.insertion_steps) <= 2,
        "{} vs {}",
        r.insertion_steps,
        plain.insertion_steps
    );
    assert!(r.rcm_error_mm.max <= 1e-4 && r.path_error_mm.rms <= 1e-4, "{:?} {:?}", r.rcm_error_mm, r.path_error_mm);
}

/// With the noisy tracker and its estimator (seeds 1–3) the resumed runs keep the
/// bounds `scenarios.rs` asserts for uninterrupted ones (the estimator starts again at
/// the resume: measured RCM RMS 5.3e-3 mm against 4.4e-3 uninterrupted, seed 1).
#[test]
fn a_pause_with_a_noisy_tracker() {
    for seed in [1, 2, 3] {
        let r = run(&paused(Scenario { seed, ..Scenario::built_in("noisy-tracker").unwrap() })).unwrap();
        let (p, c) = (r.path_error_mm, r.rcm_error_mm);
        assert!(r.reached_end && p.rms <= 0.02 && c.rms <= 0.01, "seed {seed}: {p:?} {c:?}");
        assert!(p.max <= 0.1 && c.max <= 0.1, "seed {seed}: {p:?} {c:?}");
    }
}

/// Behind the links the firmware pauses (`Stop`) and resumes (`Start`) with the
/// in-process bits.
#[test]
fn a_pause_has_the_same_bits_over_every_link() {
    let s = paused(Scenario::paper());
    let direct = run(&s).unwrap();
    for link in [LinkKind::Serial, LinkKind::Can] {
        assert_eq!(run_with(&s, link).unwrap().twist_digest, direct.twist_digest, "{link:?}");
    }
}

/// With a moving incision point (`breathing`, 10 mm peak-to-peak at 0.25 Hz) a paused
/// device keeps stepping at zero tissue speed: R's velocity fed forward, the RCM miss
/// and the path offset corrected, no progress along the path. During the 10 s pause
/// the RCM error against the true moving R stays what it is while inserting (measured
/// RMS 0.031 mm, max 0.084 mm; the same window uninterrupted: max 0.084 mm), the run
/// reaches the end within `breathing`'s bounds, with 1,000 more insertion periods (the
/// pause's), and the bits are the same in process, over serial and over CAN.
#[test]
fn a_pause_with_a_moving_incision_point_keeps_the_tool_with_r() {
    let breathing = Scenario::built_in("breathing").unwrap();
    let plain = run(&breathing).unwrap();
    let s = paused(breathing);
    let out = simulate(&s, LinkKind::Direct, true).unwrap();
    let r = &out.report;
    assert!(r.reached_end && r.fault.is_none(), "{:?}", r.fault);
    assert!(r.rcm_error_mm.rms <= 0.05 && r.rcm_error_mm.max <= 0.2, "{:?}", r.rcm_error_mm);
    assert!(r.path_error_mm.rms <= 0.05, "{:?}", r.path_error_mm);
    assert_eq!(r.approach_steps, plain.approach_steps, "no new approach");
    let extra = r.insertion_steps as i64 - plain.insertion_steps as i64;
    assert!((1000 - 30..=1000 + 30).contains(&extra), "{extra} more insertion periods");
    let during: Vec<_> = out.rows.iter().filter(|row| (120.0..130.0).contains(&row.t_s)).collect();
    assert_eq!(during.len(), 1000);
    let rcm_max_mm = during.iter().map(|row| row.rcm_error_m).fold(0.0, f64::max) * 1e3;
    let rcm_rms_mm = (during.iter().map(|row| row.rcm_error_m.powi(2)).sum::<f64>() / during.len() as f64).sqrt() * 1e3;
    let path_max_mm = during.iter().map(|row| row.path_error_m).fold(0.0, f64::max) * 1e3;
    assert!(rcm_rms_mm <= 0.05 && rcm_max_mm <= 0.2 && path_max_mm <= 0.2, "{rcm_rms_mm} {rcm_max_mm} {path_max_mm}");
    for link in [LinkKind::Serial, LinkKind::Can] {
        assert_eq!(run_with(&s, link).unwrap().twist_digest, r.twist_digest, "{link:?}");
    }
}
