//! Protocol tests: round trips, the CRC, bit flips, garbage, random streams, oversize
//! frames, CAN segmentation under loss, duplication and reordering, the schema hash.

use embedded_can::Frame;
use protocol::can::{CanError, ClassicFrame, FdFrame, REASSEMBLY_TIMEOUT_US, Reassembler, segment};
use protocol::frame::CRC32;
use protocol::*;

/// A small deterministic generator (xorshift64*), so every run sees the same bytes.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn byte(&mut self) -> u8 {
        (self.next() >> 56) as u8
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

fn configure() -> Configure {
    Configure {
        method: Method::Precise,
        lambda_per_s: 0.3,
        gamma: 0.3,
        beta_per_s: -10.0,
        v_tissue_m_s: 0.001,
        period_s: 0.1,
        tool_length_m: 0.2,
        incision_point_world_m: [0.45, 0.05, 0.1],
        phase_switch_tolerance_m: 1e-4,
        max_linear_speed_m_s: 0.1,
        max_angular_speed_rad_s: 1.0,
        min_lever_arm_m: 1e-4,
        rcm_fault_limit_m: 1e-3,
        pose_timeout_us: 50_000,
        link_timeout_us: 500_000,
        mode: Mode::Lockstep,
        telemetry_every: 10,
        estimator: Some(EstimatorMsg {
            gain: 0.02,
            gate_position_m: 1e-3,
            gate_rotation_rad: 1e-2,
            max_prediction_s: 1.0,
            robot_latency_s: 0.0,
            robot_lag_s: 0.0,
        }),

        path_shape: protocol::PathShape::Smooth,
        retract_speed_m_s: 0.002,
        retract_clearance_m: 0.005,
        resume_tolerance_m: 5e-4,
        failsafe: protocol::Failsafe::DEFAULT,
        incision: Some(protocol::IncisionMotionMsg {
            observation_noise_m: 2.6e-5,
            jerk_rms_m_s3: 0.05,
            max_prediction_s: 0.5,
            predict: true,
        }),
    }
}

fn pose(seq: u32) -> PoseMsg {
    PoseMsg {
        seq,
        t_us: u64::from(seq) * 100_000,
        age_us: 15_000,
        position_m: [0.377, 0.102, 0.36],
        orientation_wxyz: [0.1, -0.9, 0.3, 0.2],
        incision: Some(protocol::IncisionMsg { position_m: [0.45, 0.05, 0.1], age_us: 20_000 }),
    }
}

fn host_messages() -> Vec<HostMessage> {
    vec![
        HostMessage::Hello(HELLO),
        HostMessage::Configure(configure()),
        HostMessage::PathBegin { points: 220 },
        HostMessage::PathPoints(PathPoints {
            offset: 4,
            count: 3,
            points: [[0.0, 0.001, 0.0], [0.0, 0.0015, 0.0], [1e-9, 0.002, -1e-9], [0.0; 3]],
        }),
        HostMessage::PathCommit { crc: 0xDEAD_BEEF },
        HostMessage::Start,
        HostMessage::Stop,
        HostMessage::EStop,
        HostMessage::Reset,
        HostMessage::Pose(pose(u32::MAX)),
        HostMessage::Heartbeat,
        HostMessage::Shutdown,
    ]
}

fn device_messages() -> Vec<DeviceMessage> {
    vec![
        DeviceMessage::Ready(HELLO),
        DeviceMessage::HelloAck(HELLO),
        DeviceMessage::Ack { what: What::PathCommit },
        DeviceMessage::Nack { what: What::Hello, reason: NackReason::SchemaMismatch { device: SCHEMA_HASH } },
        DeviceMessage::Nack {
            what: What::Configure,
            reason: NackReason::InvalidConfig { field: ConfigField::Beta, problem: ConfigProblem::OutOfRange },
        },
        DeviceMessage::Nack {
            what: What::PathCommit,
            reason: NackReason::InvalidPath { index: 7, problem: PathProblem::ZeroLengthSegment },
        },
        DeviceMessage::Twist(TwistMsg {
            seq: 9,
            t_us: 900_000,
            v_ee: [1e-3, -2e-3, f32::MIN_POSITIVE],
            w_ee: [0.0, -0.0, 0.5],
        }),
        DeviceMessage::Telemetry(TelemetryMsg {
            seq: 9,
            phase: Phase::Insertion,
            state: State::Running,
            e1: [1e-9, 0.0, -1e-9],
            e2: [0.0, 1e-7, 0.0],
            rcm_error: 3e-8,
            path_error: 1e-8,
            s: 0.05,
            saturated: true,
            step_cycles: 12_345,
        }),
        DeviceMessage::Fault { code: FaultCode::RcmErrorLimit },
        DeviceMessage::Report(BoardReport {
            stack_used_bytes: 3000,
            stack_size_bytes: 16384,
            rx_overruns: u32::MAX,
            tx_frames_dropped: 1,
            control_overruns: 2,
            auth_refused: u32::MAX,
            period: TimingStats { count: u32::MAX, mean_ns: u32::MAX, max_ns: u32::MAX },
            pose_to_twist: TimingStats { count: 7, mean_ns: 12_000, max_ns: 15_000 },
        }),
        DeviceMessage::EStopInput { asserted: true },
    ]
}

fn frame_of<T: serde::Serialize>(m: &T) -> Vec<u8> {
    let mut buf = [0u8; 256];
    let n = encode(m, &mut buf).unwrap();
    buf[..n].to_vec()
}

fn decode_all<T: serde::de::DeserializeOwned + serde::Serialize, const B: usize>(
    d: &mut FrameDecoder<T, B>,
    bytes: &[u8],
) -> Vec<Result<T, FrameError>> {
    bytes.iter().filter_map(|&b| d.feed(b)).collect()
}

#[test]
fn crc_is_the_catalogue_crc32() {
    assert_eq!(CRC32.checksum(b"123456789"), 0xCBF4_3926);
}

#[test]
fn frames_fit_the_max_size() {
    for m in host_messages() {
        assert!(frame_of(&m).len() <= HOST_FRAME_MAX);
    }
    for m in device_messages() {
        assert!(frame_of(&m).len() <= DEVICE_FRAME_MAX);
    }
}

#[test]
fn every_message_round_trips_in_any_chunking() {
    let mut stream = Vec::new();
    for m in host_messages() {
        stream.extend(frame_of(&m));
    }
    for chunk in [1usize, 2, 3, 7, 64, stream.len()] {
        let mut d = FrameDecoder::<HostMessage, HOST_FRAME_MAX>::new();
        let mut got = Vec::new();
        for part in stream.chunks(chunk) {
            got.extend(decode_all(&mut d, part));
        }
        let got: Vec<_> = got.into_iter().map(Result::unwrap).collect();
        assert_eq!(got, host_messages(), "chunk {chunk}");
    }
    let mut d = FrameDecoder::<DeviceMessage, DEVICE_FRAME_MAX>::new();
    for m in device_messages() {
        let got: Vec<_> = decode_all(&mut d, &frame_of(&m));
        assert_eq!(got, vec![Ok(m)]);
    }
    // Bits survive: -0.0 and subnormals included.
    let DeviceMessage::Twist(t) = device_messages()[6] else { unreachable!() };
    assert_eq!(t.w_ee[1].to_bits(), (-0.0f32).to_bits());
}

#[test]
fn every_single_bit_flip_is_rejected() {
    let messages = [HostMessage::Pose(pose(77)), HostMessage::Configure(configure()), HostMessage::EStop];
    for m in messages {
        let frame = frame_of(&m);
        for bit in 0..frame.len() * 8 {
            let mut bad = frame.clone();
            bad[bit / 8] ^= 1 << (bit % 8);
            let mut d = FrameDecoder::<HostMessage, HOST_FRAME_MAX>::new();
            // The flipped frame, then a lone delimiter that ends it if its own was hit.
            bad.push(0);
            let got: Vec<_> = decode_all(&mut d, &bad);
            assert!(got.iter().all(Result::is_err), "{m:?} bit {bit}: {got:?}");
        }
    }
}

#[test]
fn a_valid_frame_after_garbage_is_received() {
    let mut rng = Rng(0x5EED);
    for _ in 0..200 {
        let mut stream: Vec<u8> = (0..rng.below(300)).map(|_| rng.byte()).collect();
        stream.extend(frame_of(&HostMessage::Pose(pose(5))));
        let mut d = FrameDecoder::<HostMessage, HOST_FRAME_MAX>::new();
        let got = decode_all(&mut d, &stream);
        assert_eq!(got.last(), Some(&Ok(HostMessage::Pose(pose(5)))));
    }
}

#[test]
fn a_million_random_bytes_never_panic() {
    let mut rng = Rng(42);
    let mut host = FrameDecoder::<HostMessage, HOST_FRAME_MAX>::new();
    let mut device = FrameDecoder::<DeviceMessage, DEVICE_FRAME_MAX>::new();
    let mut ended = 0u32;
    for i in 0..1_200_000u32 {
        // Mostly random bytes, with zeros often enough to end many frames.
        let b = if i % 37 == 0 { 0 } else { rng.byte() };
        ended += u32::from(host.feed(b).is_some());
        let _ = device.feed(b);
    }
    let s = host.stats();
    assert!(ended > 10_000);
    assert_eq!(s.frames + s.cobs_errors + s.crc_errors + s.decode_errors + s.oversize, ended);
    // Still decodes after all that.
    // (The leading delimiter first ends whatever random frame was in progress.)
    let got = decode_all(&mut host, &frame_of(&HostMessage::Heartbeat));
    assert_eq!(got.last(), Some(&Ok(HostMessage::Heartbeat)));
}

#[test]
fn oversize_frames_are_rejected_without_overrun() {
    let mut d = FrameDecoder::<HostMessage, HOST_FRAME_MAX>::new();
    let mut stream = vec![0x55u8; HOST_FRAME_MAX * 3];
    stream.push(0);
    stream.extend(frame_of(&HostMessage::Start));
    let got = decode_all(&mut d, &stream);
    assert_eq!(got, vec![Err(FrameError::Oversize), Ok(HostMessage::Start)]);
    assert_eq!(d.stats().oversize, 1);
}

#[test]
fn corrupted_frames_are_counted_by_kind() {
    let mut d = FrameDecoder::<HostMessage, HOST_FRAME_MAX>::new();
    let mut crc_bad = frame_of(&HostMessage::Pose(pose(1)));
    crc_bad[5] ^= 0x10;
    let _ = decode_all(&mut d, &crc_bad);
    // A device message framed correctly is not a host message.
    let _ = decode_all(&mut d, &frame_of(&DeviceMessage::Fault { code: FaultCode::LinkSilent }));
    let s = d.stats();
    assert_eq!((s.crc_errors + s.cobs_errors, s.decode_errors, s.frames), (1, 1, 0), "{s:?}");
}

fn can_round_trip<F: Frame + Clone>(capacity: usize) {
    let mut host = Reassembler::<HostMessage>::new();
    for m in host_messages() {
        let frames = segment::<_, F>(&m, capacity).unwrap();
        assert!(frames.iter().all(|f| f.dlc() <= capacity));
        let got: Vec<_> = frames.iter().filter_map(|f| host.push(f, 0)).collect();
        assert_eq!(got, vec![Ok(m)], "{m:?}");
    }
    let mut device = Reassembler::<DeviceMessage>::new();
    for m in device_messages() {
        let frames = segment::<_, F>(&m, capacity).unwrap();
        let got: Vec<_> = frames.iter().filter_map(|f| device.push(f, 0)).collect();
        assert_eq!(got, vec![Ok(m)]);
    }
}

#[test]
fn can_classic_and_fd_round_trip() {
    can_round_trip::<ClassicFrame>(8);
    can_round_trip::<FdFrame>(64);
    // The safety messages are single frames on the lowest identifiers.
    for (m, id) in [(HostMessage::EStop, 0x010u16), (HostMessage::Stop, 0x011)] {
        let frames = segment::<_, ClassicFrame>(&m, 8).unwrap();
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].id(), embedded_can::Id::Standard(embedded_can::StandardId::new(id).unwrap()));
    }
    // A pose is one FD frame, padded to a valid FD length.
    let fd = segment::<_, FdFrame>(&HostMessage::Pose(pose(3)), 64).unwrap();
    assert_eq!(fd.len(), 1);
    assert!([12, 16, 20, 24, 32, 48, 64].contains(&fd[0].dlc()));
}

/// Lost, repeated and reordered segments make the message rejected, never delivered
/// wrong, and the next message still gets through.
#[test]
fn can_reassembly_rejects_damaged_messages() {
    let original = HostMessage::Configure(configure());
    let next = HostMessage::Pose(pose(8));
    for capacity in [8usize, 64] {
        let frames: Vec<ClassicFrameOrFd> = frames_for(&original, capacity);
        assert!(frames.len() >= 2, "Configure is multi-frame on both");
        let mut rng = Rng(7 + capacity as u64);
        for trial in 0..3000 {
            let mut damaged = frames.clone();
            match trial % 3 {
                0 => {
                    damaged.remove(rng.below(frames.len()));
                }
                1 => {
                    let i = rng.below(frames.len());
                    damaged.insert(i, frames[i].clone());
                }
                _ => {
                    let i = rng.below(frames.len() - 1);
                    damaged.swap(i, i + 1);
                }
            }
            let mut r = Reassembler::<HostMessage>::new();
            let mut got: Vec<_> = damaged.iter().filter_map(|f| f.push_to(&mut r, 0)).collect();
            got.extend(frames_for(&next, capacity).iter().filter_map(|f| f.push_to(&mut r, 0)));
            r.expire(REASSEMBLY_TIMEOUT_US + 1);
            let delivered: Vec<_> = got.iter().filter_map(|g| g.as_ref().ok()).collect();
            // Nothing wrong is ever delivered, and the next message gets through.
            assert!(delivered.iter().all(|m| **m == original || **m == next), "trial {trial}: {got:?}");
            assert_eq!(delivered.last(), Some(&&next), "trial {trial}");
            // A lost or reordered segment never lets the original through; it is
            // counted (a lost tail by the timeout). A repeated segment after a complete
            // message may leave the original intact.
            let s = r.stats();
            let errors = s.sequence_errors + s.timeouts + s.crc_errors + s.other_errors;
            let original_through = delivered.iter().any(|m| **m == original);
            if trial % 3 != 1 {
                assert!(!original_through && errors > 0, "trial {trial}: {got:?} {s:?}");
            } else {
                assert!(original_through || errors > 0, "trial {trial}: {got:?} {s:?}");
            }
        }
    }
}

#[test]
fn can_reassembly_times_out() {
    let frames = segment::<_, ClassicFrame>(&HostMessage::Configure(configure()), 8).unwrap();
    let mut r = Reassembler::<HostMessage>::new();
    assert!(r.push(&frames[0], 0).is_none());
    assert_eq!(r.push(&frames[1], REASSEMBLY_TIMEOUT_US + 1), Some(Err(CanError::Timeout)));
    let mut r = Reassembler::<HostMessage>::new();
    assert!(r.push(&frames[0], 0).is_none());
    r.expire(REASSEMBLY_TIMEOUT_US + 1);
    assert_eq!(r.stats().timeouts, 1);
    assert_eq!(r.push(&frames[1], REASSEMBLY_TIMEOUT_US + 2), Some(Err(CanError::Sequence)));
}

#[test]
fn a_message_on_the_wrong_identifier_is_rejected() {
    let frames = segment::<_, ClassicFrame>(&HostMessage::Start, 8).unwrap();
    let moved = ClassicFrame::new(embedded_can::StandardId::new(0x010).unwrap(), frames[0].data()).unwrap();
    let mut r = Reassembler::<HostMessage>::new();
    assert_eq!(r.push(&moved, 0), Some(Err(CanError::IdMismatch)));
}

#[test]
fn schema_hash_follows_the_definitions() {
    use postcard_schema::Schema;
    use postcard_schema::key::Key;
    #[derive(serde::Serialize, Schema)]
    #[allow(dead_code)]
    struct PoseMsg {
        seq: u32,
        t_us: u64,
        age_us: u32,
        position_m: [f32; 3],
        orientation_wxyz: [f32; 4],
        incision: Option<protocol::IncisionMsg>,
    }
    #[derive(serde::Serialize, Schema)]
    #[allow(dead_code)]
    struct PoseMsgWithExtraField {
        seq: u32,
        t_us: u64,
        age_us: u32,
        position_m: [f32; 3],
        orientation_wxyz: [f32; 4],
        quality: u8,
    }
    assert_eq!(Key::for_path::<PoseMsg>("p"), Key::for_path::<protocol::PoseMsg>("p"), "same definition, same key");
    assert_ne!(Key::for_path::<PoseMsg>("p"), Key::for_path::<PoseMsgWithExtraField>("p"));
    assert_ne!(SCHEMA_HASH, 0);
}

#[test]
fn path_crc_covers_every_bit() {
    let pts = [[0.0f32, 0.001, 0.0], [0.0, 0.0015, 1e-9]];
    let c = path_crc(pts);
    let mut other = pts;
    other[1][2] = f32::from_bits(other[1][2].to_bits() ^ 1);
    assert_ne!(c, path_crc(other));
}

/// Classic and FD frames in one list for the damage test.
#[derive(Clone, Debug)]
enum ClassicFrameOrFd {
    Classic(ClassicFrame),
    Fd(FdFrame),
}

impl ClassicFrameOrFd {
    fn push_to(&self, r: &mut Reassembler<HostMessage>, now: u64) -> Option<Result<HostMessage, CanError>> {
        match self {
            Self::Classic(f) => r.push(f, now),
            Self::Fd(f) => r.push(f, now),
        }
    }
}

fn frames_for(m: &HostMessage, capacity: usize) -> Vec<ClassicFrameOrFd> {
    if capacity == 8 {
        segment::<_, ClassicFrame>(m, 8).unwrap().into_iter().map(ClassicFrameOrFd::Classic).collect()
    } else {
        segment::<_, FdFrame>(m, 64).unwrap().into_iter().map(ClassicFrameOrFd::Fd).collect()
    }
}

/// The example frames docs/PROTOCOL.md shows, byte for byte: a host written in another
/// language can check itself against these.
#[test]
fn readme_example_frames() {
    let mut buf = [0u8; 128];
    let n = encode(&HostMessage::Start, &mut buf).unwrap();
    assert_eq!(&buf[..n], &[0x00, 0x06, 0x05, 0x02, 0x1b, 0x68, 0xa2, 0x00]);
    let n = encode(&HostMessage::EStop, &mut buf).unwrap();
    assert_eq!(&buf[..n], &[0x00, 0x06, 0x07, 0x2e, 0x7a, 0x66, 0x4c, 0x00]);
    let pose = HostMessage::Pose(PoseMsg {
        seq: 1,
        t_us: 100_000,
        age_us: 15_000,
        position_m: [0.4, 0.1, 0.35],
        orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        incision: None,
    });
    let raw = postcard::to_slice(&pose, &mut buf).unwrap().to_vec();
    #[rustfmt::skip]
    assert_eq!(raw, [
        0x09,                         // HostMessage::Pose (variant 9)
        0x01,                         // seq = 1 (varint)
        0xa0, 0x8d, 0x06,             // t_us = 100000 (varint)
        0x98, 0x75,                   // age_us = 15000 (varint)
        0xcd, 0xcc, 0xcc, 0x3e,       // x = 0.4 (f32 LE)
        0xcd, 0xcc, 0xcc, 0x3d,       // y = 0.1
        0x33, 0x33, 0xb3, 0x3e,       // z = 0.35
        0x00, 0x00, 0x80, 0x3f,       // w = 1
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x00,                         // incision = None
    ]);
    let n = encode(&pose, &mut buf).unwrap();
    assert_eq!(n, 43);
    assert_eq!(&buf[n - 5..n], &[0xd4, 0xc5, 0x94, 0xad, 0x00], "CRC-32 0xad94c5d4, then the delimiter");
}

/// The enum indices docs/PROTOCOL.md lists, checked on the wire.
#[test]
fn readme_enum_indices() {
    let mut buf = [0u8; 64];
    let bytes = |m: &DeviceMessage, buf: &mut [u8; 64]| postcard::to_slice(m, buf).unwrap().to_vec();
    // Nack (3), What::Shutdown (11), NackReason::Latched (16).
    assert_eq!(
        bytes(&DeviceMessage::Nack { what: What::Shutdown, reason: NackReason::Latched }, &mut buf),
        [3, 11, 16]
    );
    // NackReason::WrongState (4) { State::EStop (7) }.
    assert_eq!(
        bytes(
            &DeviceMessage::Nack { what: What::Pose, reason: NackReason::WrongState { state: State::EStop } },
            &mut buf
        ),
        [3, 9, 4, 7]
    );
    // InvalidPath (10) { index 3, PathProblem::TooDenseForSpeed (5) }.
    let m = DeviceMessage::Nack {
        what: What::PathCommit,
        reason: NackReason::InvalidPath { index: 3, problem: PathProblem::TooDenseForSpeed },
    };
    assert_eq!(bytes(&m, &mut buf), [3, 4, 10, 3, 5]);
    // InvalidConfig (3) { ConfigField::LinkTimeout (13), ConfigProblem::TooLarge (4) }.
    let m = DeviceMessage::Nack {
        what: What::Configure,
        reason: NackReason::InvalidConfig { field: ConfigField::LinkTimeout, problem: ConfigProblem::TooLarge },
    };
    assert_eq!(bytes(&m, &mut buf), [3, 1, 3, 13, 4]);
    // Fault (6) { FaultCode::RcmErrorLimit (1) }; Report is 7, its fields in order;
    // EStopInput is 8; NackReason::EStopInputAsserted is 17.
    assert_eq!(bytes(&DeviceMessage::Fault { code: FaultCode::RcmErrorLimit }, &mut buf), [6, 1]);
    let report = BoardReport {
        stack_used_bytes: 1,
        stack_size_bytes: 2,
        rx_overruns: 3,
        tx_frames_dropped: 4,
        control_overruns: 5,
        auth_refused: 12,
        period: TimingStats { count: 6, mean_ns: 7, max_ns: 8 },
        pose_to_twist: TimingStats { count: 9, mean_ns: 10, max_ns: 11 },
    };
    assert_eq!(bytes(&DeviceMessage::Report(report), &mut buf), [7, 1, 2, 3, 4, 5, 12, 6, 7, 8, 9, 10, 11]);
    assert_eq!(bytes(&DeviceMessage::EStopInput { asserted: true }, &mut buf), [8, 1]);
    // Held (9) { NackReason::StalePose (14) }; SequenceJump is 18, TimeOutOfRange 19.
    assert_eq!(bytes(&DeviceMessage::Held { reason: NackReason::StalePose }, &mut buf), [9, 14]);
    let m = DeviceMessage::Nack { what: What::Pose, reason: NackReason::SequenceJump { last: 5 } };
    assert_eq!(bytes(&m, &mut buf), [3, 9, 18, 5]);
    let m = DeviceMessage::Nack { what: What::Pose, reason: NackReason::TimeOutOfRange { last_t_us: 7 } };
    assert_eq!(bytes(&m, &mut buf), [3, 9, 19, 7]);
    assert_eq!(
        bytes(&DeviceMessage::Nack { what: What::Reset, reason: NackReason::EStopInputAsserted }, &mut buf),
        [3, 8, 17]
    );
    assert_eq!(postcard::to_slice(&HostMessage::Shutdown, &mut buf).unwrap(), [11]);
}

/// The longest frames, as docs/PROTOCOL.md gives them.
#[test]
fn readme_frame_limits() {
    assert_eq!((HOST_FRAME_MAX, DEVICE_FRAME_MAX), (163, 87));
}

/// A multi-frame-on-classic-CAN `Pose` with E at the identity orientation.
fn pose_message(seq: u32, t_us: u64) -> HostMessage {
    HostMessage::Pose(PoseMsg {
        seq,
        t_us,
        age_us: 3,
        position_m: [0.4, 0.1, 0.35],
        orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        incision: None,
    })
}

fn classic(id: u16, data: &[u8]) -> ClassicFrame {
    ClassicFrame::new(embedded_can::StandardId::new(id).unwrap(), data).unwrap()
}

fn fd(id: u16, data: &[u8]) -> FdFrame {
    FdFrame::new(embedded_can::StandardId::new(id).unwrap(), data).unwrap()
}

/// One strictness for every link: a message uses every byte in its canonical encoding.
/// CAN used to deliver single frames with trailing bytes and headers 0x01–0x3F, and
/// both links decoded overlong varints.
#[test]
fn every_link_refuses_trailing_bytes_odd_headers_and_overlong_varints() {
    let mut r = Reassembler::<HostMessage>::new();
    // `PathBegin { points: 1 }` is [2, 1]: as it is, it is delivered.
    assert_eq!(r.push(&classic(0x200, &[0x00, 2, 2, 1]), 0), Some(Ok(HostMessage::PathBegin { points: 1 })));
    // Trailing bytes after the message, a header 0x01–0x3F, an overlong varint: refused.
    assert!(matches!(r.push(&classic(0x200, &[0x00, 2, 2, 1, 0]), 0), Some(Err(_))));
    assert!(matches!(r.push(&classic(0x200, &[0x00, 3, 2, 1, 0]), 0), Some(Err(_))), "a byte past the message");
    for header in [0x01u8, 0x17, 0x3F] {
        assert!(matches!(r.push(&classic(0x200, &[header, 2, 2, 1]), 0), Some(Err(CanError::Malformed))));
    }
    assert!(matches!(r.push(&classic(0x200, &[0x00, 3, 2, 0x81, 0x00]), 0), Some(Err(CanError::Decode))));
    // CAN FD: only the zero padding a valid FD length needs.
    let pose = pose_message(1, 2);
    let frames = segment::<HostMessage, FdFrame>(&pose, 64).unwrap();
    assert_eq!(frames.len(), 1);
    let good = frames[0].data().to_vec();
    assert_eq!(r.push(&fd(0x100, &good), 0), Some(Ok(pose)));
    let mut padded = good.clone();
    padded.resize(64, 0);
    assert!(matches!(r.push(&fd(0x100, &padded), 0), Some(Err(CanError::Malformed))), "padding past the FD length");
    let mut dirty = good.clone();
    *dirty.last_mut().unwrap() = 1;
    if good.len() > 2 + good[1] as usize {
        assert!(matches!(r.push(&fd(0x100, &dirty), 0), Some(Err(_))), "non-zero padding");
    }
    // Serial: the same overlong varint inside a valid frame is refused too.
    let mut framed = vec![0u8; 32];
    let body = [2u8, 0x81, 0x00];
    let crc = protocol::frame::CRC32.checksum(&body).to_le_bytes();
    let raw: Vec<u8> = body.iter().chain(&crc).copied().collect();
    let n = cobs::encode(&raw, &mut framed[1..]);
    framed.truncate(n + 1);
    framed.push(0);
    let mut d = FrameDecoder::<HostMessage, HOST_FRAME_MAX>::new();
    let got = decode_all(&mut d, &framed);
    assert_eq!(got, vec![Err(FrameError::Decode)], "an overlong varint in a serial frame");
    // A multi-frame message whose last frame carries a byte too many is refused.
    let frames = segment::<HostMessage, ClassicFrame>(&pose, 8).unwrap();
    let mut r = Reassembler::<HostMessage>::new();
    for f in &frames[..frames.len() - 1] {
        assert_eq!(r.push(f, 0), None);
    }
    let last = frames.last().unwrap().data().to_vec();
    if last.len() < 8 {
        let mut longer = last.clone();
        longer.push(0);
        assert!(matches!(r.push(&classic(0x100, &longer), 0), Some(Err(CanError::Malformed))));
    }
}

/// Frames on identifiers the protocol does not use are ignored before they take a
/// reassembly slot: four foreign "first frames" no longer block a multi-frame `Pose`.
#[test]
fn foreign_identifiers_never_take_a_reassembly_slot() {
    let pose = pose_message(9, 1);
    let mut r = Reassembler::<HostMessage>::new();
    for id in [0x123u16, 0x124, 0x125, 0x126, 0x101, 0x7FF] {
        assert_eq!(
            r.push(&classic(id, &[0x40, 60, 0, 1, 2, 3, 4, 5]), 0),
            Some(Err(CanError::ForeignFrame)),
            "{id:#x}"
        );
    }
    let mut got = None;
    for f in segment::<HostMessage, ClassicFrame>(&pose, 8).unwrap() {
        got = r.push(&f, 10);
    }
    assert_eq!(got, Some(Ok(pose)));
}

/// `segment` takes only real frame lengths: 8 (classic) or a CAN FD length of 8–64.
#[test]
fn segment_refuses_capacities_that_are_no_frame_length() {
    for bad in [0usize, 3, 7, 9, 10, 33, 63, 65] {
        assert_eq!(segment::<HostMessage, FdFrame>(&HostMessage::Start, bad), Err(CanError::BadCapacity), "{bad}");
    }
    for good in [8usize, 12, 16, 20, 24, 32, 48, 64] {
        assert!(segment::<HostMessage, FdFrame>(&HostMessage::Start, good).is_ok(), "{good}");
    }
}

/// Found by fuzzing (`fuzz/artifacts/known/can_reassembly-two_frames_for_a_single_frame_message`):
/// a message that fits one frame, sent as a first frame and a continuation, was
/// delivered. One encoding of each message: it is refused.
#[test]
fn a_single_frame_message_in_two_frames_is_refused() {
    let mut r = Reassembler::<HostMessage>::new();
    assert_eq!(
        r.push(&classic(0x200, &[0x40, 0x07, 0x00, 0x02, 0xac, 0x02, 0xb5, 0x9f]), 0),
        Some(Err(CanError::Malformed))
    );
    assert!(!matches!(r.push(&classic(0x200, &[0x81, 0x79, 0x10]), 10), Some(Ok(_))));
    // Its canonical frame is taken.
    assert_eq!(
        r.push(&classic(0x200, &[0x00, 0x03, 0x02, 0xac, 0x02]), 20),
        Some(Ok(HostMessage::PathBegin { points: 300 }))
    );
}

/// The firmware's path (`seal_device_into`, then `encode_serialized` or
/// `segment_serialized` of those bytes) gives the very bytes of the generic one
/// (`seal_device`, then `encode` or `segment` of the envelope): with and without a key,
/// every message, counters across every varint length, sessions 0 and not.
#[test]
fn serialised_envelopes_are_the_envelopes_serialised() {
    let key = LinkKey::from_bytes([0x5a; 32]).unwrap();
    let counters = [1, 127, 128, 16_383, 16_384, 1 << 35, u64::MAX - 1, u64::MAX];
    for key in [None, Some(key.clone())] {
        for first in counters {
            for hello_counter in [None, Some(1u64), Some(1 << 40)] {
                let mut generic = Authenticator::new(key.clone(), first);
                if let Some(c) = hello_counter {
                    // The device's session is the counter of the last Hello it took.
                    let mut host = Authenticator::new(key.clone(), c);
                    let _ = generic.open_host(&host.seal_host(HostMessage::Hello(HELLO)));
                }
                let mut serialised = generic.clone();
                for m in device_messages() {
                    let frame = generic.seal_device(m);
                    let mut expected = [0u8; 256];
                    let expected = postcard::to_slice(&frame, &mut expected).unwrap();
                    let mut buf = [0u8; DEVICE_ENVELOPE_MAX];
                    let bytes = serialised.seal_device_into(&m, &mut buf).unwrap();
                    assert_eq!(bytes, &*expected, "{m:?} from counter {first}");

                    let mut framed = [0u8; DEVICE_FRAME_MAX];
                    let n = encode_serialized(bytes, &mut framed).unwrap();
                    assert_eq!(&framed[..n], &frame_of(&frame)[..], "{m:?}");

                    let id = protocol::can::CanMessage::can_id(&frame);
                    let classic = protocol::can::segment_serialized::<ClassicFrame>(id, bytes, 8).unwrap();
                    let classic_generic = segment::<_, ClassicFrame>(&frame, 8).unwrap();
                    assert_eq!(classic, classic_generic, "{m:?}");
                    let fd = protocol::can::segment_serialized::<FdFrame>(id, bytes, 64).unwrap();
                    assert_eq!(fd, segment::<_, FdFrame>(&frame, 64).unwrap(), "{m:?}");
                }
            }
        }
    }
    // Too small a buffer: nothing, and the counter does not move.
    let mut device = Authenticator::new(Some(key), 5);
    let mut small = [0u8; 4];
    assert!(device.seal_device_into(&DeviceMessage::Ack { what: What::Hello }, &mut small).is_none());
    let DeviceFrame::Sealed(s) = device.seal_device(DeviceMessage::Ack { what: What::Hello }) else { panic!("sealed") };
    assert_eq!(s.counter, 5);
}

/// `encode_serialized` is COBS: every body with zeros anywhere, up to the longest it
/// takes, frames as `encode` frames the same bytes (a byte array serialises as itself).
#[test]
fn encode_serialized_is_the_cobs_flavour() {
    let mut rng = Rng(0x1234_5678);
    for len in 0..=249usize {
        for _ in 0..20 {
            let body: Vec<u8> = (0..len).map(|_| if rng.below(4) == 0 { 0 } else { rng.byte() }).collect();
            let mut framed = [0u8; 300];
            let n = encode_serialized(&body, &mut framed).unwrap();
            // The generic path over a type that serialises as exactly these bytes.
            struct Raw<'a>(&'a [u8]);
            impl serde::Serialize for Raw<'_> {
                fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                    use serde::ser::SerializeTuple;
                    let mut t = s.serialize_tuple(self.0.len())?;
                    for b in self.0 {
                        t.serialize_element(b)?;
                    }
                    t.end()
                }
            }
            let mut expected = [0u8; 300];
            let m = encode(&Raw(&body), &mut expected).unwrap();
            assert_eq!(&framed[..n], &expected[..m], "{body:?}");
            // Too small a buffer by one byte: refused.
            assert!(encode_serialized(&body, &mut framed[..n - 1]).is_err());
        }
    }
    assert!(encode_serialized(&[1; 250], &mut [0u8; 300]).is_err(), "one COBS block at most");
}

/// The protocol document names the version and schema hash it describes: a change of
/// either must come with the document's update.
#[test]
fn the_protocol_document_names_this_version_and_schema_hash() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/PROTOCOL.md")).unwrap();
    let line = format!("protocol version {PROTOCOL_VERSION}, schema hash `{SCHEMA_HASH:#018x}`");
    assert!(doc.contains(&line), "docs/PROTOCOL.md must say: {line}");
}
