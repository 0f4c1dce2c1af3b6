//! The authenticated envelopes: what opens and what never does.

use protocol::auth::{SealedDevice, SealedHost, TAG_LEN};
use protocol::{
    AuthError, Authenticator, DeviceFrame, DeviceMessage, HELLO, HostFrame, HostMessage, KeyError, LinkKey, What,
};

fn key(byte: u8) -> LinkKey {
    LinkKey::from_bytes([byte; 32]).unwrap()
}

fn pair() -> (Authenticator, Authenticator) {
    (Authenticator::new(Some(key(7)), 1_000), Authenticator::new(Some(key(7)), 1))
}

#[test]
fn sealed_messages_open_once_and_in_order() {
    let (mut host, mut device) = pair();
    let a = host.seal_host(HostMessage::Hello(HELLO));
    let b = host.seal_host(HostMessage::Start);
    assert_eq!(device.open_host(&a), Ok(HostMessage::Hello(HELLO)));
    assert_eq!(device.open_host(&b), Ok(HostMessage::Start));
    // Replayed, or reordered: refused, naming the last counter taken.
    assert_eq!(device.open_host(&b), Err(AuthError::Replayed { last: 1_001 }));
    assert_eq!(device.open_host(&a), Err(AuthError::Replayed { last: 1_001 }));
    // The next one still opens: a refusal changes nothing.
    assert_eq!(device.open_host(&host.seal_host(HostMessage::Stop)), Ok(HostMessage::Stop));
}

#[test]
fn forged_truncated_wrong_key_and_unsigned_frames_never_open() {
    let (mut host, mut device) = pair();
    let HostFrame::Sealed(good) = host.seal_host(HostMessage::Start) else { panic!("sealed") };
    // Every single bit of the tag, and the message or counter changed under it.
    for i in 0..TAG_LEN * 8 {
        let mut t = good;
        t.tag[i / 8] ^= 1 << (i % 8);
        assert_eq!(device.open_host(&HostFrame::Sealed(t)), Err(AuthError::Unauthenticated), "bit {i}");
    }
    let other = SealedHost { message: HostMessage::Reset, ..good };
    assert_eq!(device.open_host(&HostFrame::Sealed(other)), Err(AuthError::Unauthenticated));
    let later = SealedHost { counter: good.counter + 1, ..good };
    assert_eq!(device.open_host(&HostFrame::Sealed(later)), Err(AuthError::Unauthenticated));
    // Another key.
    let mut stranger = Authenticator::new(Some(key(8)), 5_000);
    assert_eq!(device.open_host(&stranger.seal_host(HostMessage::Start)), Err(AuthError::Unauthenticated));
    // Unsigned: only EStop.
    assert_eq!(device.open_host(&HostFrame::Plain(HostMessage::Start)), Err(AuthError::Unauthenticated));
    assert_eq!(device.open_host(&HostFrame::Plain(HostMessage::EStop)), Ok(HostMessage::EStop));
    // After all that, the genuine frame still opens.
    assert_eq!(device.open_host(&HostFrame::Sealed(good)), Ok(HostMessage::Start));
}

#[test]
fn a_frame_is_never_taken_in_the_other_direction() {
    // `PathBegin { points: 3 }` and `Ack { what: <variant 3> }` are the same two bytes
    // of postcard. Reflected with its counter and tag as a device frame, the host's own
    // message must not open as the device's: the tag covers the direction.
    let host_message = HostMessage::PathBegin { points: 3 };
    let what: What = postcard::from_bytes(&[3]).unwrap();
    let device_message = DeviceMessage::Ack { what };
    let mut buf = [0u8; 16];
    assert_eq!(
        postcard::to_slice(&host_message, &mut buf).unwrap().to_vec(),
        postcard::to_slice(&device_message, &mut [0u8; 16]).unwrap().to_vec()
    );
    let (mut host, _) = pair();
    let HostFrame::Sealed(h) = host.seal_host(host_message) else { panic!("sealed") };
    let reflected = DeviceFrame::Sealed(SealedDevice { counter: h.counter, message: device_message, tag: h.tag });
    let mut other_host = Authenticator::new(Some(key(7)), 1);
    assert_eq!(other_host.open_device(&reflected), Err(AuthError::Unauthenticated));
}

#[test]
fn plain_device_frames_and_a_forged_twist_are_refused_on_the_host() {
    let (mut host, mut device) = pair();
    let twist = DeviceMessage::Twist(protocol::TwistMsg { seq: 1, t_us: 0, v_ee: [0.1; 3], w_ee: [0.0; 3] });
    assert_eq!(host.open_device(&DeviceFrame::Plain(twist)), Err(AuthError::Unauthenticated));
    let DeviceFrame::Sealed(mut forged) = device.seal_device(twist) else { panic!("sealed") };
    forged.tag[0] ^= 1;
    assert_eq!(host.open_device(&DeviceFrame::Sealed(forged)), Err(AuthError::Unauthenticated));
    // A reboot: the device counts from 1 again, and its `Ready` says so.
    assert!(host.open_device(&device.seal_device(twist)).is_ok());
    let mut rebooted = Authenticator::new(Some(key(7)), 1);
    assert!(host.open_device(&rebooted.seal_device(DeviceMessage::Ready(HELLO))).is_ok());
    assert!(host.open_device(&rebooted.seal_device(twist)).is_ok());
}

#[test]
fn a_device_without_a_key_takes_only_estop() {
    let mut device = Authenticator::new(None, 1);
    let (mut host, _) = pair();
    assert_eq!(device.open_host(&host.seal_host(HostMessage::Start)), Err(AuthError::NoKey));
    assert_eq!(device.open_host(&HostFrame::Plain(HostMessage::Start)), Err(AuthError::NoKey));
    assert_eq!(device.open_host(&HostFrame::Plain(HostMessage::EStop)), Ok(HostMessage::EStop));
    assert!(matches!(device.seal_device(DeviceMessage::Ready(HELLO)), DeviceFrame::Plain(_)));
}

#[test]
fn keys_are_64_hex_characters_and_never_a_blank_page() {
    let hex = "000102030405060708090a0b0c0d0e0f101112131415161718191A1B1C1D1E1F\n";
    let k = LinkKey::from_hex(hex).unwrap();
    assert_eq!(k.bytes()[31], 0x1f);
    assert_eq!(format!("{k:?}"), "LinkKey(..)", "never printed");
    assert_eq!(LinkKey::from_hex(&hex[..62]), Err(KeyError::NotHex));
    assert_eq!(LinkKey::from_hex(&hex.replace('0', "g")), Err(KeyError::NotHex));
    assert_eq!(LinkKey::from_hex(&"00".repeat(32)), Err(KeyError::Blank));
    assert_eq!(LinkKey::from_hex(&"ff".repeat(32)), Err(KeyError::Blank));
}

/// The wire form of the one frame anyone may send, as docs/PROTOCOL.md gives it.
#[test]
fn the_plain_estop_frame() {
    let mut buf = [0u8; protocol::HOST_FRAME_MAX];
    let n = protocol::encode(&HostFrame::Plain(HostMessage::EStop), &mut buf).unwrap();
    let hex: Vec<String> = buf[..n].iter().map(|b| format!("{b:02x}")).collect();
    // postcard: 00 (Plain) 07 (EStop), then CRC-32 5c 87 bd df; COBS turns the 00 into 01.
    assert_eq!(hex.join(" "), "00 01 06 07 5c 87 bd df 00");
}

/// Bytes on the wire of the messages of every period, plain and sealed, as the README's
/// link budget gives them: the host's counter is its clock in µs since the epoch (an
/// 8-byte varint in this century), the device's a count from boot (3 bytes up to 2^21
/// messages).
#[test]
fn frame_sizes_of_the_link_budget() {
    let pose = HostMessage::Pose(protocol::PoseMsg {
        seq: 12_345,
        t_us: 1_234_500_000,
        age_us: 15_000,
        position_m: [0.4, 0.1, 0.35],
        orientation_wxyz: [0.5, 0.5, 0.5, 0.5],
        incision: None,
    });
    let twist = DeviceMessage::Twist(protocol::TwistMsg {
        seq: 12_345,
        t_us: 1_234_500_000,
        v_ee: [0.1, 0.2, 0.3],
        w_ee: [0.01, 0.02, 0.03],
    });
    let telemetry = DeviceMessage::Telemetry(protocol::TelemetryMsg {
        seq: 12_345,
        phase: protocol::Phase::Insertion,
        state: protocol::State::Running,
        e1: [1e-6; 3],
        e2: [1e-6; 3],
        rcm_error: 1e-8,
        path_error: 1e-8,
        s: 0.01,
        saturated: false,
        step_cycles: 2_000,
    });
    let mut buf = [0u8; 256];
    let mut frame_len = |v: &dyn erased::Encode| v.frame(&mut buf);
    let mut host = Authenticator::new(Some(key(7)), 1_765_000_000_000_000);
    let mut device = Authenticator::new(Some(key(7)), 1_000_000);
    let sizes = [
        frame_len(&pose),
        frame_len(&HostFrame::Plain(pose)),
        frame_len(&host.seal_host(pose)),
        frame_len(&twist),
        frame_len(&device.seal_device(twist)),
        frame_len(&telemetry),
        frame_len(&device.seal_device(telemetry)),
    ];
    // Serial frames, both delimiters included: Pose 46 plain (with no observation of
    // the incision point: one byte), 47 as a `Plain` envelope, 63 sealed (+17:
    // envelope 1, counter 8, tag 8); Twist 39 → 51 and Telemetry 51 → 63 sealed (+12:
    // envelope 1, counter 3, tag 8).
    assert_eq!(sizes, [46, 47, 63, 39, 51, 51, 63]);
}

mod erased {
    pub trait Encode {
        fn frame(&self, buf: &mut [u8]) -> usize;
    }
    impl<T: serde::Serialize> Encode for T {
        fn frame(&self, buf: &mut [u8]) -> usize {
            protocol::encode(self, buf).unwrap()
        }
    }
}

/// A device reply recorded in another session (another `Hello`, or an earlier boot)
/// never opens on a host that has said `Hello` since, even with a counter above the
/// last one it took: replies are bound to the host's `Hello`.
#[test]
fn replies_are_bound_to_the_session() {
    let twist = DeviceMessage::Twist(protocol::TwistMsg { seq: 5, t_us: 0, v_ee: [0.05, 0.0, 0.0], w_ee: [0.0; 3] });
    // An earlier boot: a long session, its counters far ahead.
    // (Host counters are the host clock in µs: no two sessions share a `Hello` counter.)
    let mut old_host = Authenticator::new(Some(key(7)), 500);
    let mut old_device = Authenticator::new(Some(key(7)), 1_000_000);
    old_device.open_host(&old_host.seal_host(HostMessage::Hello(HELLO))).unwrap();
    let recorded = old_device.seal_device(twist);
    // Now: a rebooted device (counting from 1) and the host's new session.
    let (mut host, mut device) = pair();
    let ready = device.seal_device(DeviceMessage::Ready(HELLO));
    assert!(host.open_device(&ready).is_ok());
    device.open_host(&host.seal_host(HostMessage::Hello(HELLO))).unwrap();
    assert_eq!(host.open_device(&recorded), Err(AuthError::Unauthenticated), "recorded in another session");
    assert_eq!(host.open_device(&device.seal_device(twist)), Ok(twist));
    // A second Hello (a retry): replies bound to the first one no longer open.
    let before = device.seal_device(twist);
    device.open_host(&host.seal_host(HostMessage::Hello(HELLO))).unwrap();
    assert_eq!(host.open_device(&before), Err(AuthError::Unauthenticated));
    assert_eq!(host.open_device(&device.seal_device(twist)), Ok(twist));
}

/// `EStop` in any envelope: plain, sealed with another key, replayed, forged.
#[test]
fn estop_is_taken_in_any_envelope() {
    let (mut host, mut device) = pair();
    device.open_host(&host.seal_host(HostMessage::Start)).unwrap();
    let mut stranger = Authenticator::new(Some(key(9)), 5);
    let HostFrame::Sealed(mut forged) = host.seal_host(HostMessage::EStop) else { panic!("sealed") };
    forged.tag[0] ^= 1;
    for frame in [
        HostFrame::Plain(HostMessage::EStop),
        stranger.seal_host(HostMessage::EStop),
        HostFrame::Sealed(forged),
        Authenticator::new(Some(key(7)), 1).seal_host(HostMessage::EStop),
    ] {
        assert_eq!(device.open_host(&frame), Ok(HostMessage::EStop), "{frame:?}");
    }
    // None of them moved the counter: the host's next frame still opens.
    assert_eq!(device.open_host(&host.seal_host(HostMessage::Reset)), Ok(HostMessage::Reset));
}

/// Classic CAN frames of a sealed `Pose` (the CAN section of docs/PROTOCOL.md).
#[test]
fn a_sealed_pose_on_classic_can() {
    let mut host = Authenticator::new(Some(key(7)), 1_765_000_000_000_000);
    let pose = HostMessage::Pose(protocol::PoseMsg {
        seq: 12_345,
        t_us: 1_234_500_000,
        age_us: 15_000,
        position_m: [0.4, 0.1, 0.35],
        orientation_wxyz: [0.5, 0.5, 0.5, 0.5],
        incision: None,
    });
    let frames = protocol::can::segment::<HostFrame, protocol::can::ClassicFrame>(&host.seal_host(pose), 8).unwrap();
    assert_eq!(frames.len(), 9);
    let fd = protocol::can::segment::<HostFrame, protocol::can::FdFrame>(&host.seal_host(pose), 64).unwrap();
    assert_eq!(fd.len(), 1);
}

/// The device checks a host tag over the message's bytes taken out of the whole frame's
/// encoding: right for a counter of every varint length, and a changed message or
/// counter still never opens.
#[test]
fn host_frames_open_at_counters_of_every_varint_length() {
    let counters = [1, 127, 128, 16_383, 16_384, 1 << 21, 1 << 35, 1 << 56, 1 << 63, u64::MAX - 1];
    for c in counters {
        let mut host = Authenticator::new(Some(key(7)), c);
        let mut device = Authenticator::new(Some(key(7)), 1);
        let HostFrame::Sealed(s) = host.seal_host(HostMessage::Heartbeat) else { panic!("sealed") };
        let changed = SealedHost { message: HostMessage::Stop, ..s };
        assert_eq!(device.open_host(&HostFrame::Sealed(changed)), Err(AuthError::Unauthenticated), "{c}");
        let moved = SealedHost { counter: c + 1, ..s };
        assert_eq!(device.open_host(&HostFrame::Sealed(moved)), Err(AuthError::Unauthenticated), "{c}");
        assert_eq!(device.open_host(&HostFrame::Sealed(s)), Ok(HostMessage::Heartbeat), "{c}");
    }
}
