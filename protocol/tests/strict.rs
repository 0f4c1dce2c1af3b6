//! The strict decoder (`frame::decode_canonical`, which reads postcard's format itself
//! and refuses a non-canonical encoding as it reads) against the decoder it replaced,
//! kept here as the oracle: `postcard::take_from_bytes`, then the message encoded again
//! and compared with the bytes. And the tag checked over the bytes received
//! (`Authenticator::open_host_received`) against the tag checked over the frame encoded
//! again (`Authenticator::open_host`).
//!
//! Values are compared by their postcard bytes, not with `==`: a NaN is a value here.

use embedded_can::Frame;
use protocol::auth::{SealedDevice, SealedHost, TAG_LEN};
use protocol::can::{ClassicFrame, FdFrame, Reassembler, segment};
use protocol::frame::decode_canonical;
use protocol::*;
use serde::Serialize;
use serde::de::DeserializeOwned;

/// xorshift64*: every run sees the same values.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn bool(&mut self) -> bool {
        self.next() & 1 == 1
    }
    /// Small, edge and random values, so that every varint length comes up.
    fn u64(&mut self) -> u64 {
        match self.below(6) {
            0 => self.below(3),
            1 => u64::MAX - self.below(3),
            2 => 1 << self.below(64),
            3 => (1 << self.below(64)) - 1,
            4 => self.below(300),
            _ => self.next() >> self.below(64),
        }
    }
    fn u32(&mut self) -> u32 {
        match self.below(4) {
            0 => u32::MAX - self.below(2) as u32,
            1 => (1u32 << self.below(32)).wrapping_sub(self.below(2) as u32),
            _ => self.u64() as u32,
        }
    }
    fn u16(&mut self) -> u16 {
        match self.below(3) {
            0 => u16::MAX - self.below(2) as u16,
            _ => self.u32() as u16,
        }
    }
    fn u8(&mut self) -> u8 {
        self.next() as u8
    }
    /// Ordinary numbers, zeros, infinities, NaNs (any payload), subnormals.
    fn f32(&mut self) -> f32 {
        match self.below(4) {
            0 => f32::from_bits(self.next() as u32),
            1 => {
                [0.0, -0.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, f32::MIN_POSITIVE / 3.0][self.below(6) as usize]
            }
            _ => (self.next() as i32) as f32 * 1e-9,
        }
    }
    fn v3(&mut self) -> [f32; 3] {
        [self.f32(), self.f32(), self.f32()]
    }
    /// The value of a fieldless enum's variant `i` (of `n`), by postcard itself.
    fn variant<T: DeserializeOwned>(&mut self, n: u64) -> T {
        postcard::from_bytes(&[self.below(n) as u8]).unwrap()
    }
}

fn hello(r: &mut Rng) -> Hello {
    Hello { protocol_version: r.u16(), schema_hash: r.u64() }
}

fn configure(r: &mut Rng) -> Configure {
    Configure {
        method: r.variant(2),
        lambda_per_s: r.f32(),
        gamma: r.f32(),
        beta_per_s: r.f32(),
        v_tissue_m_s: r.f32(),
        period_s: r.f32(),
        tool_length_m: r.f32(),
        incision_point_world_m: r.v3(),
        phase_switch_tolerance_m: r.f32(),
        max_linear_speed_m_s: r.f32(),
        max_angular_speed_rad_s: r.f32(),
        min_lever_arm_m: r.f32(),
        rcm_fault_limit_m: r.f32(),
        pose_timeout_us: r.u32(),
        link_timeout_us: r.u32(),
        mode: r.variant(2),
        telemetry_every: r.u16(),
        estimator: r.bool().then(|| EstimatorMsg {
            gain: r.f32(),
            gate_position_m: r.f32(),
            gate_rotation_rad: r.f32(),
            max_prediction_s: r.f32(),
            robot_latency_s: r.f32(),
            robot_lag_s: r.f32(),
        }),
        path_shape: r.variant(2),
        retract_speed_m_s: r.f32(),
        retract_clearance_m: r.f32(),
        resume_tolerance_m: r.f32(),
        failsafe: Failsafe {
            tracking_lost_after_us: r.u32(),
            tracking_lost: r.variant(3),
            link_escalate_after_us: r.u32(),
            link_silent: r.variant(3),
            rcm_error_limit: r.variant(3),
        },
        incision: r.bool().then(|| IncisionMotionMsg {
            observation_noise_m: r.f32(),
            jerk_rms_m_s3: r.f32(),
            max_prediction_s: r.f32(),
            predict: r.bool(),
        }),
    }
}

/// Number of `HostMessage` variants; `host_message` makes each.
const HOST_VARIANTS: u64 = 14;

fn host_message(r: &mut Rng, variant: u64) -> HostMessage {
    match variant {
        0 => HostMessage::Hello(hello(r)),
        1 => HostMessage::Configure(configure(r)),
        2 => HostMessage::PathBegin { points: r.u16() },
        3 => HostMessage::PathPoints(PathPoints {
            offset: r.u16(),
            count: r.u8(),
            points: [r.v3(), r.v3(), r.v3(), r.v3()],
        }),
        4 => HostMessage::PathCommit { crc: r.u32() },
        5 => HostMessage::Start,
        6 => HostMessage::Stop,
        7 => HostMessage::EStop,
        8 => HostMessage::Reset,
        9 => HostMessage::Pose(PoseMsg {
            seq: r.u32(),
            t_us: r.u64(),
            age_us: r.u32(),
            position_m: r.v3(),
            orientation_wxyz: [r.f32(), r.f32(), r.f32(), r.f32()],
            incision: r.bool().then(|| IncisionMsg { position_m: r.v3(), age_us: r.u32() }),
        }),
        10 => HostMessage::Heartbeat,
        11 => HostMessage::Shutdown,
        12 => HostMessage::Retract,
        13 => HostMessage::GetStatus,
        _ => unreachable!(),
    }
}

fn host_frame(r: &mut Rng) -> HostFrame {
    let v = r.below(HOST_VARIANTS);
    let message = host_message(r, v);
    if r.below(4) == 0 {
        HostFrame::Plain(message)
    } else {
        HostFrame::Sealed(SealedHost { counter: r.u64(), message, tag: r.next().to_le_bytes() })
    }
}

/// Number of `NackReason` variants.
const NACK_VARIANTS: u64 = 25;

fn nack_reason(r: &mut Rng) -> NackReason {
    let v = r.below(NACK_VARIANTS);
    // The variants with fields, each made here; the others by their index.
    match v {
        0 => NackReason::ProtocolVersionMismatch { device: r.u16() },
        1 => NackReason::SchemaMismatch { device: r.u64() },
        3 => NackReason::InvalidConfig { field: r.variant(28), problem: r.variant(5) },
        4 => NackReason::WrongState { state: r.variant(10) },
        6 => NackReason::ChunkOutOfOrder { expected: r.u16() },
        8 => NackReason::PathIncomplete { received: r.u16() },
        9 => NackReason::PathCrcMismatch { computed: r.u32() },
        10 => NackReason::InvalidPath { index: r.u16(), problem: r.variant(6) },
        13 => NackReason::SequenceNotIncreasing { last: r.u32() },
        18 => NackReason::SequenceJump { last: r.u32() },
        19 => NackReason::TimeOutOfRange { last_t_us: r.u64() },
        22 => NackReason::Replayed { last_counter: r.u64() },
        24 => NackReason::OffPathToResume { error_um: r.u32() },
        _ => postcard::from_bytes(&[v as u8]).unwrap(),
    }
}

fn timing(r: &mut Rng) -> TimingStats {
    TimingStats { count: r.u32(), mean_ns: r.u32(), max_ns: r.u32() }
}

/// Number of `DeviceMessage` variants; `device_message` makes each.
const DEVICE_VARIANTS: u64 = 12;

fn device_message(r: &mut Rng, variant: u64) -> DeviceMessage {
    match variant {
        0 => DeviceMessage::Ready(hello(r)),
        1 => DeviceMessage::HelloAck(hello(r)),
        2 => DeviceMessage::Ack { what: r.variant(14) },
        3 => DeviceMessage::Nack { what: r.variant(14), reason: nack_reason(r) },
        4 => DeviceMessage::Twist(TwistMsg { seq: r.u32(), t_us: r.u64(), v_ee: r.v3(), w_ee: r.v3() }),
        5 => DeviceMessage::Telemetry(TelemetryMsg {
            seq: r.u32(),
            phase: r.variant(5),
            state: r.variant(10),
            e1: r.v3(),
            e2: r.v3(),
            rcm_error: r.f32(),
            path_error: r.f32(),
            s: r.f32(),
            saturated: r.bool(),
            step_cycles: r.u32(),
        }),
        6 => DeviceMessage::Fault { code: r.variant(3) },
        7 => DeviceMessage::Report(BoardReport {
            stack_used_bytes: r.u32(),
            stack_size_bytes: r.u32(),
            rx_overruns: r.u32(),
            tx_frames_dropped: r.u32(),
            control_overruns: r.u32(),
            auth_refused: r.u32(),
            period: timing(r),
            pose_to_twist: timing(r),
        }),
        8 => DeviceMessage::EStopInput { asserted: r.bool() },
        9 => DeviceMessage::Held { reason: nack_reason(r) },
        10 => DeviceMessage::Failsafe { trigger: r.variant(3), action: r.variant(3) },
        11 => DeviceMessage::Status(StatusMsg {
            state: r.variant(10),
            phase: r.variant(5),
            tip_inside: r.bool(),
            last_seq: r.u32(),
        }),
        _ => unreachable!(),
    }
}

fn device_frame(r: &mut Rng) -> DeviceFrame {
    let v = r.below(DEVICE_VARIANTS);
    let message = device_message(r, v);
    if r.below(4) == 0 {
        DeviceFrame::Plain(message)
    } else {
        DeviceFrame::Sealed(SealedDevice { counter: r.u64(), message, tag: r.next().to_le_bytes() })
    }
}

fn bytes_of<T: Serialize>(value: &T) -> Vec<u8> {
    let mut buf = [0u8; 512];
    postcard::to_slice(value, &mut buf).unwrap().to_vec()
}

/// The decoder every link used before the strict one: postcard's, then the message
/// encoded again and compared with the bytes.
fn old_decode_canonical<T: DeserializeOwned + Serialize>(bytes: &[u8]) -> Option<T> {
    let (message, []) = postcard::take_from_bytes::<T>(bytes).ok()? else {
        return None;
    };
    (bytes_of(&message) == bytes).then_some(message)
}

/// The strict decoder and the old one agree on `bytes`: both refuse, or both give the
/// same value (by its bytes, which are then `bytes`). Whether they accepted.
fn agree<T: DeserializeOwned + Serialize + core::fmt::Debug>(bytes: &[u8]) -> bool {
    let new = decode_canonical::<T>(bytes);
    let old = old_decode_canonical::<T>(bytes);
    assert_eq!(new.as_ref().map(bytes_of), old.as_ref().map(bytes_of), "{bytes:02x?}: {new:?} against {old:?}");
    if let Some(m) = &new {
        assert_eq!(bytes_of(m), bytes);
    }
    new.is_some()
}

/// Every variant of every message and envelope, with fields of every varint length, NaNs
/// and edge values: the strict decoder gives the value postcard encoded, and postcard's
/// own decoder the same.
#[test]
fn every_variant_decodes_to_the_value_encoded() {
    let mut r = Rng(0x9E37_79B9_7F4A_7C15);
    for i in 0..20_000 {
        let h = host_message(&mut r, i % HOST_VARIANTS);
        let d = device_message(&mut r, i % DEVICE_VARIANTS);
        let (hf, df) = (host_frame(&mut r), device_frame(&mut r));
        let decoded = |b: &[u8]| postcard::from_bytes::<HostMessage>(b).map(|m| bytes_of(&m)).unwrap();
        let b = bytes_of(&h);
        assert_eq!(decode_canonical::<HostMessage>(&b).map(|m| bytes_of(&m)), Some(decoded(&b)), "{h:?}");
        assert_eq!(decoded(&b), b);
        assert!(agree::<HostMessage>(&b), "{h:?}");
        assert!(agree::<DeviceMessage>(&bytes_of(&d)), "{d:?}");
        assert!(agree::<HostFrame>(&bytes_of(&hf)), "{hf:?}");
        assert!(agree::<DeviceFrame>(&bytes_of(&df)), "{df:?}");
    }
}

/// Makes one change to a valid encoding: a bit flipped, a byte set, inserted or
/// removed, the end cut off or a byte added, or a varint made overlong (a byte's high
/// bit set and a `0x00` after it: the same value, one byte longer, when the byte ended
/// a varint).
fn mutate(r: &mut Rng, bytes: &mut Vec<u8>) {
    let n = bytes.len() as u64;
    let at = r.below(n.max(1)) as usize;
    match r.below(8) {
        0 if n > 0 => bytes[at] ^= 1 << r.below(8),
        1 if n > 0 => bytes[at] = [0x00, 0x01, 0x02, 0x7F, 0x80, 0xFF][r.below(6) as usize],
        2 => bytes.insert(at.min(bytes.len()), r.next() as u8),
        3 if n > 0 => {
            bytes.remove(at);
        }
        4 => bytes.truncate(at),
        5 => bytes.push([0x00, 0x01, 0x80][r.below(3) as usize]),
        _ if n > 0 => {
            bytes[at] |= 0x80;
            bytes.insert(at + 1, 0x00);
        }
        _ => bytes.push(0),
    }
}

/// Random and mutated byte strings, of every type on the wire: the strict decoder
/// accepts exactly what the old one accepts, with the same value.
#[test]
fn the_strict_decoder_accepts_exactly_what_the_old_one_accepted() {
    fn run<T: DeserializeOwned + Serialize + core::fmt::Debug>(r: &mut Rng, valid: impl Fn(&mut Rng) -> Vec<u8>) {
        let (mut accepted, mut total) = (0, 0);
        for _ in 0..30_000 {
            let mut bytes = valid(r);
            for _ in 0..=r.below(3) {
                mutate(r, &mut bytes);
            }
            accepted += u32::from(agree::<T>(&bytes));
            total += 1;
            // Pure noise, short and long.
            let max = if r.bool() { 8 } else { 160 };
            let len = r.below(max) as usize;
            let noise: Vec<u8> = (0..len).map(|_| r.next() as u8).collect();
            accepted += u32::from(agree::<T>(&noise));
            total += 1;
        }
        // Both cases come up: some mutations keep a canonical encoding.
        assert!(accepted > 100 && accepted < total - 1_000, "{accepted} of {total}");
    }
    let mut r = Rng(0x2545_F491_4F6C_DD1D);
    run::<HostFrame>(&mut r, |r| bytes_of(&host_frame(r)));
    run::<HostMessage>(&mut r, |r| {
        let v = r.below(HOST_VARIANTS);
        bytes_of(&host_message(r, v))
    });
    run::<DeviceFrame>(&mut r, |r| bytes_of(&device_frame(r)));
    run::<DeviceMessage>(&mut r, |r| {
        let v = r.below(DEVICE_VARIANTS);
        bytes_of(&device_message(r, v))
    });
}

/// The cases by name: each overlong varint (of a `u16`, a `u32`, a `u64`, an enum's
/// variant index), trailing bytes, truncation, a bad bool, option or variant.
#[test]
fn each_kind_of_non_canonical_encoding_is_refused() {
    let good = bytes_of(&HostMessage::PathBegin { points: 1 });
    assert_eq!(good, [2, 1]);
    assert!(agree::<HostMessage>(&good));
    for bad in [
        &[2, 0x81, 0x00][..],   // u16 overlong
        &[0x82, 0x00, 1],       // variant index overlong
        &[2, 1, 0],             // a trailing byte
        &[2],                   // truncated
        &[2, 0xFF, 0xFF, 0x04], // u16 past its width
        &[2, 0x80, 0x80, 0x80], // u16 too long
        &[14],                  // no such variant
        &[0xFF, 0xFF, 0xFF, 0xFF, 0x1F],
    ] {
        assert!(!agree::<HostMessage>(bad), "{bad:02x?}");
    }
    // `PathCommit { crc }`: a u32 overlong, past its width.
    assert!(agree::<HostMessage>(&[4, 0xFF, 0xFF, 0xFF, 0xFF, 0x0F]));
    assert!(!agree::<HostMessage>(&[4, 0xFF, 0xFF, 0xFF, 0xFF, 0x1F]));
    assert!(!agree::<HostMessage>(&[4, 0x80, 0x00]));
    // A sealed frame's counter (a u64) overlong.
    let sealed = bytes_of(&HostFrame::Sealed(SealedHost { counter: 5, message: HostMessage::Start, tag: [9; 8] }));
    assert!(agree::<HostFrame>(&sealed));
    let mut overlong = sealed.clone();
    overlong[1] |= 0x80;
    overlong.insert(2, 0);
    assert!(!agree::<HostFrame>(&overlong));
    // `EStopInput { asserted }`: a bool of 2; a `Pose` whose `incision` option tag is 2.
    assert!(agree::<DeviceMessage>(&[8, 1]));
    assert!(!agree::<DeviceMessage>(&[8, 2]));
    let mut pose = bytes_of(&HostMessage::Pose(PoseMsg {
        seq: 1,
        t_us: 2,
        age_us: 3,
        position_m: [0.0; 3],
        orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        incision: None,
    }));
    assert!(agree::<HostMessage>(&pose));
    *pose.last_mut().unwrap() = 2;
    assert!(!agree::<HostMessage>(&pose));
}

/// What opened, by its bytes (a NaN is not `==` to itself).
fn opened(result: Result<HostMessage, AuthError>) -> Result<Vec<u8>, AuthError> {
    result.map(|m| bytes_of(&m))
}

/// Host frames through both links' decoders and the authenticator: the tag checked over
/// the bytes received opens exactly what the tag checked over the frame encoded again
/// opens (good tags, bad tags, replays, reordering, plain frames, `EStop` in every
/// envelope), with the same counters after each.
#[test]
fn a_tag_over_the_received_bytes_opens_exactly_what_it_did() {
    let key = LinkKey::from_bytes([7; 32]).unwrap();
    let mut r = Rng(0xD1B5_4A32_D192_ED03);
    let mut host = Authenticator::new(Some(key.clone()), 1_000);
    let mut stranger = Authenticator::new(Some(LinkKey::from_bytes([8; 32]).unwrap()), 1_000);
    // The same device three times: re-encoding (serial), received bytes over serial,
    // received bytes over CAN (classic and FD alternately); and without a key.
    let mut old = Authenticator::new(Some(key.clone()), 1);
    let mut serial = Authenticator::new(Some(key.clone()), 1);
    let mut can = Authenticator::new(Some(key), 1);
    let mut unkeyed_old = Authenticator::new(None, 1);
    let mut unkeyed_new = Authenticator::new(None, 1);
    let mut decoder = FrameDecoder::<HostFrame, HOST_FRAME_MAX>::new();
    let mut reassembler = Reassembler::<HostFrame>::new();
    let mut sent: Vec<HostFrame> = Vec::new();
    let (mut opens, mut refusals) = (0, 0);
    for i in 0..6_000u64 {
        let v = r.below(HOST_VARIANTS);
        let message = host_message(&mut r, v);
        let frame = match r.below(8) {
            // A replay or a reordered frame.
            0 if !sent.is_empty() => sent[r.below(sent.len() as u64) as usize],
            1 => HostFrame::Plain(message),
            2 => stranger.seal_host(message),
            3 => {
                let mut f = host.seal_host(message);
                if let HostFrame::Sealed(s) = &mut f {
                    match r.below(3) {
                        0 => s.tag[r.below(TAG_LEN as u64) as usize] ^= 1 << r.below(8),
                        1 => s.counter = s.counter.wrapping_add(1 + r.below(3)),
                        _ => {
                            let v = r.below(HOST_VARIANTS);
                            s.message = host_message(&mut r, v);
                        }
                    }
                }
                f
            }
            _ => host.seal_host(message),
        };
        sent.push(frame);
        let expected = opened(old.open_host(&frame));
        assert_eq!(
            opened(unkeyed_new.open_host_received(&frame, &bytes_of(&frame))),
            opened(unkeyed_old.open_host(&frame))
        );

        let mut buf = [0u8; 256];
        let n = encode(&frame, &mut buf).unwrap();
        let got: Vec<_> = buf[..n].iter().filter_map(|&b| decoder.feed(b)).collect();
        assert_eq!(got.len(), 1);
        let received = got[0].unwrap();
        assert_eq!(bytes_of(&received), bytes_of(&frame));
        assert_eq!(decoder.body(), bytes_of(&frame));
        assert_eq!(opened(serial.open_host_received(&received, decoder.body())), expected, "{frame:?}");

        let results: Vec<_> = if i % 2 == 0 {
            segment::<HostFrame, ClassicFrame>(&frame, 8)
                .unwrap()
                .iter()
                .filter_map(|f| reassembler.push(f, i))
                .collect()
        } else {
            segment::<HostFrame, FdFrame>(&frame, 64).unwrap().iter().filter_map(|f| reassembler.push(f, i)).collect()
        };
        assert_eq!(results.len(), 1);
        let received = results[0].unwrap();
        assert_eq!(reassembler.body(), bytes_of(&frame));
        assert_eq!(opened(can.open_host_received(&received, reassembler.body())), expected, "{frame:?}");
        assert_eq!((serial.last_received(), can.last_received()), (old.last_received(), old.last_received()));
        if expected.is_ok() {
            opens += 1;
        } else {
            refusals += 1;
        }
    }
    assert!(opens > 1_000 && refusals > 1_000, "{opens} opened, {refusals} refused");
    // Bytes no longer there: a byte fed (or a frame pushed) that gives no message.
    let _ = decoder.feed(1);
    assert_eq!(decoder.body(), &[] as &[u8]);
    let _ = reassembler.push(&ClassicFrame::new(embedded_can::StandardId::new(0x123).unwrap(), &[0]).unwrap(), 0);
    assert_eq!(reassembler.body(), &[] as &[u8]);
    // A sealed frame checked against bytes that are not its own does not open; an
    // `EStop` opens in any envelope.
    let mut device = Authenticator::new(Some(LinkKey::from_bytes([7; 32]).unwrap()), 1);
    let f = host.seal_host(HostMessage::Start);
    assert_eq!(device.open_host_received(&f, &[]), Err(AuthError::Unauthenticated));
    assert_eq!(
        device.open_host_received(&f, &bytes_of(&host.seal_host(HostMessage::Stop))),
        Err(AuthError::Unauthenticated)
    );
    let e = host.seal_host(HostMessage::EStop);
    assert_eq!(device.open_host_received(&e, &[]), Ok(HostMessage::EStop));
    assert_eq!(device.open_host_received(&f, &bytes_of(&f)), Ok(HostMessage::Start));
}

/// What the device sends (`seal_device_into`, the protocol's own writer) is postcard's
/// encoding of the envelope `seal_device` makes, for every variant, sealed and plain;
/// and a host's `seal_host`, opened through `open_host` (which encodes the frame with
/// the same writer), opens.
#[test]
fn the_device_writes_postcards_bytes() {
    let mut r = Rng(0x8CB9_2BA7_2F3D_8DD7);
    let key = LinkKey::from_bytes([3; 32]).unwrap();
    let (mut by_value, mut in_place) =
        (Authenticator::new(Some(key.clone()), 1), Authenticator::new(Some(key.clone()), 1));
    let (mut plain_value, mut plain_place) = (Authenticator::new(None, 1), Authenticator::new(None, 1));
    let (mut host, mut device) = (Authenticator::new(Some(key.clone()), 10), Authenticator::new(Some(key), 1));
    for i in 0..20_000 {
        let m = device_message(&mut r, i % DEVICE_VARIANTS);
        let mut buf = [0u8; DEVICE_ENVELOPE_MAX];
        assert_eq!(in_place.seal_device_into(&m, &mut buf).unwrap(), bytes_of(&by_value.seal_device(m)), "{m:?}");
        assert_eq!(plain_place.seal_device_into(&m, &mut buf).unwrap(), bytes_of(&plain_value.seal_device(m)), "{m:?}");
        // Too small a buffer: nothing written, the counter unchanged.
        let n = bytes_of(&by_value.seal_device(m)).len();
        assert_eq!(in_place.seal_device_into(&m, &mut buf[..n - 1]), None);
        assert_eq!(in_place.seal_device_into(&m, &mut buf).map(<[u8]>::len), Some(n));
        let h = host_message(&mut r, i % HOST_VARIANTS);
        assert_eq!(opened(device.open_host(&host.seal_host(h))), Ok(bytes_of(&h)), "{h:?}");
    }
}
