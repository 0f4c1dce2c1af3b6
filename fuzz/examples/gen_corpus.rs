//! Writes the seed corpus under `corpus/<target>/`: real frames and messages made with
//! the protocol crate, CAN segmentations, and whole valid sessions for `app_session`.
//!
//! Run from `fuzz/`: `cargo run --example gen_corpus`. Deterministic: running it again
//! rewrites the same files.

use std::fs;
use std::path::Path;

use controller_core::Config;
use embedded_can::Frame;
use firmware::wire::{Supervision, configure_message};
use protocol::can::{ClassicFrame, FdFrame, segment};
use protocol::{
    DEVICE_FRAME_MAX, DeviceMessage, HELLO, HOST_FRAME_MAX, Hello, HostMessage, Mode, NackReason, PathPoints, Phase,
    PoseMsg, State, StatusMsg, TelemetryMsg, TwistMsg, What, encode,
};
use rcm_fuzz::app_ops::{self, CfgOp, Dt, Op, PoseOp, PoseSrc, SeqOp, TimeOp, UploadOp};
use rcm_fuzz::can_input::{self, CanInput, FrameIn};
use rcm_fuzz::{bytes_of, paper_initial_pose};

fn write(dir: &str, name: &str, bytes: &[u8]) {
    let d = Path::new("corpus").join(dir);
    fs::create_dir_all(&d).expect("corpus directory");
    fs::write(d.join(name), bytes).expect("corpus file");
}

fn frame<T: serde::Serialize>(m: &T) -> Vec<u8> {
    let mut buf = [0u8; 256];
    let n = encode(m, &mut buf).expect("encodes");
    buf[..n].to_vec()
}

fn host_messages() -> Vec<(&'static str, HostMessage)> {
    let (position_m, orientation_wxyz) = paper_initial_pose();
    let configure = configure_message(&Config::default(), &Supervision::default());
    let free = configure_message(
        &Config { estimator: Some(controller_core::EstimatorConfig::OPTICAL_TRACKER), ..Config::default() },
        &Supervision { mode: Mode::FreeRunning, telemetry_every: 5, ..Supervision::default() },
    );
    vec![
        ("hello", HostMessage::Hello(HELLO)),
        ("configure", HostMessage::Configure(configure)),
        ("configure_free", HostMessage::Configure(free)),
        ("path_begin", HostMessage::PathBegin { points: 8 }),
        (
            "path_points",
            HostMessage::PathPoints(PathPoints {
                offset: 4,
                count: 3,
                points: [[0.0, 2e-3, 0.0], [0.0, 2.5e-3, 0.0], [0.0, 3e-3, 0.0], [0.0; 3]],
            }),
        ),
        ("path_commit", HostMessage::PathCommit { crc: 0xDEAD_BEEF }),
        ("start", HostMessage::Start),
        ("estop", HostMessage::EStop),
        (
            "pose_readme",
            HostMessage::Pose(PoseMsg {
                seq: 1,
                t_us: 100_000,
                age_us: 15_000,
                position_m: [0.4, 0.1, 0.35],
                orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
                incision: None,
            }),
        ),
        (
            "pose_initial",
            HostMessage::Pose(PoseMsg {
                seq: 7,
                t_us: 1 << 40,
                age_us: 0,
                position_m,
                orientation_wxyz,
                incision: None,
            }),
        ),
        ("shutdown", HostMessage::Shutdown),
        ("retract", HostMessage::Retract),
        ("get_status", HostMessage::GetStatus),
    ]
}

fn device_messages() -> Vec<(&'static str, DeviceMessage)> {
    vec![
        ("ready", DeviceMessage::Ready(HELLO)),
        ("nack", DeviceMessage::Nack { what: What::Pose, reason: NackReason::TimeOutOfRange { last_t_us: u64::MAX } }),
        (
            "twist",
            DeviceMessage::Twist(TwistMsg { seq: 9, t_us: 900_000, v_ee: [1e-3, -2e-3, 0.0], w_ee: [0.0, 0.01, -0.5] }),
        ),
        (
            "telemetry",
            DeviceMessage::Telemetry(TelemetryMsg {
                seq: 9,
                phase: Phase::Insertion,
                state: State::Running,
                e1: [1e-4, 0.0, -1e-4],
                e2: [0.0, 1e-3, 0.0],
                rcm_error: 2e-5,
                path_error: 1e-5,
                s: 3e-3,
                saturated: true,
                step_cycles: 12_345,
            }),
        ),
        (
            "status",
            DeviceMessage::Status(StatusMsg {
                state: State::Done,
                phase: Phase::Done,
                tip_inside: true,
                last_seq: 4_321,
            }),
        ),
    ]
}

fn serial_and_messages() {
    let mut stream = Vec::new();
    for (name, m) in host_messages() {
        let f = frame(&m);
        assert!(f.len() <= HOST_FRAME_MAX);
        write("serial_frame", &format!("host_{name}"), &f);
        write("message_decode", &format!("host_{name}"), &bytes_of(&m));
        stream.extend_from_slice(&f);
    }
    for (name, m) in device_messages() {
        let f = frame(&m);
        assert!(f.len() <= DEVICE_FRAME_MAX);
        write("serial_frame", &format!("device_{name}"), &f);
        write("message_decode", &format!("device_{name}"), &bytes_of(&m));
    }
    // The envelopes the links carry: sealed (a test key, counters as on the wire) and
    // the plain EStop.
    let key = protocol::LinkKey::from_bytes([0x5a; 32]).unwrap();
    let mut host = protocol::Authenticator::new(Some(key.clone()), 1_765_000_000_000_000);
    let mut device = protocol::Authenticator::new(Some(key), 1);
    for (name, m) in host_messages() {
        let sealed = host.seal_host(m);
        write("serial_frame", &format!("sealed_host_{name}"), &frame(&sealed));
        write("message_decode", &format!("sealed_host_{name}"), &bytes_of(&sealed));
    }
    for (name, m) in device_messages() {
        let sealed = device.seal_device(m);
        write("serial_frame", &format!("sealed_device_{name}"), &frame(&sealed));
        write("message_decode", &format!("sealed_device_{name}"), &bytes_of(&sealed));
    }
    let estop = protocol::HostFrame::Plain(protocol::HostMessage::EStop);
    write("serial_frame", "plain_estop", &frame(&estop));
    write("message_decode", "plain_estop", &bytes_of(&estop));
    // Garbage, an oversize run, then frames.
    let mut noisy = vec![0x13, 0x37, 0x00, 0x00];
    noisy.extend(std::iter::repeat_n(0x55, 120));
    noisy.extend_from_slice(&stream[..stream.len().min(200)]);
    write("serial_frame", "noisy_stream", &noisy);
    write("serial_frame", "session_stream", &stream);
}

fn frames_of<F: Frame>(m: &HostMessage, cap: usize, dt_us: u64) -> Vec<FrameIn> {
    let id = protocol::can::CanMessage::can_id(m);
    segment::<HostMessage, F>(m, cap)
        .expect("segments")
        .iter()
        .map(|f| FrameIn { expire: false, dt_us, id, data: f.data().to_vec() })
        .collect()
}

fn device_frames_of<F: Frame>(m: &DeviceMessage, cap: usize) -> Vec<FrameIn> {
    let id = protocol::can::CanMessage::can_id(m);
    segment::<DeviceMessage, F>(m, cap)
        .expect("segments")
        .iter()
        .map(|f| FrameIn { expire: true, dt_us: 100, id, data: f.data().to_vec() })
        .collect()
}

fn can() {
    let msgs = host_messages();
    let get = |n: &str| msgs.iter().find(|(k, _)| *k == n).map(|(_, m)| *m).expect("message");
    // Classic: a pose (6 frames), EStop, Configure, interleaved with a Twist.
    let mut classic = CanInput { fd: false, frames: Vec::new() };
    classic.frames.extend(frames_of::<ClassicFrame>(&get("pose_readme"), 8, 250));
    classic.frames.extend(frames_of::<ClassicFrame>(&get("estop"), 8, 10));
    let mut cfg = frames_of::<ClassicFrame>(&get("configure"), 8, 120);
    let twist = device_frames_of::<ClassicFrame>(&device_messages()[2].1, 8);
    cfg.splice(2..2, twist);
    classic.frames.extend(cfg);
    write("can_reassembly", "classic_session", &can_input::encode(&classic));
    // Classic: a pose with a frame lost, then a pose too slow (past 20 ms).
    let mut lossy = CanInput { fd: false, frames: frames_of::<ClassicFrame>(&get("pose_initial"), 8, 100) };
    lossy.frames.remove(3);
    let mut slow = frames_of::<ClassicFrame>(&get("pose_readme"), 8, 5_000);
    slow[5].dt_us = 30_000;
    lossy.frames.extend(slow);
    write("can_reassembly", "classic_damaged", &can_input::encode(&lossy));
    // FD: single-frame pose and configure, Telemetry back, a 12-byte segmentation.
    let mut fd = CanInput { fd: true, frames: Vec::new() };
    fd.frames.extend(frames_of::<FdFrame>(&get("pose_initial"), 64, 1_000));
    fd.frames.extend(frames_of::<FdFrame>(&get("configure"), 64, 1_000));
    fd.frames.extend(frames_of::<FdFrame>(&get("configure_free"), 12, 50));
    fd.frames.extend(device_frames_of::<FdFrame>(&device_messages()[3].1, 64));
    fd.frames.extend(frames_of::<FdFrame>(&get("path_points"), 16, 50));
    write("can_reassembly", "fd_session", &can_input::encode(&fd));
}

fn pose(src: PoseSrc) -> Op {
    Op::Pose(PoseOp { src, seq: SeqOp::Next, t: TimeOp::Period, age_us: None, jitter: None, device_dt: Dt::Period })
}

fn app() {
    let upload = |n: u8| Op::Upload(UploadOp { n, spacing: 4, bend: 0, chunk: 3, stop_after: 0, bad_crc: false });
    let open = |c: CfgOp, n: u8| vec![Op::Hello, Op::Configure(c), upload(n), Op::Start];
    let lockstep = CfgOp { telemetry_every: 1, ..CfgOp::default() };
    // Lockstep: aligned at R, insertion to the end of a short path, Stop/Start, EStop,
    // Reset, resume.
    let mut s = open(lockstep.clone(), 4);
    s.extend([
        pose(PoseSrc::Aligned { depth: -200, tilt: 0 }),
        pose(PoseSrc::Aligned { depth: 0, tilt: 0 }),
        Op::Run(10),
        Op::Stop,
        Op::Start,
        Op::Run(5),
        Op::EStop,
        pose(PoseSrc::Robot),
        Op::Reset,
        Op::Start,
        Op::Run(40),
        // `GetStatus` (no operation of its own, so that the known inputs keep their
        // meaning): any message, from its bytes.
        Op::Raw(bytes_of(&HostMessage::GetStatus)),
        Op::Start,
        Op::Shutdown,
    ]);
    write("app_session", "lockstep_insertion", &app_ops::encode(&s));
    // Lockstep from the paper's initial pose: the approach, a retry, a stale pose.
    let mut s = open(CfgOp { telemetry_every: 3, paper: true, ..CfgOp::default() }, 10);
    s.extend([
        pose(PoseSrc::Initial),
        Op::Run(30),
        pose(PoseSrc::Repeat),
        Op::Pose(PoseOp {
            src: PoseSrc::Robot,
            seq: SeqOp::Next,
            t: TimeOp::Period,
            age_us: Some(2_000_000),
            jitter: Some([3, -2, 1, 5, 0, -5, 2]),
            device_dt: Dt::Millis(100),
        }),
        Op::Run(3),
        Op::Wait(Dt::Millis(1_500)),
        Op::Tick(Dt::Zero),
        Op::Reset,
        Op::Start,
        Op::Run(2),
    ]);
    write("app_session", "lockstep_approach_fault", &app_ops::encode(&s));
    // Free-running with the estimator: poses and ticks, the E-stop input, Reset refused
    // while it is held, then released.
    let mut s = open(CfgOp { free_running: true, estimator: true, telemetry_every: 2, ..CfgOp::default() }, 6);
    s.extend([
        pose(PoseSrc::Aligned { depth: 0, tilt: 0 }),
        Op::Tick(Dt::Period),
        Op::Run(12),
        Op::EStopInput(true),
        Op::Reset,
        Op::EStopInput(false),
        Op::Reset,
        Op::Start,
        Op::Run(6),
        Op::Tick(Dt::Millis(2_000)),
    ]);
    write("app_session", "free_running_estop_input", &app_ops::encode(&s));
    // Handshake trouble and bad uploads.
    let s = vec![
        Op::Configure(CfgOp::default()),
        Op::BadHello { version_delta: 1, hash_xor: 0 },
        Op::Hello,
        Op::Configure(CfgOp { tweaks: vec![(2, -40)], ..CfgOp::default() }),
        Op::Configure(CfgOp::default()),
        Op::PathBegin(40),
        Op::PathBegin(3),
        Op::PathPoints { offset: 0, count: 2, points: [[0.0, 0.0, 0.0], [0.0, 1e-3, 0.0], [0.0; 3], [0.0; 3]] },
        Op::PathPoints { offset: 2, count: 1, points: [[0.0, 1e-3, 0.0], [0.0; 3], [0.0; 3], [0.0; 3]] },
        Op::PathCommit(None),
        Op::Upload(UploadOp { n: 5, spacing: 2, bend: 3, chunk: 1, stop_after: 0, bad_crc: true }),
        upload(5),
        Op::Start,
        pose(PoseSrc::Aligned { depth: 0, tilt: 20 }),
        Op::BadHello { version_delta: 0, hash_xor: 1 },
        pose(PoseSrc::Robot),
        Op::Hello,
        Op::Start,
        Op::Raw(bytes_of(&HostMessage::Hello(Hello { protocol_version: 2, ..HELLO }))),
        Op::Raw(bytes_of(&HostMessage::Heartbeat)),
    ];
    write("app_session", "handshake_and_uploads", &app_ops::encode(&s));
}

fn main() {
    println!("HOST_FRAME_MAX = {HOST_FRAME_MAX}, DEVICE_FRAME_MAX = {DEVICE_FRAME_MAX}");
    serial_and_messages();
    can();
    app();
    // path_config takes `arbitrary` input: a few plain seeds.
    write("path_config", "zeros", &[0u8; 64]);
    let mut ramp: Vec<u8> = (0..=255u8).collect();
    ramp.extend((0..=255u8).rev());
    write("path_config", "ramp", &ramp);
    let mut floats = Vec::new();
    for x in [0.0f32, 5e-4, 1e-3, 0.1, 0.2, 0.45, 0.05, -10.0, 1.0] {
        floats.extend_from_slice(&x.to_le_bytes());
    }
    write("path_config", "floats", &floats);
}
