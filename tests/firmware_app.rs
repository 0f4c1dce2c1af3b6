//! The firmware application over the virtual links, as a host meets it: handshake,
//! uploads good and bad, Hold, EStop, Fault, free-running mode.

use controller_core::Config;
use host_sim::scenarios::scenario::paper_initial_pose;
use integration_tests::{aligned_pose, straight_path};
use nalgebra::Vector3;
use protocol::{
    DeviceMessage, FailsafeAction, FaultCode, HELLO, Hello, HostMessage, Mode, NackReason, PROTOCOL_VERSION,
    PathPoints, PathProblem, PoseMsg, SCHEMA_HASH, State, Trigger, What,
};
use rcm_host::session::{LinkKind, Session, SessionError, Supervision, configure_message};

const LINKS: [LinkKind; 3] = [LinkKind::Serial, LinkKind::Can, LinkKind::CanFd];

fn open(kind: LinkKind, sup: Supervision) -> Session {
    let mut s = Session::connect(kind).unwrap();
    s.open(&configure_message(&Config::default(), &sup), &straight_path(40)).unwrap();
    s
}

/// The paper's initial pose, as raw wire numbers.
fn approach_pose(seq: u32, t_us: u64) -> PoseMsg {
    let (position_m, orientation_wxyz) =
        paper_initial_pose(&Config::default().incision_point_world_m.cast()).measured_raw();
    PoseMsg { seq, t_us, age_us: 0, position_m, orientation_wxyz, incision: None }
}

fn is_zero(t: &protocol::TwistMsg) -> bool {
    t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0)
}

#[test]
fn handshake_with_another_schema_or_version_is_refused() {
    for kind in LINKS {
        let mut s = Session::connect(kind).unwrap();
        let other = Hello { schema_hash: SCHEMA_HASH ^ 1, ..HELLO };
        assert_eq!(
            s.request(&HostMessage::Hello(other), What::Hello),
            Err(SessionError::Nack { what: What::Hello, reason: NackReason::SchemaMismatch { device: SCHEMA_HASH } })
        );
        let old = Hello { protocol_version: 0, ..HELLO };
        assert_eq!(
            s.request(&HostMessage::Hello(old), What::Hello),
            Err(SessionError::Nack {
                what: What::Hello,
                reason: NackReason::ProtocolVersionMismatch { device: PROTOCOL_VERSION }
            })
        );
        // Nothing else is accepted before a good Hello.
        let configure = configure_message(&Config::default(), &Supervision::default());
        assert_eq!(
            s.request(&HostMessage::Configure(configure), What::Configure),
            Err(SessionError::Nack { what: What::Configure, reason: NackReason::NoHello })
        );
        assert!(s.request(&HostMessage::Hello(HELLO), What::Hello).is_ok());
        assert!(s.request(&HostMessage::Configure(configure), What::Configure).is_ok());
        assert_eq!(s.wire.state().unwrap(), State::Configured);
    }
}

/// The host refuses a device built from other definitions, with both hashes named.
#[test]
fn the_host_refuses_a_device_from_another_build() {
    use rcm_host::session::check_ready;
    assert_eq!(check_ready(&[DeviceMessage::Ready(HELLO)]), Ok(()));
    let other = Hello { schema_hash: SCHEMA_HASH.rotate_left(7), ..HELLO };
    let err = check_ready(&[DeviceMessage::Ready(other)]).unwrap_err();
    assert_eq!(err, SessionError::DeviceMismatch { device: other });
    assert!(err.to_string().contains(&format!("{SCHEMA_HASH:#018x}")), "{err}");
    assert!(matches!(check_ready(&[]), Err(SessionError::Unexpected { .. })));
}

#[test]
fn an_invalid_configuration_names_its_field() {
    let mut s = Session::connect(LinkKind::Serial).unwrap();
    s.request(&HostMessage::Hello(HELLO), What::Hello).unwrap();
    let bad = Config { beta_per_s: -25.0, ..Config::default() };
    assert_eq!(
        s.request(&HostMessage::Configure(configure_message(&bad, &Supervision::default())), What::Configure),
        Err(SessionError::Nack {
            what: What::Configure,
            reason: NackReason::InvalidConfig {
                field: protocol::ConfigField::Beta,
                problem: protocol::ConfigProblem::OutOfRange
            }
        })
    );
    let sup = Supervision { rcm_fault_limit_m: f32::NAN, ..Supervision::default() };
    assert_eq!(
        s.request(&HostMessage::Configure(configure_message(&Config::default(), &sup)), What::Configure),
        Err(SessionError::Nack {
            what: What::Configure,
            reason: NackReason::InvalidConfig {
                field: protocol::ConfigField::RcmFaultLimit,
                problem: protocol::ConfigProblem::NonFinite
            }
        })
    );
    assert_eq!(s.wire.state().unwrap(), State::Idle);
}

fn chunk(offset: u16, points: &[Vector3<f32>]) -> HostMessage {
    let mut p = PathPoints { offset, count: points.len() as u8, points: [[0.0; 3]; 4] };
    for (slot, q) in p.points.iter_mut().zip(points) {
        *slot = [q.x, q.y, q.z];
    }
    HostMessage::PathPoints(p)
}

/// Each bad upload gets its own `Nack` reason, and the committed path stays intact.
#[test]
fn bad_uploads_are_refused_and_the_previous_path_stays() {
    for kind in LINKS {
        let mut s = Session::connect(kind).unwrap();
        s.request(&HostMessage::Hello(HELLO), What::Hello).unwrap();
        s.request(
            &HostMessage::Configure(configure_message(&Config::default(), &Supervision::default())),
            What::Configure,
        )
        .unwrap();
        let good = straight_path(10);
        s.upload(&good).unwrap();
        assert_eq!(s.wire.state().unwrap(), State::Armed);
        let nack = |reason| Err(SessionError::Nack { what: What::PathPoints, reason });
        let nack_commit = |reason| Err(SessionError::Nack { what: What::PathCommit, reason });
        let begin =
            |s: &mut Session, n: u16| s.request(&HostMessage::PathBegin { points: n }, What::PathBegin).map(|_| ());
        let pts = straight_path(8);

        // Chunk out of order.
        begin(&mut s, 8).unwrap();
        assert_eq!(
            s.request(&chunk(4, &pts[4..8]), What::PathPoints).map(|_| ()),
            nack(NackReason::ChunkOutOfOrder { expected: 0 })
        );
        // The upload was abandoned: more points need a new PathBegin.
        assert_eq!(
            s.request(&chunk(0, &pts[0..4]), What::PathPoints).map(|_| ()),
            nack(NackReason::NoUploadInProgress)
        );

        // Past the announced size.
        begin(&mut s, 6).unwrap();
        s.request(&chunk(0, &pts[0..4]), What::PathPoints).unwrap();
        assert_eq!(s.request(&chunk(4, &pts[4..8]), What::PathPoints).map(|_| ()), nack(NackReason::ChunkPastEnd));

        // Commit before every point arrived.
        begin(&mut s, 8).unwrap();
        s.request(&chunk(0, &pts[0..4]), What::PathPoints).unwrap();
        assert_eq!(
            s.request(&HostMessage::PathCommit { crc: 0 }, What::PathCommit).map(|_| ()),
            nack_commit(NackReason::PathIncomplete { received: 4 })
        );

        // CRC mismatch.
        begin(&mut s, 8).unwrap();
        s.request(&chunk(0, &pts[0..4]), What::PathPoints).unwrap();
        s.request(&chunk(4, &pts[4..8]), What::PathPoints).unwrap();
        let right = protocol::path_crc(pts.iter().map(|p| [p.x, p.y, p.z]));
        assert_eq!(
            s.request(&HostMessage::PathCommit { crc: right ^ 1 }, What::PathCommit).map(|_| ()),
            nack_commit(NackReason::PathCrcMismatch { computed: right })
        );

        // A NaN point and a zero-length segment: named by index.
        let mut nan = pts.clone();
        nan[5].y = f32::NAN;
        assert_eq!(
            s.upload(&nan),
            nack_commit(NackReason::InvalidPath { index: 5, problem: PathProblem::NonFinitePoint })
        );
        let mut dup = pts.clone();
        dup[3] = dup[2];
        assert_eq!(
            s.upload(&dup),
            nack_commit(NackReason::InvalidPath { index: 2, problem: PathProblem::ZeroLengthSegment })
        );

        // Too many points, too few.
        assert_eq!(
            s.request(&HostMessage::PathBegin { points: 600 }, What::PathBegin).map(|_| ()),
            Err(SessionError::Nack {
                what: What::PathBegin,
                reason: NackReason::InvalidPath { index: 600, problem: PathProblem::TooManyPoints }
            })
        );
        assert_eq!(
            s.request(&HostMessage::PathBegin { points: 1 }, What::PathBegin).map(|_| ()),
            Err(SessionError::Nack {
                what: What::PathBegin,
                reason: NackReason::InvalidPath { index: 1, problem: PathProblem::TooFewPoints }
            })
        );

        // Too dense for the speed: 0.01 mm segments at 1 mm per period.
        let dense: Vec<_> = (0..20).map(|i| Vector3::new(0.0, i as f32 * 1e-5, 0.0)).collect();
        assert_eq!(
            s.upload(&dense),
            nack_commit(NackReason::InvalidPath { index: 20, problem: PathProblem::TooDenseForSpeed })
        );

        // Through all of it, the committed path is the good one, and the device is Armed.
        assert_eq!(s.wire.committed_path(), Some(good.clone()), "{kind:?}");
        assert_eq!(s.wire.state().unwrap(), State::Armed);
        // A good upload replaces it.
        s.upload(&pts).unwrap();
        assert_eq!(s.wire.committed_path(), Some(pts));
    }
}

#[test]
fn lockstep_one_twist_per_pose() {
    for kind in LINKS {
        let mut s = open(kind, Supervision::default());
        for k in 1..=20u32 {
            let r = s.pose(approach_pose(k, u64::from(k) * 100_000)).unwrap();
            assert_eq!(r.twist.seq, k);
            assert!(!is_zero(&r.twist), "the approach moves");
            assert!(r.others.is_empty());
            assert_eq!(s.wire.state().unwrap(), State::Running);
        }
    }
}

/// A stale pose, NaN, a non-unit quaternion or a repeated seq: zero twist in that same
/// period (Hold), with the reason; the next good pose moves again.
#[test]
fn invalid_or_stale_poses_hold_without_motion() {
    let sup = Supervision { pose_timeout_us: 50_000, ..Supervision::default() };
    for kind in LINKS {
        let mut s = open(kind, sup);
        assert!(!is_zero(&s.pose(approach_pose(1, 100_000)).unwrap().twist));
        let mut nan = approach_pose(2, 200_000);
        nan.position_m[1] = f32::NAN;
        let mut skewed = approach_pose(3, 300_000);
        skewed.orientation_wxyz[0] *= 1.01;
        let mut inf = approach_pose(4, 400_000);
        inf.orientation_wxyz[2] = f32::INFINITY;
        let cases = [
            (nan, NackReason::NonFinitePose),
            (skewed, NackReason::NotUnitQuaternion),
            (inf, NackReason::NonFinitePose),
            (approach_pose(1, 450_000), NackReason::SequenceNotIncreasing { last: 1 }),
        ];
        for (pose, reason) in cases {
            let r = s.pose(pose).unwrap();
            assert!(is_zero(&r.twist), "{kind:?} {reason:?}");
            assert_eq!(r.others, vec![DeviceMessage::Nack { what: What::Pose, reason }]);
            assert_eq!(s.wire.state().unwrap(), State::Hold);
        }
        // One clock domain: a `t_us` an hour behind the device's clock says nothing about
        // the pose's age (the host's clock is not the device's); fresh by its age, it is
        // accepted, and the run goes on from Hold.
        s.wire.set_time(3_600_000_000);
        let r = s.pose(approach_pose(5, 500_000)).unwrap();
        assert!(!is_zero(&r.twist) && r.others.is_empty(), "{kind:?} {r:?}");
        assert_eq!(s.wire.state().unwrap(), State::Running);
        // Stale by its age (a clock difference on the host): acquired 60 ms before its
        // control instant, timeout 50 ms.
        let old = PoseMsg { age_us: 60_000, ..approach_pose(6, 600_000) };
        let replies = s.wire.exchange(&HostMessage::Pose(old));
        assert!(
            matches!(replies.as_slice(), [DeviceMessage::Nack { reason: NackReason::StalePose, .. }, DeviceMessage::Twist(t)] if is_zero(t) && t.seq == 6)
        );
        // A fresh, valid pose: motion again.
        let r = s.pose(approach_pose(7, 700_000)).unwrap();
        assert!(!is_zero(&r.twist));
        assert_eq!(s.wire.state().unwrap(), State::Running);
    }
}

#[test]
fn estop_is_immediate_and_latched_until_reset() {
    for kind in LINKS {
        let mut s = open(kind, Supervision::default());
        assert!(!is_zero(&s.pose(approach_pose(1, 100_000)).unwrap().twist));
        let replies = s.wire.exchange(&HostMessage::EStop);
        assert!(
            matches!(replies.as_slice(), [DeviceMessage::Twist(t), DeviceMessage::Ack { what: What::EStop }] if is_zero(t)),
            "{replies:?}"
        );
        assert_eq!(s.wire.state().unwrap(), State::EStop);
        for k in 2..5u32 {
            let r = s.pose(approach_pose(k, u64::from(k) * 100_000)).unwrap();
            assert!(is_zero(&r.twist));
            assert_eq!(r.others, vec![DeviceMessage::Nack { what: What::Pose, reason: NackReason::Latched }]);
        }
        assert_eq!(
            s.request(&HostMessage::Start, What::Start),
            Err(SessionError::Nack { what: What::Start, reason: NackReason::Latched })
        );
        s.request(&HostMessage::Reset, What::Reset).unwrap();
        assert_eq!(s.wire.state().unwrap(), State::Armed);
        s.request(&HostMessage::Start, What::Start).unwrap();
        assert!(!is_zero(&s.pose(approach_pose(1, 600_000)).unwrap().twist));
    }
    // EStop works even before the handshake.
    let mut s = Session::connect(LinkKind::Can).unwrap();
    assert!(matches!(
        s.wire.exchange(&HostMessage::EStop).as_slice(),
        [DeviceMessage::Twist(_), DeviceMessage::Ack { what: What::EStop }]
    ));
}

/// A silent link: Hold at once (reported), the configured action (default: Retract)
/// after `link_escalate_after_us` more, each reported once with a zero twist; with the
/// action EStop, a latched Fault.
#[test]
fn a_silent_link_holds_then_takes_its_action() {
    let sup = Supervision { link_timeout_us: 200_000, ..Supervision::default() };
    let failsafe = |action| DeviceMessage::Failsafe { trigger: Trigger::LinkSilent, action };
    for kind in LINKS {
        let mut s = open(kind, sup);
        s.pose(approach_pose(1, 100_000)).unwrap();
        s.wire.set_time(250_000);
        assert!(s.wire.tick().is_empty(), "150 ms of silence is within the timeout");
        s.wire.set_time(300_001);
        let replies = s.wire.tick();
        assert!(
            matches!(replies.as_slice(), [f, DeviceMessage::Twist(t)] if *f == failsafe(FailsafeAction::Hold) && is_zero(t)),
            "{replies:?}"
        );
        assert_eq!(s.wire.state().unwrap(), State::Hold);
        s.wire.set_time(1_300_000);
        assert!(s.wire.tick().is_empty(), "reported once");
        s.wire.set_time(2_300_002);
        let replies = s.wire.tick();
        assert!(
            matches!(replies.as_slice(), [f, DeviceMessage::Twist(t)] if *f == failsafe(FailsafeAction::Retract) && is_zero(t)),
            "{replies:?}"
        );
        // It never moves blind: held until a pose comes, and then it retracts (from
        // the approach: straight back along the axis, the tip outside already).
        assert_eq!(s.wire.state().unwrap(), State::Hold);
        let r = s.pose(approach_pose(2, 2_300_100)).unwrap();
        assert_eq!(r.telemetry.map(|t| t.phase), Some(protocol::Phase::Retracted), "{r:?}");
    }
    let estop = Supervision {
        failsafe: protocol::Failsafe { link_silent: FailsafeAction::EStop, link_escalate_after_us: 0, ..sup.failsafe },
        ..sup
    };
    let mut s = open(LinkKind::Serial, estop);
    s.pose(approach_pose(1, 100_000)).unwrap();
    s.wire.set_time(300_001);
    let replies = s.wire.tick();
    assert!(replies.contains(&DeviceMessage::Fault { code: FaultCode::LinkSilent }), "{replies:?}");
    assert!(replies.contains(&failsafe(FailsafeAction::EStop)), "{replies:?}");
    assert_eq!(s.wire.state().unwrap(), State::Fault);
    let r = s.pose(approach_pose(2, 300_100)).unwrap();
    assert!(is_zero(&r.twist));
    assert_eq!(r.others, vec![DeviceMessage::Nack { what: What::Pose, reason: NackReason::Latched }]);
}

/// A silent link with the action Hold: held at the timeout, reported once, never
/// escalated however long the silence; the next pose is stepped again (the robot held
/// still meanwhile), from where it was.
#[test]
fn a_silent_link_with_the_hold_action_only_holds() {
    let sup = Supervision {
        link_timeout_us: 200_000,
        failsafe: protocol::Failsafe { link_silent: FailsafeAction::Hold, ..protocol::Failsafe::DEFAULT },
        ..Supervision::default()
    };
    for kind in LINKS {
        let mut s = open(kind, sup);
        s.pose(approach_pose(1, 100_000)).unwrap();
        let mut reports = Vec::new();
        for k in 0..50u64 {
            s.wire.set_time(300_001 + k * 100_000);
            let replies = s.wire.tick();
            assert!(replies.iter().all(|m| !matches!(m, DeviceMessage::Twist(t) if !is_zero(t))), "{replies:?}");
            reports.extend(replies.into_iter().filter(|m| !matches!(m, DeviceMessage::Twist(_))));
        }
        let hold = DeviceMessage::Failsafe { trigger: Trigger::LinkSilent, action: FailsafeAction::Hold };
        assert_eq!(reports, vec![hold], "{kind:?}: once, and no escalation in 5 s");
        assert_eq!(s.wire.state().unwrap(), State::Hold);
        // The host speaks again, its clock and sequence moved on: stepped at once.
        s.wire.set_time(5_400_000);
        let r = s.pose(approach_pose(60, 5_400_000)).unwrap();
        assert!(r.others.is_empty(), "{kind:?}: {r:?}");
        assert_eq!(r.telemetry.map(|t| t.phase), Some(protocol::Phase::Approach), "{r:?}");
        assert!(!is_zero(&r.twist), "{r:?}");
        assert_eq!(s.wire.state().unwrap(), State::Running);
    }
}

/// Tracking lost (stale poses) for longer than `tracking_lost_after_us` during
/// insertion, for each action: Hold at each stale pose, then the action, reported once
/// (with EStop, a latched `Fault(TrackingLost)`); every twist until then is zero. When
/// fresh poses return, Retract (the default) withdraws along the path, Hold goes on
/// with the insertion, EStop stays latched.
#[test]
fn tracking_lost_holds_then_takes_its_action() {
    for action in [FailsafeAction::Retract, FailsafeAction::Hold, FailsafeAction::EStop] {
        let sup = Supervision {
            pose_timeout_us: 50_000,
            failsafe: protocol::Failsafe {
                tracking_lost_after_us: 500_000,
                tracking_lost: action,
                ..protocol::Failsafe::DEFAULT
            },
            ..Supervision::default()
        };
        for kind in LINKS {
            let mut s = open(kind, sup);
            let mut seq = 0;
            let mut pose = |s: &mut Session, depth: f32, age_us: u32, now_us: u64| {
                seq += 1;
                s.wire.set_time(now_us);
                let p = PoseMsg { age_us, ..aligned_pose(seq, now_us, depth, 0.0) };
                s.pose(p).unwrap()
            };
            // Into the insertion, 2 mm in.
            for k in 0..6u64 {
                let r = pose(&mut s, -5e-5 + k as f32 * 4e-4, 0, 100_000 * (k + 1));
                assert!(r.others.is_empty(), "{r:?}");
            }
            // Stale for 0.5 s: held; then the action, once.
            let mut reports = Vec::new();
            for k in 0..8u64 {
                let r = pose(&mut s, 2e-3, 60_000 + k as u32 * 100_000, 700_000 + k * 100_000);
                assert!(is_zero(&r.twist), "{action:?} {kind:?}: {r:?}");
                reports.extend(
                    r.others
                        .iter()
                        .filter(|m| matches!(m, DeviceMessage::Failsafe { .. } | DeviceMessage::Fault { .. }))
                        .cloned(),
                );
            }
            let mut expected = vec![DeviceMessage::Failsafe { trigger: Trigger::TrackingLost, action }];
            if action == FailsafeAction::EStop {
                expected.push(DeviceMessage::Fault { code: FaultCode::TrackingLost });
            }
            assert_eq!(reports, expected, "{kind:?}");
            // Fresh poses again.
            let r = pose(&mut s, 2e-3, 0, 1_600_000);
            let phase = r.telemetry.map(|t| t.phase);
            match action {
                FailsafeAction::Retract => {
                    assert_eq!(phase, Some(protocol::Phase::Retraction), "{r:?}");
                    assert!(!is_zero(&r.twist));
                }
                FailsafeAction::Hold => {
                    assert_eq!(phase, Some(protocol::Phase::Insertion), "{r:?}");
                    assert!(!is_zero(&r.twist));
                    assert_eq!(s.wire.state().unwrap(), State::Running);
                }
                FailsafeAction::EStop => {
                    assert!(is_zero(&r.twist), "{r:?}");
                    assert_eq!(r.others, vec![DeviceMessage::Nack { what: What::Pose, reason: NackReason::Latched }]);
                    assert_eq!(s.wire.state().unwrap(), State::Fault);
                }
            }
        }
    }
}

/// A pose just past R, inserting; then one tilted 0.5° at 1 mm depth (seq 2), whose
/// RCM error is past a 1 mm limit: its replies. Later poses: [`tilted`].
fn trip_the_rcm_limit(s: &mut Session) -> Vec<DeviceMessage> {
    // Tip just short of R, on the axis: insertion begins.
    let r = s.pose(aligned_pose(1, 100_000, -5e-5, 0.0)).unwrap();
    assert!(r.others.is_empty());
    assert_eq!(r.telemetry.map(|t| t.phase), Some(protocol::Phase::Insertion));
    // 0.5° off at ‖ER‖ = 0.199 m: the axis passes 1.7 mm from R, past the 1 mm limit.
    s.wire.set_time(200_000);
    s.wire.exchange(&HostMessage::Pose(tilted(2)))
}

/// The tilted pose of [`trip_the_rcm_limit`] with sequence number `seq`.
fn tilted(seq: u32) -> PoseMsg {
    aligned_pose(seq, u64::from(seq) * 100_000, 1e-3, 0.5f32.to_radians())
}

/// An RCM error past its limit: the default Hold (reported; zero twists, nothing
/// lateral), then `Retract` goes out straight along the tool axis; with the action
/// EStop, a latched Fault.
#[test]
fn the_rcm_error_limit_holds_and_allows_only_an_axial_retraction() {
    let sup = Supervision { rcm_fault_limit_m: 1e-3, ..Supervision::default() };
    for kind in LINKS {
        let mut s = open(kind, sup);
        let replies = trip_the_rcm_limit(&mut s);
        let hold = DeviceMessage::Failsafe { trigger: Trigger::RcmErrorLimit, action: FailsafeAction::Hold };
        assert!(
            matches!(replies.as_slice(), [f, DeviceMessage::Twist(t)] if *f == hold && is_zero(t)),
            "{kind:?} {replies:?}"
        );
        assert_eq!(s.wire.state().unwrap(), State::Hold);
        let r = s.pose(tilted(3)).unwrap();
        assert!(is_zero(&r.twist), "held: {r:?}");
        s.request(&HostMessage::Retract, What::Retract).unwrap();
        let r = s.pose(tilted(4)).unwrap();
        assert_eq!(r.telemetry.map(|t| t.phase), Some(protocol::Phase::Retraction), "{r:?}");
        assert!(r.twist.w_ee == [0.0; 3] && r.twist.v_ee[0] == 0.0 && r.twist.v_ee[2] == 0.0, "axial: {r:?}");
        assert!(r.twist.v_ee[1] < 0.0, "outwards: {r:?}");
    }
}

/// An RCM error past its limit with the action Retract: reported with a zero twist on
/// the pose that tripped it, then the device withdraws at once along the tool axis
/// (nothing lateral, no re-aim) without waiting for a `Retract`.
#[test]
fn the_rcm_error_limit_with_the_retract_action_withdraws_along_the_axis() {
    let sup = Supervision {
        rcm_fault_limit_m: 1e-3,
        failsafe: protocol::Failsafe { rcm_error_limit: FailsafeAction::Retract, ..protocol::Failsafe::DEFAULT },
        ..Supervision::default()
    };
    for kind in LINKS {
        let mut s = open(kind, sup);
        let replies = trip_the_rcm_limit(&mut s);
        let retract = DeviceMessage::Failsafe { trigger: Trigger::RcmErrorLimit, action: FailsafeAction::Retract };
        assert!(
            matches!(replies.as_slice(), [f, DeviceMessage::Twist(t)] if *f == retract && is_zero(t)),
            "{kind:?} {replies:?}"
        );
        for seq in 3..6 {
            let r = s.pose(tilted(seq)).unwrap();
            assert!(r.others.is_empty(), "{kind:?}: {r:?}");
            assert_eq!(r.telemetry.map(|t| t.phase), Some(protocol::Phase::Retraction), "{r:?}");
            assert!(r.twist.w_ee == [0.0; 3] && r.twist.v_ee[0] == 0.0 && r.twist.v_ee[2] == 0.0, "axial: {r:?}");
            assert!(r.twist.v_ee[1] < 0.0, "outwards: {r:?}");
        }
        assert_eq!(s.wire.state().unwrap(), State::Running);
    }
}

#[test]
fn the_rcm_error_limit_trips_fault_with_the_estop_action() {
    let sup = Supervision {
        rcm_fault_limit_m: 1e-3,
        failsafe: protocol::Failsafe { rcm_error_limit: FailsafeAction::EStop, ..protocol::Failsafe::DEFAULT },
        ..Supervision::default()
    };
    for kind in LINKS {
        let mut s = open(kind, sup);
        let replies = trip_the_rcm_limit(&mut s);
        assert!(
            matches!(replies.as_slice(), [DeviceMessage::Failsafe { .. }, DeviceMessage::Fault { code: FaultCode::RcmErrorLimit }, DeviceMessage::Twist(t)] if is_zero(t)),
            "{kind:?} {replies:?}"
        );
        assert_eq!(s.wire.state().unwrap(), State::Fault);
    }
}

#[test]
fn free_running_uses_the_latest_pose_and_holds_when_it_is_old() {
    let sup = Supervision { mode: Mode::FreeRunning, pose_timeout_us: 150_000, ..Supervision::default() };
    let mut s = open(LinkKind::Serial, sup);
    s.wire.set_time(100_000);
    assert!(s.wire.exchange(&HostMessage::Pose(approach_pose(1, 100_000))).is_empty(), "no twist until the tick");
    s.wire.set_time(200_000);
    let replies = s.wire.tick();
    assert!(matches!(replies.first(), Some(DeviceMessage::Twist(t)) if t.seq == 1 && !is_zero(t)), "{replies:?}");
    s.wire.set_time(300_000);
    let replies = s.wire.tick();
    assert!(
        matches!(replies.as_slice(), [DeviceMessage::Twist(t), DeviceMessage::Held { reason: NackReason::StalePose }] if is_zero(t)),
        "older than 150 ms: hold, {replies:?}"
    );
    assert_eq!(s.wire.state().unwrap(), State::Hold);
}

/// Garbage and a corrupted frame on the wire get no answer and change nothing; the
/// next good pose is answered as usual.
#[test]
fn damaged_input_is_dropped_and_the_session_goes_on() {
    for kind in LINKS {
        let mut s = open(kind, Supervision::default());
        assert!(!is_zero(&s.pose(approach_pose(1, 100_000)).unwrap().twist));
        let garbage: Vec<u8> = (0..500u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8).collect();
        let mut frame = [0u8; protocol::HOST_FRAME_MAX];
        let n = protocol::encode(&HostMessage::Pose(approach_pose(2, 200_000)), &mut frame).unwrap();
        let mut corrupted = frame[..n].to_vec();
        corrupted[n / 2] ^= 0x04;
        assert!(s.wire.exchange_raw(&garbage).is_empty(), "{kind:?}");
        assert!(s.wire.exchange_raw(&corrupted).is_empty(), "{kind:?}");
        assert_eq!(s.wire.state().unwrap(), State::Running);
        let r = s.pose(approach_pose(2, 200_000)).unwrap();
        assert!(!is_zero(&r.twist));
        assert!(r.others.is_empty(), "{kind:?}: {:?}", r.others);
    }
}

/// The safety rule of the restart: no new approach once the tip is past R (after Stop,
/// EStop and Reset, a new configuration or path, or in Done), on every link.
#[test]
fn no_new_approach_once_the_tip_is_inside() {
    let sup = Supervision::default();
    // Another configuration than the one the session opened with (the same one again is
    // a retry, acknowledged without a change).
    let another = configure_message(&Config { lambda_per_s: 2.0, ..Config::default() }, &sup);
    for kind in LINKS {
        integration_tests::check_no_new_approach_from_inside(&mut open(kind, sup), &another);
        integration_tests::check_no_new_approach_from_done(&mut open(kind, sup));
    }
}

/// Retraction is the way out: from `Done`, `Retract` withdraws to the clearance, the
/// device reports `Retracted`, and `Start` then begins a new approach; on every link.
#[test]
fn retraction_lets_a_new_approach_begin() {
    for kind in LINKS {
        integration_tests::check_retraction_lets_a_new_approach_begin(&mut open(kind, Supervision::default()));
    }
}

/// `Retract` is refused where there is nothing to withdraw: stopped with the tip never
/// inside.
#[test]
fn retract_is_refused_with_nothing_to_withdraw() {
    let mut s = open(LinkKind::Serial, Supervision::default());
    s.request(&HostMessage::Stop, What::Stop).unwrap();
    assert_eq!(
        s.request(&HostMessage::Retract, What::Retract).map(|_| ()),
        Err(SessionError::Nack {
            what: What::Retract,
            reason: NackReason::WrongState { state: protocol::State::Armed }
        })
    );
}

/// Idempotent exchanges, for a host whose reply was lost: the same pose again gets the
/// very replies it got (not a new step, not a Hold); the same chunk, `PathCommit`,
/// `Configure` or `Start` again is acknowledged again and changes nothing. Anything else
/// in between, and the same pose is an old one again (refused, as before).
#[test]
fn a_repeated_request_is_answered_as_the_first() {
    for kind in LINKS {
        let mut s = Session::connect(kind).unwrap();
        let configure = HostMessage::Configure(configure_message(&Config::default(), &Supervision::default()));
        s.request(&HostMessage::Hello(HELLO), What::Hello).unwrap();
        s.request(&configure, What::Configure).unwrap();
        s.request(&configure, What::Configure).unwrap();
        let pts = straight_path(8);
        s.request(&HostMessage::PathBegin { points: 8 }, What::PathBegin).unwrap();
        for _ in 0..2 {
            s.request(&chunk(0, &pts[..4]), What::PathPoints).unwrap();
        }
        // A chunk that repeats the offset with other points is not a retry.
        let mut other = pts[..4].to_vec();
        other[3].x += 1e-4;
        assert_eq!(
            s.request(&chunk(0, &other), What::PathPoints).map(|_| ()),
            Err(SessionError::Nack { what: What::PathPoints, reason: NackReason::ChunkOutOfOrder { expected: 4 } })
        );
        s.upload(&pts).unwrap();
        let commit = HostMessage::PathCommit { crc: protocol::path_crc(pts.iter().map(|p| [p.x, p.y, p.z])) };
        s.request(&commit, What::PathCommit).unwrap();
        s.request(&configure, What::Configure).unwrap();
        assert_eq!(s.wire.state().unwrap(), State::Armed);
        assert_eq!(s.wire.committed_path().unwrap(), pts);
        s.request(&HostMessage::Start, What::Start).unwrap();
        s.request(&HostMessage::Start, What::Start).unwrap();
        assert_eq!(s.wire.state().unwrap(), State::Running);

        let first = s.wire.exchange(&HostMessage::Pose(approach_pose(1, 100_000)));
        assert!(matches!(first.as_slice(), [DeviceMessage::Telemetry(_), DeviceMessage::Twist(t)] if !is_zero(t)));
        for _ in 0..3 {
            assert_eq!(s.wire.exchange(&HostMessage::Pose(approach_pose(1, 100_000))), first, "{kind:?}");
            assert_eq!(s.wire.state().unwrap(), State::Running);
        }
        // The next pose is the next step, as if there had been no repeat.
        let second = s.pose(approach_pose(2, 200_000)).unwrap();
        assert!(!is_zero(&second.twist) && second.others.is_empty() && second.telemetry.is_some());
        // A repeat with other numbers, or after another message, is an old pose.
        let mut moved = approach_pose(2, 200_000);
        moved.position_m[0] += 1e-6;
        let r = s.pose(moved).unwrap();
        assert!(is_zero(&r.twist));
        assert_eq!(
            r.others,
            [DeviceMessage::Nack { what: What::Pose, reason: NackReason::SequenceNotIncreasing { last: 2 } }]
        );
        s.pose(approach_pose(3, 300_000)).unwrap();
        s.request(&HostMessage::Heartbeat, What::Heartbeat).unwrap();
        let r = s.pose(approach_pose(3, 300_000)).unwrap();
        assert!(is_zero(&r.twist) && s.wire.state() == Some(State::Hold), "{r:?}");
        // A latch in between: the cached twist is not replayed.
        let mut t = s.pose(approach_pose(4, 400_000)).unwrap();
        assert!(!is_zero(&t.twist));
        s.wire.exchange(&HostMessage::EStop);
        t = s.pose(approach_pose(4, 400_000)).unwrap();
        assert!(is_zero(&t.twist), "{t:?}");
        assert_eq!(t.others, [DeviceMessage::Nack { what: What::Pose, reason: NackReason::Latched }]);
    }
}

/// Free-running: the same pose twice is not a refused one (no `Nack`, no Hold).
#[test]
fn free_running_ignores_a_repeated_pose() {
    let sup = Supervision { mode: Mode::FreeRunning, ..Supervision::default() };
    for kind in LINKS {
        let mut s = open(kind, sup);
        s.wire.set_time(100_000);
        for _ in 0..3 {
            assert!(s.wire.exchange(&HostMessage::Pose(approach_pose(1, 100_000))).is_empty());
        }
        s.wire.set_time(200_000);
        let replies = s.wire.tick();
        assert!(matches!(replies.first(), Some(DeviceMessage::Twist(t)) if t.seq == 1 && !is_zero(t)), "{replies:?}");
        assert_eq!(s.wire.state().unwrap(), State::Running);
    }
}

/// Found by review: the first insertion step that trips the RCM limit still counts as
/// "the tip went in" (no new approach after `Reset`); a resumed run takes a restarted
/// host clock and refuses a `seq` at the top of the range; a cached reply is served
/// only while it is fresh; a repeated `Configure` in Done is a new configuration.
#[test]
fn review_findings_on_the_restart_and_the_cache() {
    let c = Config::default();
    // The tip 50 µm beside R: within the phase-switch tolerance (0.1 mm), so the step
    // switches to insertion, and its RCM error is above a 1 µm limit.
    let sup = Supervision { rcm_fault_limit_m: 1e-6, ..Supervision::default() };
    let mut s = open(LinkKind::Serial, sup);
    let mut beside = aligned_pose(1, 100_000, 0.0, 0.0);
    beside.position_m[0] += 5e-5;
    // Through the host's telemetry-waiting path too: a Fault is a complete answer.
    let r = s.pose_with_telemetry(beside).unwrap();
    let hold = DeviceMessage::Failsafe { trigger: protocol::Trigger::RcmErrorLimit, action: FailsafeAction::Hold };
    assert!(r.others.contains(&hold), "{r:?}");
    s.request(&HostMessage::Reset, What::Reset).unwrap();
    s.request(&HostMessage::Configure(configure_message(&Config { lambda_per_s: 2.0, ..c }, &sup)), What::Configure)
        .unwrap();
    assert_eq!(
        s.request(&HostMessage::Start, What::Start).map(|_| ()),
        Err(SessionError::Nack { what: What::Start, reason: NackReason::TipPastIncision })
    );

    // Resume: the host's clock restarted (t_us below the last), then a seq at the top.
    let mut s = open(LinkKind::Serial, Supervision::default());
    s.pose(aligned_pose(1, 5_000_000, 0.0, 0.0)).unwrap();
    s.pose(aligned_pose(2, 5_100_000, 1e-3, 0.0)).unwrap();
    s.request(&HostMessage::Stop, What::Stop).unwrap();
    s.request(&HostMessage::Start, What::Start).unwrap();
    let r = s.pose(aligned_pose(u32::MAX, 100_000, 1e-3, 0.0)).unwrap();
    assert_eq!(r.others, [DeviceMessage::Nack { what: What::Pose, reason: NackReason::SequenceJump { last: 2 } }]);
    let r = s.pose(aligned_pose(5_000, 100_000, 1e-3, 0.0)).unwrap();
    assert!(!is_zero(&r.twist) && r.others.is_empty(), "a restarted clock is taken after a resume: {r:?}");

    // The cache is served only within pose_timeout_us of the first answer.
    let sup = Supervision { pose_timeout_us: 50_000, ..Supervision::default() };
    let mut s = open(LinkKind::Serial, sup);
    s.wire.set_time(100_000);
    let first = s.wire.exchange(&HostMessage::Pose(approach_pose(1, 100_000)));
    s.wire.set_time(140_000);
    assert_eq!(s.wire.exchange(&HostMessage::Pose(approach_pose(1, 100_000))), first);
    s.wire.set_time(160_000);
    let late = s.wire.exchange(&HostMessage::Pose(approach_pose(1, 100_000)));
    assert!(
        late.contains(&DeviceMessage::Nack { what: What::Pose, reason: NackReason::SequenceNotIncreasing { last: 1 } })
    );

    // A repeated Configure in Done restarts the controller (Armed), as a new one would.
    let mut s = open(LinkKind::Serial, Supervision::default());
    integration_tests::check_no_new_approach_from_done(&mut s);
    s.request(&HostMessage::Configure(configure_message(&c, &Supervision::default())), What::Configure).unwrap();
    assert_eq!(s.wire.state(), Some(State::Armed));
}

/// Found by fuzzing (`fuzz/artifacts/known/app_session-free_running_pose_before_hello`):
/// after a failed `Hello`, a free-running pose got `Nack(NoHello)` and a twist; a refused
/// free-running pose gets its `Nack` alone.
#[test]
fn a_free_running_pose_before_hello_gets_its_nack_alone() {
    let mut s = open(LinkKind::Serial, Supervision { mode: Mode::FreeRunning, ..Supervision::default() });
    let bad = Hello { protocol_version: PROTOCOL_VERSION + 1, ..HELLO };
    let _ = s.wire.exchange(&HostMessage::Hello(bad));
    let replies = s.wire.exchange(&HostMessage::Pose(approach_pose(1, 100_000)));
    assert_eq!(replies, [DeviceMessage::Nack { what: What::Pose, reason: NackReason::NoHello }]);
}

/// `Stop` during insertion pauses (`Paused`). With a fixed R the robot holds still: a
/// pose gets a zero twist and `WrongState { Paused }`, and `Start` resumes. With a
/// moving R (observed moving at 1 mm/s along x, the tool translating with it) the
/// poses are stepped: the arc length stays where it was, the state is `Paused` in the
/// telemetry, and the twist is R's velocity fed forward (in the E frame, ~1 mm/s, no
/// rotation to speak of); `Start` resumes the insertion from there. At the end of the
/// path (`Done`) the tool is carried with R the same way.
#[test]
fn stop_during_insertion_pauses_and_a_moving_r_keeps_being_followed() {
    let sup = Supervision::default();
    for kind in LINKS {
        let mut s = open(kind, sup);
        for seq in 1..4u32 {
            s.pose(aligned_pose(seq, u64::from(seq) * 100_000, -5e-5 + seq as f32 * 1e-4, 0.0)).unwrap();
        }
        s.request(&HostMessage::Stop, What::Stop).unwrap();
        assert_eq!(s.wire.state().unwrap(), State::Paused, "{kind:?}");
        let r = s.pose(aligned_pose(4, 400_000, 3e-4, 0.0)).unwrap();
        assert!(is_zero(&r.twist), "{r:?}");
        assert_eq!(
            r.others,
            vec![DeviceMessage::Nack { what: What::Pose, reason: NackReason::WrongState { state: State::Paused } }]
        );
        s.request(&HostMessage::Start, What::Start).unwrap();
        let r = s.pose(aligned_pose(5, 500_000, 3e-4, 0.0)).unwrap();
        assert!(r.others.is_empty() && !is_zero(&r.twist), "{r:?}");
        assert_eq!(r.telemetry.map(|t| (t.phase, t.state)), Some((protocol::Phase::Insertion, State::Running)));
    }

    let moving = Config { incision: Some(controller_core::IncisionConfig::DEFAULT), ..Config::default() };
    let r0 = moving.incision_point_world_m;
    let v_r = Vector3::new(1e-3f32, 0.0, 0.0);
    let pose_with_r = |seq: u32, depth: f32| {
        let t_us = u64::from(seq) * 100_000;
        let shift = v_r * (t_us as f32 * 1e-6);
        let mut p = aligned_pose(seq, t_us, depth, 0.0);
        p.position_m = (Vector3::from(p.position_m) + shift).into();
        p.incision = Some(protocol::IncisionMsg { position_m: (r0 + shift).into(), age_us: 0 });
        p
    };
    for kind in LINKS {
        let mut s = Session::connect(kind).unwrap();
        s.open(&configure_message(&moving, &sup), &straight_path(40)).unwrap();
        // The tip at R (insertion begins), then 0.1 mm in, translating with R.
        for seq in 1..=30u32 {
            let r = s.pose(pose_with_r(seq, if seq == 1 { -5e-5 } else { 1e-4 })).unwrap();
            assert!(r.others.is_empty(), "{kind:?} {seq}: {r:?}");
        }
        s.request(&HostMessage::Stop, What::Stop).unwrap();
        assert_eq!(s.wire.state().unwrap(), State::Paused, "{kind:?}");
        let mut arcs = Vec::new();
        for seq in 31..=40u32 {
            let r = s.pose(pose_with_r(seq, 1e-4)).unwrap();
            assert!(r.others.is_empty(), "{kind:?} {seq}: {r:?}");
            let t = r.telemetry.expect("telemetry");
            assert_eq!((t.phase, t.state), (protocol::Phase::Insertion, State::Paused));
            arcs.push(t.s);
            let speed = Vector3::from(r.twist.v_ee).norm();
            assert!((speed - 1e-3).abs() < 2e-4, "{kind:?} {seq}: carried at {speed} m/s: {r:?}");
            assert!(Vector3::from(r.twist.w_ee).norm() < 1e-3, "{r:?}");
        }
        assert!(arcs.iter().all(|a| (a - arcs[0]).abs() < 1e-5), "no progress: {arcs:?}");
        s.request(&HostMessage::Start, What::Start).unwrap();
        let r = s.pose(pose_with_r(41, 1e-4)).unwrap();
        assert!(r.others.is_empty(), "{r:?}");
        assert_eq!(r.telemetry.map(|t| (t.phase, t.state)), Some((protocol::Phase::Insertion, State::Running)));
        // On to the end of the path (19.5 mm, in steps the window follows): in Done the
        // tool is still carried with R.
        let mut seq = 41;
        let mut depth = 1e-4;
        while s.wire.state().unwrap() != State::Done {
            assert!(seq < 120, "{kind:?}: the end not reached");
            seq += 1;
            depth += 4e-4;
            s.pose(pose_with_r(seq, depth)).unwrap();
        }
        for _ in 0..5 {
            seq += 1;
            let r = s.pose(pose_with_r(seq, depth)).unwrap();
            assert_eq!(r.telemetry.map(|t| (t.phase, t.state)), Some((protocol::Phase::Done, State::Done)), "{r:?}");
            let speed = Vector3::from(r.twist.v_ee).norm();
            assert!((speed - 1e-3).abs() < 2e-4 && r.twist.w_ee == [0.0; 3], "{kind:?}: carried at {speed} m/s: {r:?}");
        }
    }
}
