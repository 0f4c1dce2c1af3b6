//! Defects an independent attack on the link found, each as a test of its class (the
//! CAN and encoding ones are in `protocol/tests/protocol.rs`):
//!
//! 1. a failed `Hello` undoes an earlier good one;
//! 2. implausible `seq` and `t_us` are refused and never become the reference, so one
//!    bad value cannot wedge a run;
//! 3. every `Configure` field has a physically meaningful range (no 3e38 speed limits,
//!    no subnormals, no 71-minute timeouts);
//! 6. free-running: the tick's own reports are `Held`, never a `Nack` a host would take
//!    as the reply to its request.

use controller_core::Config;
use host_sim::scenarios::scenario::paper_initial_pose;
use nalgebra::Vector3;
use protocol::{
    ConfigField, ConfigProblem, DeviceMessage, HELLO, Hello, HostMessage, MAX_FIRST_T_US, MAX_SEQ_STEP, Mode,
    NackReason, PoseMsg, SCHEMA_HASH, State, What,
};
use rcm_host::session::{LinkKind, Session, SessionError, Supervision, configure_message};

const LINKS: [LinkKind; 3] = [LinkKind::Serial, LinkKind::Can, LinkKind::CanFd];

fn points() -> Vec<Vector3<f32>> {
    (0..40).map(|i| Vector3::new(0.0, i as f32 * 5e-4, 0.0)).collect()
}

fn pose(seq: u32, t_us: u64) -> PoseMsg {
    let (position_m, orientation_wxyz) =
        paper_initial_pose(&Config::default().incision_point_world_m.cast()).measured_raw();
    PoseMsg { seq, t_us, age_us: 0, position_m, orientation_wxyz, incision: None }
}

fn moving(m: &DeviceMessage) -> bool {
    matches!(m, DeviceMessage::Twist(t) if t.v_ee.iter().chain(&t.w_ee).any(|c| *c != 0.0))
}

fn open(kind: LinkKind, sup: Supervision) -> Session {
    let mut s = Session::connect(kind).unwrap();
    s.open(&configure_message(&Config::default(), &sup), &points()).unwrap();
    s
}

#[test]
fn a_failed_hello_undoes_a_good_one_and_stops_motion() {
    for kind in LINKS {
        let mut s = open(kind, Supervision::default());
        s.wire.set_time(100_000);
        assert!(s.wire.exchange(&HostMessage::Pose(pose(1, 100_000))).iter().any(moving));
        let wrong = Hello { schema_hash: SCHEMA_HASH ^ 1, ..HELLO };
        let r = s.wire.exchange(&HostMessage::Hello(wrong));
        assert!(r.contains(&DeviceMessage::Nack {
            what: What::Hello,
            reason: NackReason::SchemaMismatch { device: SCHEMA_HASH }
        }));
        assert!(!r.iter().any(moving), "{r:?}");
        assert_eq!(s.wire.state(), Some(State::Armed), "motion stopped");
        // Everything but Hello and EStop is now refused.
        let configure = configure_message(&Config::default(), &Supervision::default());
        for (m, what) in [
            (HostMessage::Configure(configure), What::Configure),
            (HostMessage::Start, What::Start),
            (HostMessage::PathBegin { points: 4 }, What::PathBegin),
        ] {
            assert_eq!(s.request(&m, what), Err(SessionError::Nack { what, reason: NackReason::NoHello }), "{kind:?}");
        }
        s.wire.set_time(200_000);
        let r = s.wire.exchange(&HostMessage::Pose(pose(2, 200_000)));
        assert!(
            !r.iter().any(moving)
                && r.iter().any(|m| matches!(m, DeviceMessage::Nack { reason: NackReason::NoHello, .. }))
        );
        assert!(s.request(&HostMessage::EStop, What::EStop).is_ok(), "EStop is accepted always");
        // A good Hello lets the host back in.
        assert!(s.request(&HostMessage::Hello(HELLO), What::Hello).is_ok());
        assert!(s.request(&HostMessage::Reset, What::Reset).is_ok());
        assert!(s.request(&HostMessage::Start, What::Start).is_ok());
    }
}

#[test]
fn implausible_seq_and_time_are_refused_and_never_wedge_the_run() {
    for kind in LINKS {
        let mut s = open(kind, Supervision::default());
        // The device's clock moves on steadily, whatever the poses claim.
        let mut now = 0u64;
        let mut step = |s: &mut Session, p: PoseMsg| {
            now += 100_000;
            s.wire.set_time(now);
            s.wire.exchange(&HostMessage::Pose(p))
        };
        // The first pose of a run may not sit at the end of time or of the sequence.
        let r = step(&mut s, pose(1, u64::MAX));
        assert!(
            r.contains(&DeviceMessage::Nack { what: What::Pose, reason: NackReason::TimeOutOfRange { last_t_us: 0 } })
        );
        assert!(!r.iter().any(moving));
        let r = step(&mut s, pose(u32::MAX, 100_000));
        assert!(r.contains(&DeviceMessage::Nack { what: What::Pose, reason: NackReason::SequenceJump { last: 0 } }));
        assert!(step(&mut s, pose(1, 100_000)).iter().any(moving), "{kind:?}: the run goes on");
        // After it: a jump in seq, a time from the future or the past, each refused, and
        // the next good pose moves again.
        let cases = [
            (pose(2 + MAX_SEQ_STEP, 200_000), NackReason::SequenceJump { last: 1 }),
            (pose(u32::MAX, 200_000), NackReason::SequenceJump { last: 1 }),
            (pose(2, u64::MAX), NackReason::TimeOutOfRange { last_t_us: 100_000 }),
            (pose(2, MAX_FIRST_T_US), NackReason::TimeOutOfRange { last_t_us: 100_000 }),
            (pose(2, 1_100_001), NackReason::TimeOutOfRange { last_t_us: 100_000 }),
            (pose(2, 100_000), NackReason::TimeOutOfRange { last_t_us: 100_000 }),
        ];
        for (p, reason) in cases {
            let r = step(&mut s, p);
            assert!(r.contains(&DeviceMessage::Nack { what: What::Pose, reason }), "{kind:?} {reason:?}: {r:?}");
            assert!(!r.iter().any(moving));
            assert_eq!(s.wire.state(), Some(State::Hold));
        }
        assert!(step(&mut s, pose(2, 200_000)).iter().any(moving), "{kind:?}: not wedged");
        assert!(step(&mut s, pose(2 + MAX_SEQ_STEP, 1_200_000)).iter().any(moving), "the largest step is fine");
    }
}

#[test]
fn every_configure_field_has_a_physical_range() {
    let base = Config::default();
    let sup = Supervision::default();
    let refused = |c: Config, s: Supervision| {
        let mut session = Session::connect(LinkKind::Serial).unwrap();
        session.request(&HostMessage::Hello(HELLO), What::Hello).unwrap();
        match session.request(&HostMessage::Configure(configure_message(&c, &s)), What::Configure) {
            Err(SessionError::Nack { reason: NackReason::InvalidConfig { field, problem }, .. }) => {
                Some((field, problem))
            }
            _ => None,
        }
    };
    let out_of_range = ConfigProblem::OutOfRange;
    let cases: Vec<(Config, Supervision, ConfigField)> = vec![
        (Config { max_linear_speed_m_s: 3e38, ..base }, sup, ConfigField::MaxLinearSpeed),
        (Config { max_angular_speed_rad_s: 3e38, ..base }, sup, ConfigField::MaxAngularSpeed),
        (Config { max_angular_speed_rad_s: 1e-40, ..base }, sup, ConfigField::MaxAngularSpeed),
        (Config { max_linear_speed_m_s: f32::MIN_POSITIVE / 2.0, ..base }, sup, ConfigField::MaxLinearSpeed),
        (Config { v_tissue_m_s: 10.0, ..base }, sup, ConfigField::VTissue),
        (Config { period_s: 1e6, ..base }, sup, ConfigField::Period),
        (Config { tool_length_m: 1e30, ..base }, sup, ConfigField::ToolLength),
        (Config { incision_point_world_m: Vector3::new(0.0, 1e6, 0.0), ..base }, sup, ConfigField::IncisionPoint),
        (Config { min_lever_arm_m: 0.06, ..base }, sup, ConfigField::MinLeverArm),
        (base, Supervision { rcm_fault_limit_m: 3e38, ..sup }, ConfigField::RcmFaultLimit),
        (base, Supervision { pose_timeout_us: u32::MAX, ..sup }, ConfigField::PoseTimeout),
        (base, Supervision { link_timeout_us: u32::MAX, ..sup }, ConfigField::LinkTimeout),
        (base, Supervision { link_timeout_us: 999, ..sup }, ConfigField::LinkTimeout),
    ];
    for (c, s, field) in cases {
        assert_eq!(refused(c, s), Some((field, out_of_range)), "{field:?}");
    }
    assert_eq!(refused(base, sup), None, "the defaults are in range");
}

/// Free-running: a refused or stale pose at a tick is reported as `Held`, so a request
/// sent meanwhile gets its own reply, in order.
#[test]
fn free_running_ticks_report_held_and_never_a_stray_nack() {
    let sup = Supervision { mode: Mode::FreeRunning, pose_timeout_us: 150_000, ..Supervision::default() };
    for kind in LINKS {
        let mut s = open(kind, sup);
        s.wire.set_time(100_000);
        assert!(s.wire.exchange(&HostMessage::Pose(pose(1, 100_000))).is_empty(), "an accepted pose: no reply");
        s.wire.set_time(400_000);
        let r = s.wire.tick();
        assert!(
            matches!(r.as_slice(), [DeviceMessage::Twist(_), DeviceMessage::Held { reason: NackReason::StalePose }]),
            "{kind:?}: {r:?}"
        );
        assert!(!r.iter().any(|m| matches!(m, DeviceMessage::Nack { .. })));
        // A refused pose gets its Nack, which is its reply.
        let r = s.wire.exchange(&HostMessage::Pose(pose(1, 400_000)));
        assert_eq!(
            r,
            vec![DeviceMessage::Nack { what: What::Pose, reason: NackReason::SequenceNotIncreasing { last: 1 } }]
        );
    }
}
