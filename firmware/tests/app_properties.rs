//! The supervisor's invariants under any sequence of messages, valid or not: no panic,
//! one twist per lockstep pose with its seq, every twist finite and within the limits,
//! no motion while EStop or Fault is latched, and a failed upload never replaces the
//! committed path.

use firmware::{App, Clock, Outbox};
use proptest::prelude::*;
use protocol::{
    Configure, DeviceMessage, HELLO, Hello, HostMessage, Method, Mode, PATH_CHUNK, PathPoints, PoseMsg, State, path_crc,
};

struct NoClock;
impl Clock for NoClock {
    fn now_us(&mut self) -> u64 {
        0
    }
}

fn configure(v_tissue: f32, beta: f32) -> Configure {
    Configure {
        method: Method::Precise,
        lambda_per_s: 0.3,
        gamma: 0.3,
        beta_per_s: beta,
        v_tissue_m_s: v_tissue,
        period_s: 0.1,
        tool_length_m: 0.2,
        incision_point_world_m: [0.45, 0.05, 0.1],
        phase_switch_tolerance_m: 1e-4,
        max_linear_speed_m_s: 0.1,
        max_angular_speed_rad_s: 1.0,
        min_lever_arm_m: 1e-4,
        rcm_fault_limit_m: 1e-3,
        pose_timeout_us: 200_000,
        link_timeout_us: 1_000_000,
        mode: Mode::Lockstep,
        telemetry_every: 3,
        estimator: None,

        path_shape: protocol::PathShape::Smooth,
        retract_speed_m_s: 0.002,
        retract_clearance_m: 0.005,
        resume_tolerance_m: 5e-4,
        failsafe: protocol::Failsafe::DEFAULT,
        incision: None,
    }
}

#[derive(Debug, Clone)]
enum Op {
    Send(HostMessage),
    /// A realistic pose: next seq, now, the tool aimed at R from 0.26 m, jittered (m).
    GoodPose([f32; 3]),
    /// A complete upload of these points, with the right CRC (or a wrong one).
    Upload(Vec<[f32; 3]>, bool),
    Tick,
    Advance(u64),
}

fn coord() -> impl Strategy<Value = f32> {
    prop_oneof![8 => -0.05f32..0.05, 1 => Just(f32::NAN), 1 => Just(f32::INFINITY)]
}

fn pose() -> impl Strategy<Value = PoseMsg> {
    (
        0u32..40,
        0u64..3_000_000,
        prop::array::uniform3(-0.1f32..0.1),
        prop::array::uniform4(-1.0f32..1.0),
        any::<bool>(),
        coord(),
    )
        .prop_map(|(seq, t_us, d, q, normalise, junk)| {
            let n = q.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-6);
            let q = if normalise { q.map(|x| x / n) } else { q };
            let mut p = [0.37 + d[0], 0.1 + d[1], 0.35 + d[2]];
            if !junk.is_finite() {
                p[1] = junk;
            }
            PoseMsg { seq, t_us, age_us: 0, position_m: p, orientation_wxyz: q, incision: None }
        })
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        2 => Just(Op::Send(HostMessage::Hello(HELLO))),
        1 => any::<u64>().prop_map(|h| Op::Send(HostMessage::Hello(Hello { schema_hash: h, ..HELLO }))),
        2 => (prop_oneof![Just(0.001f32), Just(0.05), Just(f32::NAN)], prop_oneof![Just(-10.0f32), Just(-25.0)])
            .prop_map(|(v, b)| Op::Send(HostMessage::Configure(configure(v, b)))),
        1 => (0u16..700).prop_map(|n| Op::Send(HostMessage::PathBegin { points: n })),
        1 => (0u16..12, 0u8..6, prop::array::uniform4(prop::array::uniform3(coord())))
            .prop_map(|(offset, count, points)| Op::Send(HostMessage::PathPoints(PathPoints { offset, count, points }))),
        1 => any::<u32>().prop_map(|crc| Op::Send(HostMessage::PathCommit { crc })),
        2 => (prop::collection::vec(prop::array::uniform3(coord()), 0..12), any::<bool>()).prop_map(|(p, ok)| Op::Upload(p, ok)),
        2 => Just(Op::Send(HostMessage::Start)),
        1 => Just(Op::Send(HostMessage::Stop)),
        1 => Just(Op::Send(HostMessage::EStop)),
        1 => Just(Op::Send(HostMessage::Reset)),
        1 => Just(Op::Send(HostMessage::Heartbeat)),
        3 => pose().prop_map(|p| Op::Send(HostMessage::Pose(p))),
        8 => prop::array::uniform3(-1e-3f32..1e-3).prop_map(Op::GoodPose),
        1 => Just(Op::Tick),
        1 => (0u64..2_000_000).prop_map(Op::Advance),
    ]
}

/// The tool aimed at R = (0.45, 0.05, 0.1) along u0 = normalize(0.3, −0.2, −1), with E
/// 0.26 m back and jittered.
fn good_pose(seq: u32, t_us: u64, jitter: [f32; 3]) -> PoseMsg {
    use nalgebra::{UnitQuaternion, Vector3};
    let r = Vector3::new(0.45f32, 0.05, 0.1);
    let u = Vector3::new(0.3f32, -0.2, -1.0).normalize();
    let e = r - u * 0.26 + Vector3::from(jitter);
    let q = UnitQuaternion::rotation_between(&Vector3::y(), &u).unwrap_or_else(UnitQuaternion::identity);
    let q = q.quaternion();
    PoseMsg { seq, t_us, age_us: 0, position_m: e.into(), orientation_wxyz: [q.w, q.i, q.j, q.k], incision: None }
}

fn straight(n: usize) -> Vec<[f32; 3]> {
    (0..n).map(|i| [0.0, i as f32 * 5e-4, 0.0]).collect()
}

fn upload_messages(points: &[[f32; 3]], right_crc: bool) -> Vec<HostMessage> {
    let mut out = vec![HostMessage::PathBegin { points: points.len() as u16 }];
    for (i, c) in points.chunks(PATH_CHUNK).enumerate() {
        let mut p =
            PathPoints { offset: (i * PATH_CHUNK) as u16, count: c.len() as u8, points: [[0.0; 3]; PATH_CHUNK] };
        p.points[..c.len()].copy_from_slice(c);
        out.push(HostMessage::PathPoints(p));
    }
    let crc = path_crc(points.iter().copied());
    out.push(HostMessage::PathCommit { crc: if right_crc { crc } else { crc ^ 1 } });
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn supervisor_invariants(ops in prop::collection::vec(op(), 1..120), seed_upload in any::<bool>()) {
        let mut app = App::<64>::new();
        let mut clock = NoClock;
        let mut now = 0u64;
        let mut seq = 100u32;
        let mut moved = 0u32;
        // Our own model of the latch, independent of the app's state.
        let mut latched = false;
        let mut script: Vec<Op> = Vec::new();
        if seed_upload {
            // Often start from a good session so the deep states are reached.
            script.push(Op::Send(HostMessage::Hello(HELLO)));
            script.push(Op::Send(HostMessage::Configure(configure(0.001, -10.0))));
            script.push(Op::Upload(straight(10), true));
            script.push(Op::Send(HostMessage::Start));
        }
        script.extend(ops);
        for op in script {
            let messages = match op {
                Op::Send(m) => vec![m],
                Op::GoodPose(j) => {
                    seq += 1;
                    now += 100_000;
                    vec![HostMessage::Pose(good_pose(seq, now, j))]
                }
                Op::Upload(p, ok) => upload_messages(&p, ok),
                Op::Advance(dt) => {
                    now += dt;
                    continue;
                }
                Op::Tick => {
                    let mut out = Outbox::new();
                    app.tick(now, &mut clock, &mut out);
                    if out.iter().any(|o| matches!(o, DeviceMessage::Fault { .. })) {
                        latched = true;
                    }
                    for m in &out {
                        if let DeviceMessage::Twist(t) = m {
                            prop_assert!(t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0), "a lockstep tick only ever stops: {m:?}");
                        }
                    }
                    continue;
                }
            };
            for m in messages {
                let latched_before = latched;
                let path_before = app.path().cloned();
                let mut out = Outbox::new();
                app.handle(&m, now, &mut clock, &mut out);
                let twists: Vec<_> = out.iter().filter_map(|o| if let DeviceMessage::Twist(t) = o { Some(*t) } else { None }).collect();
                for t in &twists {
                    let v = t.v_ee.iter().map(|c| c * c).sum::<f32>().sqrt();
                    let w = t.w_ee.iter().map(|c| c * c).sum::<f32>().sqrt();
                    prop_assert!(v.is_finite() && w.is_finite() && v <= 0.1 && w <= 1.0, "{t:?}");
                    if latched_before || matches!(m, HostMessage::EStop) {
                        prop_assert!(v == 0.0 && w == 0.0, "motion while latched: {m:?} {t:?}");
                    }
                }
                if matches!(m, HostMessage::EStop) || out.iter().any(|o| matches!(o, DeviceMessage::Fault { .. })) {
                    latched = true;
                }
                if matches!(m, HostMessage::Reset) && out.iter().any(|o| matches!(o, DeviceMessage::Ack { .. })) {
                    latched = false;
                }
                prop_assert_eq!(latched, matches!(app.state(), State::EStop | State::Fault), "latch model vs app after {:?}", m);
                moved += u32::from(twists.iter().any(|t| t.v_ee.iter().chain(&t.w_ee).any(|c| *c != 0.0)));
                if let HostMessage::Pose(p) = m {
                    prop_assert_eq!(twists.len(), 1, "one twist per lockstep pose: {:?}", out);
                    prop_assert_eq!(twists[0].seq, p.seq);
                }
                let refused_commit = matches!(m, HostMessage::PathCommit { .. })
                    && out.iter().any(|o| matches!(o, DeviceMessage::Nack { .. }));
                if refused_commit || !matches!(m, HostMessage::PathCommit { .. } | HostMessage::Configure(_)) {
                    prop_assert_eq!(app.path().cloned(), path_before, "only a good commit changes the path");
                }
            }
        }
        MOVED.fetch_add(u64::from(moved), std::sync::atomic::Ordering::Relaxed);
    }
}

static MOVED: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// The random sessions do reach motion (so the invariants above are tested where they
/// matter); runs after the property test in the same binary.
#[test]
fn the_random_sessions_reach_motion() {
    supervisor_invariants();
    // 1,300–1,500 moving replies in a run (the cases are random, so is the count).
    assert!(MOVED.load(std::sync::atomic::Ordering::Relaxed) > 500, "{MOVED:?}");
}
