//! Nothing about the results may change because a link is in between: the firmware
//! `App` over a virtual serial link, classic CAN and CAN FD computes the same twists,
//! bit for bit, as the controller called in process.

use controller_core::Method;
use host_sim::closed_loop::sim::run_with;
use host_sim::scenarios::scenario::Scenario;
use rcm_host::session::{DeviceClock, LinkKind};

#[test]
fn every_link_gives_the_direct_digest_and_metrics() {
    for method in [Method::Paper, Method::Precise] {
        // 1 mm/s is the default scenario; 10 mm/s also exercises the velocity limits.
        for v in [0.001f32, 0.01] {
            let scenario = Scenario::paper().with(Some(method), None, Some(v));
            let direct = run_with(&scenario, LinkKind::Direct).unwrap();
            assert!(direct.reached_end && direct.fault.is_none());
            for link in [LinkKind::Serial, LinkKind::Can, LinkKind::CanFd] {
                let r = run_with(&scenario, link).unwrap();
                assert_eq!(r.link, link.name());
                assert_eq!(r.fault, None, "{link:?}");
                assert_eq!(r.twist_digest, direct.twist_digest, "{method:?} {v} {link:?}");
                assert_eq!(
                    (r.approach_steps, r.insertion_steps, r.reached_end, r.saturated_steps),
                    (direct.approach_steps, direct.insertion_steps, direct.reached_end, direct.saturated_steps)
                );
                assert_eq!(r.rcm_error_mm, direct.rcm_error_mm);
                assert_eq!(r.path_error_mm, direct.path_error_mm);
                assert_eq!(r.path_error_true_mm, direct.path_error_true_mm);
            }
        }
    }
}

/// One clock domain: a device clock an hour ahead of the host's (a board powered long
/// before the host connected) and running ±200 ppm off changes no bit, for both methods
/// and every link, because the device never compares the host's `t_us` with its clock.
#[test]
fn a_device_clock_an_hour_ahead_and_drifting_changes_nothing() {
    for method in [Method::Paper, Method::Precise] {
        let scenario = Scenario::paper().with(Some(method), None, None);
        let direct = run_with(&scenario, LinkKind::Direct).unwrap();
        for drift_ppm in [200.0, -200.0, 0.0] {
            let mut s = scenario.clone();
            s.device_clock = DeviceClock { offset_us: 3_600_000_000, drift_ppm };
            for link in [LinkKind::Serial, LinkKind::Can, LinkKind::CanFd] {
                let r = run_with(&s, link).unwrap();
                assert_eq!(r.fault, None, "{method:?} {drift_ppm} {link:?}");
                assert_eq!(r.twist_digest, direct.twist_digest, "{method:?} {drift_ppm} {link:?}");
            }
        }
    }
}
