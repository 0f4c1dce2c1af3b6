//! The authenticated link, against the real firmware on every link: forged, replayed,
//! reordered, wrong-key, unsigned and truncated frames are refused in every state, with
//! one `Nack` and no other effect; an `EStop` is taken in every state in any envelope.

use controller_core::Config;
use host_sim::scenarios::scenario::paper_initial_pose;
use integration_tests::straight_path;
use protocol::auth::SealedHost;
use protocol::{
    Authenticator, DeviceMessage, HELLO, HostFrame, HostMessage, LinkKey, NackReason, PoseMsg, State, What,
};
use rcm_host::session::{DeviceClock, LinkKind, Session, Supervision, configure_message};

const LINKS: [LinkKind; 3] = [LinkKind::Serial, LinkKind::Can, LinkKind::CanFd];

fn pose(seq: u32) -> PoseMsg {
    let (position_m, orientation_wxyz) =
        paper_initial_pose(&Config::default().incision_point_world_m.cast()).measured_raw();
    PoseMsg { seq, t_us: u64::from(seq) * 100_000, age_us: 0, position_m, orientation_wxyz, incision: None }
}

/// A session with a known key, driven into `state`; the next pose's `seq`.
fn session_in(kind: LinkKind, state: State, key: &LinkKey) -> (Session, u32) {
    let mut s = Session::connect_with_key(kind, DeviceClock::default(), Some(key.clone())).unwrap();
    if state == State::Idle {
        // One authenticated frame (refused: no Hello yet) gives the device the host's
        // counter. (A freshly booted device takes the first counter it is given: see
        // docs/PROTOCOL.md.)
        let r = s.wire.exchange(&HostMessage::Heartbeat);
        assert_eq!(r, [DeviceMessage::Nack { what: What::Heartbeat, reason: NackReason::NoHello }]);
        return (s, 1);
    }
    // A silent link latches Fault at once (the failsafe action EStop, no escalation
    // delay), to reach that state.
    let failsafe = protocol::Failsafe {
        link_silent: protocol::FailsafeAction::EStop,
        link_escalate_after_us: 0,
        ..protocol::Failsafe::DEFAULT
    };
    let sup = Supervision { pose_timeout_us: 50_000, failsafe, ..Supervision::default() };
    s.request(&HostMessage::Hello(HELLO), What::Hello).unwrap();
    s.request(&HostMessage::Configure(configure_message(&Config::default(), &sup)), What::Configure).unwrap();
    if state == State::Configured {
        return (s, 1);
    }
    s.upload(&straight_path(40)).unwrap();
    if state == State::Armed {
        return (s, 1);
    }
    s.request(&HostMessage::Start, What::Start).unwrap();
    if state == State::Done {
        integration_tests::check_no_new_approach_from_done(&mut s);
        return (s, 1_000);
    }
    s.pose(pose(1)).unwrap();
    match state {
        State::Running => {}
        State::Hold => {
            s.pose(PoseMsg { age_us: 60_000, ..pose(2) }).unwrap();
        }
        State::Fault => {
            // Silent for longer than the link timeout (1 s).
            s.wire.set_time(3_000_000);
            s.wire.tick();
        }
        State::EStop => {
            s.request(&HostMessage::EStop, What::EStop).unwrap();
        }
        _ => unreachable!(),
    }
    (s, 3)
}

/// The frame is refused with exactly one `Nack` naming it, and nothing else happens.
fn refused(s: &mut Session, frame: &HostFrame, reason: fn(&NackReason) -> bool, label: &str) {
    let before = s.wire.state();
    let replies = s.wire.exchange_frame(frame);
    let what = frame.message().what();
    assert!(
        matches!(replies.as_slice(), [DeviceMessage::Nack { what: w, reason: r }] if *w == what && reason(r)),
        "{label}: {replies:?}"
    );
    assert_eq!(s.wire.state(), before, "{label}: the state changed");
}

#[test]
fn every_unauthenticated_frame_is_refused_in_every_state() {
    let states = [
        State::Idle,
        State::Configured,
        State::Armed,
        State::Running,
        State::Hold,
        State::Done,
        State::Fault,
        State::EStop,
    ];
    let unauthenticated = |r: &NackReason| *r == NackReason::Unauthenticated;
    let replayed = |r: &NackReason| matches!(r, NackReason::Replayed { .. });
    for kind in LINKS {
        for state in states {
            let key = rcm_host::keys::random_key();
            let (mut s, seq) = session_in(kind, state, &key);
            assert_eq!(s.wire.state(), Some(state), "{kind:?}");
            let label = |what: &str| format!("{kind:?} in {state:?}: {what}");
            let configure = HostMessage::Configure(configure_message(&Config::default(), &Supervision::default()));
            let attacks = [
                HostMessage::Hello(HELLO),
                configure,
                HostMessage::PathBegin { points: 8 },
                HostMessage::Start,
                HostMessage::Reset,
                HostMessage::Stop,
                HostMessage::Pose(pose(seq)),
            ];
            // The attacker's own key, and the right key with counters from long ago.
            let mut stranger = Authenticator::new(Some(rcm_host::keys::random_key()), u64::MAX / 2);
            let mut old = Authenticator::new(Some(key.clone()), 1);
            for m in attacks {
                refused(&mut s, &HostFrame::Plain(m), unauthenticated, &label("unsigned"));
                refused(&mut s, &stranger.seal_host(m), unauthenticated, &label("another key"));
                refused(&mut s, &old.seal_host(m), replayed, &label("replayed"));
                // The right key, the tag broken, or another message under a good tag.
                let mut genuine = Authenticator::new(Some(key.clone()), u64::MAX / 2);
                let HostFrame::Sealed(good) = genuine.seal_host(m) else { panic!("sealed") };
                let mut forged = good;
                forged.tag[3] ^= 0x40;
                refused(&mut s, &HostFrame::Sealed(forged), unauthenticated, &label("forged tag"));
                let swapped = SealedHost { message: HostMessage::Reset, ..good };
                if m != HostMessage::Reset {
                    refused(&mut s, &HostFrame::Sealed(swapped), unauthenticated, &label("another message"));
                }
            }
            // Truncated (the tag cut short, the frame's CRC recomputed): not a message;
            // dropped by the decoder, no reply, no effect.
            let mut genuine = Authenticator::new(Some(key.clone()), u64::MAX / 2);
            let frame = genuine.seal_host(HostMessage::Start);
            let mut bytes = [0u8; 128];
            let body = postcard::to_slice(&frame, &mut bytes).unwrap().to_vec();
            let mut framed = [0u8; protocol::HOST_FRAME_MAX];
            let n = protocol::encode(&TruncatedFrame(&body[..body.len() - 3]), &mut framed).unwrap();
            let before = s.wire.state();
            if kind == LinkKind::Serial {
                assert!(s.wire.exchange_raw(&framed[..n]).is_empty(), "{}", label("truncated"));
            }
            assert_eq!(s.wire.state(), before);
            // And the session's own host is still served: its counter is above all that.
            assert!(s.request(&HostMessage::Heartbeat, What::Heartbeat).is_ok() || state == State::Idle);
            // Anyone may stop the robot, in every state, in any envelope: a replayed
            // sealed EStop, one under another key, an unsigned one.
            let frames = [
                old.seal_host(HostMessage::EStop),
                stranger.seal_host(HostMessage::EStop),
                HostFrame::Plain(HostMessage::EStop),
            ];
            for frame in frames {
                let replies = s.wire.exchange_frame(&frame);
                assert!(
                    matches!(replies.as_slice(), [DeviceMessage::Twist(t), DeviceMessage::Ack { what: What::EStop }]
                        if t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0)),
                    "{}: {replies:?}",
                    label("EStop")
                );
                assert_eq!(s.wire.state(), Some(State::EStop), "{}", label("EStop"));
            }
        }
    }
}

/// Raw postcard bytes, framed as they are (to build a truncated envelope).
struct TruncatedFrame<'a>(&'a [u8]);

impl serde::Serialize for TruncatedFrame<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(self.0.len())?;
        for b in self.0 {
            t.serialize_element(b)?;
        }
        t.end()
    }
}

/// Two frames of one key delivered in the wrong order: the later one is taken, the
/// earlier one is then a replay; a host whose counter fell behind goes above the
/// device's on its authentic `Nack(Replayed)`.
#[test]
fn reordered_frames_are_refused() {
    for kind in LINKS {
        let key = rcm_host::keys::random_key();
        let (mut s, _) = session_in(kind, State::Armed, &key);
        let mut ahead = Authenticator::new(Some(key.clone()), u64::MAX / 2);
        let first = ahead.seal_host(HostMessage::Heartbeat);
        let second = ahead.seal_host(HostMessage::Heartbeat);
        assert_eq!(s.wire.exchange_frame(&second), [DeviceMessage::Ack { what: What::Heartbeat }]);
        let replies = s.wire.exchange_frame(&first);
        assert!(
            matches!(replies.as_slice(), [DeviceMessage::Nack { reason: NackReason::Replayed { .. }, .. }]),
            "{replies:?}"
        );
        // The device's `Nack(Replayed { last_counter })` is authentic: the session's host,
        // whose counter is now below what the device took, goes above it, and its next
        // request is served.
        let replies = s.wire.exchange(&HostMessage::Start);
        assert_eq!(replies, [DeviceMessage::Ack { what: What::Start }]);
        assert_eq!(s.wire.state(), Some(State::Running));
    }
}

/// A forged `Twist` never reaches the host's session: replies are authenticated too.
#[test]
fn the_host_drops_a_forged_twist() {
    let key = rcm_host::keys::random_key();
    let mut host = rcm_host::keys::HostAuth::new(key.clone());
    let twist = DeviceMessage::Twist(protocol::TwistMsg { seq: 1, t_us: 0, v_ee: [0.05, 0.0, 0.0], w_ee: [0.0; 3] });
    assert_eq!(host.open(&protocol::DeviceFrame::Plain(twist)), None);
    let mut stranger = Authenticator::new(Some(rcm_host::keys::random_key()), 1);
    assert_eq!(host.open(&stranger.seal_device(twist)), None);
    let mut device = Authenticator::new(Some(key), 1);
    let genuine = device.seal_device(twist);
    assert_eq!(host.open(&genuine), Some(twist));
    assert_eq!(host.open(&genuine), None, "a replayed twist");
    assert_eq!(host.refused, 3);
}
