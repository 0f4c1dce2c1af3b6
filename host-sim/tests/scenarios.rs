//! The built-in scenarios, run to the end; the noisy tracker's accuracy bounds; seeds.

use host_sim::closed_loop::sim::{run, run_with};
use host_sim::scenarios::scenario::{BUILT_IN, Scenario};
use rcm_host::session::LinkKind;

#[test]
fn every_built_in_scenario_runs_to_the_end() {
    for name in BUILT_IN {
        let s = Scenario::built_in(name).unwrap();
        let r = run(&s).unwrap();
        assert!(r.reached_end && r.fault.is_none(), "{name}: {r:?}");
        assert!(r.insertion_samples > 50, "{name}");
    }
}

/// An optical tracker of the Polaris class (0.045 mm RMS position noise, 0.15 mrad RMS
/// orientation noise, 15 ms latency, 60 Hz, dropouts and outliers) and the default
/// (precise) method with the pose estimator: measured against the true pose.
#[test]
fn noisy_tracker_meets_its_bounds() {
    let s = Scenario::built_in("noisy-tracker").unwrap();
    assert_eq!(s.config.method, controller_core::Method::Precise, "the default method");
    for seed in [1, 2, 3] {
        let r = run(&Scenario { seed, ..s.clone() }).unwrap();
        assert!(r.reached_end && r.fault.is_none(), "seed {seed}: {r:?}");
        assert!(r.path_error_mm.rms <= 0.02, "seed {seed}: path RMS {}", r.path_error_mm.rms);
        assert!(r.rcm_error_mm.rms <= 0.01, "seed {seed}: RCM RMS {}", r.rcm_error_mm.rms);
        assert!(r.path_error_mm.max <= 0.1 && r.rcm_error_mm.max <= 0.1, "seed {seed}: {r:?}");
        // The tracker really was that noisy, and did drop and garble samples.
        let m = r.measured_vs_true_position_mm.rms;
        assert!(m > 0.04, "measured vs true {m} mm");
        assert!(r.tracker_samples_lost > 0 && r.tracker_outliers > 0, "{r:?}");
    }
}

/// Without the estimator the same tracker's noise goes straight into the pivot: the
/// estimator is what makes the bounds hold.
#[test]
fn without_the_estimator_the_noise_passes_through() {
    let mut s = Scenario::built_in("noisy-tracker").unwrap();
    s.config.estimator = None;
    let r = run(&s).unwrap();
    assert!(r.rcm_error_mm.rms > 0.02, "{}", r.rcm_error_mm.rms);
}

#[test]
fn the_seed_decides_the_noise() {
    let s = Scenario::built_in("noisy-tracker").unwrap();
    let a = run(&s).unwrap().twist_digest;
    assert_eq!(run(&s).unwrap().twist_digest, a, "same seed, same bits");
    assert_ne!(run(&Scenario { seed: s.seed + 1, ..s.clone() }).unwrap().twist_digest, a);
}

/// The firmware behind a virtual link computes the same bits from the same noisy
/// measurements (the estimator runs on the device, the age travels in `Pose`).
#[test]
fn noisy_tracker_over_serial_gives_the_direct_bits() {
    let s = Scenario::built_in("noisy-tracker").unwrap();
    let direct = run(&s).unwrap();
    let serial = run_with(&s, LinkKind::Serial).unwrap();
    assert_eq!(serial.twist_digest, direct.twist_digest);
    assert_eq!(serial.rcm_error_mm, direct.rcm_error_mm);
}

/// A robot with latency, lag and limits still follows the path, less precisely.
#[test]
fn a_real_robot_costs_accuracy_but_not_the_path() {
    let mut s = Scenario::paper();
    s.robot = host_sim::plant::robot::RobotModel {
        command_latency_s: 0.01,
        lag_time_constant_s: 0.02,
        max_linear_speed_m_s: Some(0.05),
        max_angular_speed_rad_s: Some(0.5),
        max_linear_accel_m_s2: Some(0.5),
        max_angular_accel_rad_s2: Some(5.0),
    };
    let ideal = run(&Scenario::paper()).unwrap();
    let r = run(&s).unwrap();
    assert!(r.reached_end && r.fault.is_none(), "{r:?}");
    assert!(
        r.path_error_mm.rms > 10.0 * ideal.path_error_mm.rms,
        "{} vs {}",
        r.path_error_mm.rms,
        ideal.path_error_mm.rms
    );
    assert!(r.path_error_mm.rms < 0.1 && r.rcm_error_mm.rms < 0.1, "{r:?}");
}

/// 10 % loss, 10 % corruption and 5 % duplication in each direction, on every message
/// (the handshake, the upload, `Start` and every pose and reply): the damaged frames are
/// dropped by the receiver's CRC (or never arrive), the host re-sends, the device answers
/// a repeat as it answered the first, and the controller commands the very same twists,
/// for both methods, on serial and CAN. With too few retries the run stops with a clear
/// error, and every twist commanded until then was the fault-free one.
#[test]
fn faults_in_both_directions_are_recovered_without_a_changed_bit() {
    use host_sim::closed_loop::sim::SimError;
    use rcm_host::faults::{DirectionFaults, LinkFaults};
    use rcm_host::session::SessionError;
    let each = DirectionFaults { loss_probability: 0.1, corrupt_probability: 0.1, duplicate_probability: 0.05 };
    for method in [controller_core::Method::Precise, controller_core::Method::Paper] {
        let paper = Scenario::paper().with(Some(method), None, None);
        for link in [LinkKind::Serial, LinkKind::Can] {
            let clean = run_with(&paper, link).unwrap();
            let s = Scenario { link_faults: LinkFaults::symmetric(each, 20), ..paper.clone() };
            let r = run_with(&s, link).unwrap();
            assert!(r.reached_end && r.fault.is_none(), "{method:?} {link:?}: {:?}", r.fault);
            let (h, d) = (r.link_faults.host_to_device, r.link_faults.device_to_host);
            assert!(h.lost > 200 && d.lost > 200 && h.duplicated > 50 && d.duplicated > 50, "{:?}", r.link_faults);
            if link == LinkKind::Serial {
                assert!(h.damaged > 200 && d.damaged > 200, "{:?}", r.link_faults);
            }
            assert_eq!((h.escaped, d.escaped), (0, 0), "a damaged frame was accepted");
            assert_eq!(r.twist_digest, clean.twist_digest, "{method:?} {link:?}");
            // Two retries are not enough at these rates: the session cannot open, or the
            // run stops at a pose, with the reason; before it, not one twist differs.
            let few = Scenario { link_faults: LinkFaults::symmetric(each, 2), ..paper.clone() };
            match run_with(&few, link) {
                Err(SimError::Open { error: SessionError::RetriesExhausted { attempts: 3, .. }, .. }) => {}
                Ok(r) => {
                    let fault = r.fault.as_deref().unwrap_or_default();
                    assert!(fault.contains("after sending it 3 times"), "{fault}");
                    assert!(!r.reached_end);
                    assert_eq!(r.twist_bits[..], clean.twist_bits[..r.twist_bits.len()]);
                }
                Err(e) => panic!("{e}"),
            }
        }
    }
}

/// A tracker that loses sight for longer than the estimator may predict stops the run
/// with `TrackingLost`: dead reckoning is never trusted for long.
#[test]
fn a_long_dropout_stops_the_run() {
    let mut s = Scenario::built_in("noisy-tracker").unwrap();
    s.tracker.dropout_probability = 0.01;
    s.tracker.dropout_max_samples = 600; // up to 10 s at 60 Hz
    let r = run(&s).unwrap();
    let fault = r.fault.unwrap_or_default();
    assert!(fault.contains("no tracker measurement accepted"), "{fault}");
    assert!(!r.reached_end);
}

/// With exact poses the estimator costs almost nothing: an innovation within the
/// pose's rounding re-anchors the estimate to the measurement. Before, each
/// prediction's f32 rounding accumulated for ~1/gain periods (RCM RMS 7e-4 mm).
#[test]
fn with_exact_poses_the_estimator_costs_almost_nothing() {
    let mut s = Scenario::paper();
    s.config.estimator = Some(controller_core::EstimatorConfig::OPTICAL_TRACKER);
    let r = run(&s).unwrap();
    assert!(r.reached_end && r.fault.is_none());
    assert!(r.rcm_error_mm.rms <= 5e-5 && r.path_error_mm.rms <= 1e-4, "{r:?}");
}

/// A robot with 10 ms of latency and a 20 ms lag, seen by the noisy tracker: the
/// estimator that models it (and commands from where the robot will be when the command
/// acts) keeps path and RCM RMS ≤ 5e-3 mm and the maxima ≤ 0.03 mm over seeds 1–5. With
/// an estimator that assumes every twist executes at once, the path RMS was 1.3–1.45e-2.
#[test]
fn the_estimator_models_a_lagging_robot() {
    for seed in 1..=5 {
        let mut s = Scenario::built_in("noisy-tracker").unwrap();
        s.seed = seed;
        s.robot.command_latency_s = 0.01;
        s.robot.lag_time_constant_s = 0.02;
        let mut blind = s.clone();
        if let Some(e) = &mut s.config.estimator {
            e.robot_latency_s = 0.01;
            e.robot_lag_s = 0.02;
        }
        let r = run(&s).unwrap();
        assert!(r.reached_end && r.fault.is_none(), "seed {seed}: {r:?}");
        assert!(r.path_error_mm.rms <= 5e-3 && r.rcm_error_mm.rms <= 5e-3, "seed {seed}: {r:?}");
        assert!(r.path_error_mm.max <= 0.03 && r.rcm_error_mm.max <= 0.03, "seed {seed}: {r:?}");
        if seed == 1 {
            blind.config.estimator = blind.config.estimator.map(|e| controller_core::EstimatorConfig {
                robot_latency_s: 0.0,
                robot_lag_s: 0.0,
                ..e
            });
            let b = run(&blind).unwrap();
            assert!(
                b.path_error_mm.rms > 2.0 * r.path_error_mm.rms,
                "{} vs {}",
                b.path_error_mm.rms,
                r.path_error_mm.rms
            );
        }
    }
}
