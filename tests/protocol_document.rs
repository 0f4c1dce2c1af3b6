//! What `docs/PROTOCOL.md` states about the device's behaviour, each statement pinned
//! against the real firmware: every reply here is decoded from the bytes the firmware
//! wrote on the in-memory serial link, in the order it wrote them.

use controller_core::Config;
use host_sim::scenarios::scenario::paper_initial_pose;
use integration_tests::straight_path;
use protocol::{DeviceMessage, HELLO, HostMessage, NackReason, PoseMsg, State, TwistMsg, What};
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
