//! What `docs/PROTOCOL.md` states about the device's behaviour, each statement pinned
//! against the real firmware: every reply here is decoded from the bytes the firmware
//! wrote on the in-memory serial link, in the order it wrote them.

use controller_core::Config;
use host_sim::scenarios::scenario::paper_initial_pose;
use integration_tests::straight_path;
use protocol::{DeviceMessage, HELLO, HostMessage, NackReason, Phase, PoseMsg, State, StatusMsg, TwistMsg, What};
use rcm_host::session::{LinkKind, Session, Supervision, configure_message};

fn pose(seq: u32, t_us: u64) -> PoseMsg {
    let (position_m, orientation_wxyz) =
        paper_initial_pose(&Config::default().incision_point_world_m.cast()).measured_raw();
    PoseMsg { seq, t_us, age_us: 0, position_m, orientation_wxyz, incision: None }
}

fn running(sup: Supervision) -> Session {
    let mut s = Session::connect(LinkKind::Serial).unwrap();
    s.open(&configure_message(&Config::default(), &sup), &straight_path(40)).unwrap();
    s
}

fn is_zero(t: &TwistMsg) -> bool {
    t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0)
}

/// PROTOCOL.md, "A session", 6: the `Telemetry` of a step, and the `Nack` of a refused
/// pose, come *before* its `Twist`, which is always the last reply to a `Pose`.
#[test]
fn telemetry_and_nack_come_before_the_twist() {
    let mut s = running(Supervision::default());
    s.wire.set_time(100_000);
    let replies = s.wire.exchange(&HostMessage::Pose(pose(1, 100_000)));
    assert!(
        matches!(replies.as_slice(), [DeviceMessage::Telemetry(m), DeviceMessage::Twist(t)] if m.seq == 1 && t.seq == 1),
        "{replies:?}"
    );
    // A refused pose (a non-unit quaternion): its Nack, then the zero twist.
    s.wire.set_time(200_000);
    let bad = PoseMsg { orientation_wxyz: [0.9, 0.0, 0.0, 0.0], ..pose(2, 200_000) };
    let replies = s.wire.exchange(&HostMessage::Pose(bad));
    assert!(
        matches!(replies.as_slice(), [DeviceMessage::Nack { what: What::Pose, reason: NackReason::NotUnitQuaternion }, DeviceMessage::Twist(t)] if t.seq == 2 && is_zero(t)),
        "{replies:?}"
    );
}

/// "Unsolicited zero twists": `EStop` and `Stop` each send a zero `Twist` before their
/// `Ack`, carrying the last *accepted* pose's `seq` (0 before any) and the device's own
/// clock as `t_us`, so a host that matches `Twist.seq` to its `Pose` never takes one for
/// the answer to a later pose.
#[test]
fn unsolicited_zero_twists_carry_the_last_accepted_seq_and_the_device_clock() {
    let mut s = running(Supervision::default());
    // Running, no pose yet: seq 0.
    s.wire.set_time(5_000);
    let replies = s.wire.exchange(&HostMessage::Stop);
    assert!(
        matches!(replies.as_slice(), [DeviceMessage::Twist(t), DeviceMessage::Ack { what: What::Stop }] if t.seq == 0 && t.t_us == 5_000 && is_zero(t)),
        "{replies:?}"
    );
    s.request(&HostMessage::Start, What::Start).unwrap();
    for (seq, t) in [(1u32, 100_000u64), (2, 200_000)] {
        s.wire.set_time(t);
        s.pose(pose(seq, t)).unwrap();
    }
    // A refused pose does not count: the EStop's twist names seq 2, not 3.
    s.wire.set_time(300_000);
    let _ = s.wire.exchange(&HostMessage::Pose(PoseMsg { position_m: [f32::NAN; 3], ..pose(3, 300_000) }));
    s.wire.set_time(345_678);
    let replies = s.wire.exchange(&HostMessage::EStop);
    assert!(
        matches!(replies.as_slice(), [DeviceMessage::Twist(t), DeviceMessage::Ack { what: What::EStop }] if t.seq == 2 && t.t_us == 345_678 && is_zero(t)),
        "{replies:?}"
    );
}

/// "Sequence rules": a refused pose does not use up its `seq` (the same `seq` may come
/// again, valid), and `SequenceNotIncreasing { last }` names the last *accepted* one.
#[test]
fn a_refused_pose_does_not_use_up_its_seq() {
    let mut s = running(Supervision::default());
    s.wire.set_time(100_000);
    s.pose(pose(1, 100_000)).unwrap();
    s.wire.set_time(200_000);
    let nan = PoseMsg { position_m: [f32::NAN; 3], ..pose(5, 200_000) };
    let replies = s.wire.exchange(&HostMessage::Pose(nan));
    assert!(
        matches!(replies.first(), Some(DeviceMessage::Nack { reason: NackReason::NonFinitePose, .. })),
        "{replies:?}"
    );
    // The same seq, now valid: accepted.
    let replies = s.wire.exchange(&HostMessage::Pose(pose(5, 200_000)));
    assert!(matches!(replies.last(), Some(DeviceMessage::Twist(t)) if t.seq == 5 && !is_zero(t)), "{replies:?}");
    // An old one: refused, naming 5.
    s.wire.set_time(300_000);
    let replies = s.wire.exchange(&HostMessage::Pose(pose(4, 300_000)));
    assert!(
        matches!(
            replies.first(),
            Some(DeviceMessage::Nack { reason: NackReason::SequenceNotIncreasing { last: 5 }, .. })
        ),
        "{replies:?}"
    );
}

/// "Reset": it clears a latch and returns to the state the device rests in (Armed with a
/// committed path, Configured with a configuration only, Idle with neither); with no
/// latch it changes nothing and is acknowledged. An `EStop` before `Hello` stays latched
/// after a good `Hello`: `Configure` is refused with `Latched` until `Reset`.
#[test]
fn reset_returns_to_the_rest_state_and_an_early_estop_stays_latched() {
    // EStop before Hello.
    let mut s = Session::connect(LinkKind::Serial).unwrap();
    assert!(s.wire.exchange(&HostMessage::EStop).iter().any(|m| matches!(m, DeviceMessage::Ack { what: What::EStop })));
    s.request(&HostMessage::Hello(HELLO), What::Hello).unwrap();
    let configure = configure_message(&Config::default(), &Supervision::default());
    let replies = s.wire.exchange(&HostMessage::Configure(configure));
    assert!(
        matches!(replies.as_slice(), [DeviceMessage::Nack { what: What::Configure, reason: NackReason::Latched }]),
        "{replies:?}"
    );
    // Reset from an EStop in Idle: back to Idle, not Armed.
    s.request(&HostMessage::Reset, What::Reset).unwrap();
    assert_eq!(s.wire.state(), Some(State::Idle));
    // Reset with no latch: a no-op, acknowledged.
    s.request(&HostMessage::Reset, What::Reset).unwrap();
    assert_eq!(s.wire.state(), Some(State::Idle));
    // Configured, then EStop, Reset: Configured.
    s.request(&HostMessage::Configure(configure), What::Configure).unwrap();
    let _ = s.wire.exchange(&HostMessage::EStop);
    s.request(&HostMessage::Reset, What::Reset).unwrap();
    assert_eq!(s.wire.state(), Some(State::Configured));
    // With a path: Armed.
    s.upload(&straight_path(40)).unwrap();
    let _ = s.wire.exchange(&HostMessage::EStop);
    s.request(&HostMessage::Reset, What::Reset).unwrap();
    assert_eq!(s.wire.state(), Some(State::Armed));
}

/// "Telemetry": one message every `telemetry_every` control steps, counted from `Start`,
/// with the `seq` (a `u32`) of the pose whose step it reports.
#[test]
fn telemetry_every_n_steps_counted_from_start() {
    let mut s = running(Supervision { telemetry_every: 3, ..Supervision::default() });
    let mut with = Vec::new();
    for seq in 1..=7u32 {
        let t = u64::from(seq) * 100_000;
        s.wire.set_time(t);
        let replies = s.wire.exchange(&HostMessage::Pose(pose(seq, t)));
        if let Some(DeviceMessage::Telemetry(m)) = replies.first() {
            assert_eq!(m.seq, seq);
            with.push(seq);
        }
    }
    assert_eq!(with, [3, 6]);
}

/// The defaults the document suggests are the firmware's (`Supervision::default`).
#[test]
fn the_documented_defaults_are_the_firmwares() {
    let d = Supervision::default();
    assert_eq!(
        (d.rcm_fault_limit_m, d.pose_timeout_us, d.link_timeout_us, d.telemetry_every),
        (1e-3, 1_000_000, 1_000_000, 1)
    );
    let f = d.failsafe;
    assert_eq!((f.tracking_lost_after_us, f.link_escalate_after_us), (500_000, 2_000_000));
}

/// "What state the device is in", on demand: `GetStatus` is refused with `NoHello` before
/// the handshake, then answered `Status` (its only reply) in every state, latched or not,
/// and changes nothing: the same state, and the pose sequence goes on.
#[test]
fn get_status_answers_in_every_state_and_changes_nothing() {
    let status = |s: &mut Session| s.wire.exchange(&HostMessage::GetStatus);
    let mut s = Session::connect(LinkKind::Serial).unwrap();
    assert_eq!(status(&mut s), [DeviceMessage::Nack { what: What::GetStatus, reason: NackReason::NoHello }]);
    s.request(&HostMessage::Hello(HELLO), What::Hello).unwrap();
    let named = |s: &mut Session, state: State, last_seq: u32| {
        let replies = status(s);
        assert!(
            matches!(replies.as_slice(), [DeviceMessage::Status(m)] if m.state == state && m.phase == Phase::Approach
                && !m.tip_inside && m.last_seq == last_seq),
            "{state:?}: {replies:?}"
        );
        assert_eq!(s.wire.state(), Some(state), "unchanged");
    };
    named(&mut s, State::Idle, 0);
    let sup = Supervision::default();
    s.request(&HostMessage::Configure(configure_message(&Config::default(), &sup)), What::Configure).unwrap();
    named(&mut s, State::Configured, 0);
    s.upload(&straight_path(40)).unwrap();
    named(&mut s, State::Armed, 0);
    s.request(&HostMessage::Start, What::Start).unwrap();
    named(&mut s, State::Running, 0);
    for seq in 1..=2u32 {
        let t = u64::from(seq) * 100_000;
        s.pose(pose(seq, t)).unwrap();
        named(&mut s, State::Running, seq);
    }
    // The sequence goes on after it: pose 3 is a step, not a retry or a refusal.
    let r = s.pose(pose(3, 300_000)).unwrap();
    assert!(r.telemetry.is_some() && !is_zero(&r.twist), "{r:?}");
    let _ = s.wire.exchange(&HostMessage::EStop);
    named(&mut s, State::EStop, 3);
    assert_eq!(s.status().map(|m| m.state), Ok(State::EStop));
}

/// "What state the device is in", every period: at rest with a fixed R no step runs and
/// no telemetry comes, so each pose gets a `Status` and then its zero twist. A host that
/// asked for telemetry every 1,000 steps, and so missed the step that reached the end,
/// sees `Done` on the next pose.
#[test]
fn at_rest_each_pose_names_the_state_before_its_zero_twist() {
    let mut s = running(Supervision { telemetry_every: 1_000, ..Supervision::default() });
    let mut seq = 0u32;
    let replies = loop {
        seq += 1;
        let t = u64::from(seq) * 100_000;
        s.wire.set_time(t);
        let replies =
            s.wire.exchange(&HostMessage::Pose(integration_tests::aligned_pose(seq, t, (seq - 1) as f32 * 4e-4, 0.0)));
        assert!(!replies.iter().any(|m| matches!(m, DeviceMessage::Telemetry(_))), "{replies:?}");
        if seq > 1 && matches!(replies.last(), Some(DeviceMessage::Twist(t)) if is_zero(t)) || seq == 100 {
            break replies;
        }
    };
    assert_eq!(s.wire.state(), Some(State::Done));
    // The step that reached the end: its zero twist alone (no telemetry was due).
    assert!(matches!(replies.as_slice(), [DeviceMessage::Twist(_)]), "{replies:?}");
    // The next pose: the state, then the zero twist.
    seq += 1;
    s.wire.set_time(u64::from(seq) * 100_000);
    let replies = s.wire.exchange(&HostMessage::Pose(pose(seq, u64::from(seq) * 100_000)));
    // (A pose at rest is not checked or used: `last_seq` stays the end's.)
    let done = StatusMsg { state: State::Done, phase: Phase::Done, tip_inside: true, last_seq: seq - 1 };
    assert!(
        matches!(replies.as_slice(), [DeviceMessage::Status(m), DeviceMessage::Twist(t)] if *m == done && is_zero(t) && t.seq == seq),
        "{replies:?}"
    );
}
