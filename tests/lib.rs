//! Helpers shared by the integration tests.

use controller_core::Method;
use host_sim::closed_loop::sim::{RunReport, run};
use host_sim::scenarios::scenario::Scenario;

/// Runs the paper scenario with the given method, period (s) and tissue speed (m/s).
///
/// # Panics
/// If the scenario is refused: these are tests.
#[must_use]
pub fn paper_run(method: Method, ts: f32, v: f32) -> RunReport {
    let s = Scenario::paper().with(Some(method), Some(ts), Some(v));
    match run(&s) {
        Ok(r) => r,
        Err(e) => panic!("scenario refused: {e}"),
    }
}

/// A pose with E placed for a tool axis through R along world −z and the tip `depth`
/// (m) past R, then the orientation tilted by `tilt` rad about x about E: the axis then
/// misses R by ‖ER‖·sin(tilt).
#[must_use]
pub fn aligned_pose(seq: u32, t_us: u64, depth: f32, tilt: f32) -> protocol::PoseMsg {
    use nalgebra::{UnitQuaternion, Vector3};
    let c = controller_core::Config::default();
    let straight = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -core::f32::consts::FRAC_PI_2);
    let e = c.incision_point_world_m + (straight * Vector3::y()) * (depth - c.tool_length_m);
    let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt) * straight;
    let q = q.quaternion();
    protocol::PoseMsg {
        seq,
        t_us,
        age_us: 0,
        position_m: e.into(),
        orientation_wxyz: [q.w, q.i, q.j, q.k],
        incision: None,
    }
}

/// A straight path along the insertion frame's y axis (the tool axis when insertion
/// begins), 0.5 mm between points.
#[must_use]
pub fn straight_path(n: usize) -> Vec<nalgebra::Vector3<f32>> {
    (0..n).map(|i| nalgebra::Vector3::new(0.0, i as f32 * 5e-4, 0.0)).collect()
}

/// No new approach from inside the tissue, on any wire (in process or a real device):
/// with the tip past R, `Start` after `Stop`, after an EStop and `Reset`, and in `Done`
/// never restarts the approach. After `Stop` or `Reset` mid-insertion it resumes the
/// insertion (the telemetry says so); after the path or configuration is replaced, or in
/// `Done`, it is refused with `TipPastIncision` and the next pose gets a zero twist.
///
/// `session` is open (handshake, default configuration, [`straight_path`]`(40)`,
/// started) with telemetry on every step, and has seen no pose; `another` is a valid
/// configuration other than the one it opened with.
///
/// # Panics
/// When the device breaks the rule: this is a test.
pub fn check_no_new_approach_from_inside(session: &mut rcm_host::session::Session, another: &protocol::Configure) {
    use protocol::{DeviceMessage, HostMessage, NackReason, Phase, State, What};
    let zero = |t: &protocol::TwistMsg| t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0);
    let mut seq = 0u32;
    let mut pose = |s: &mut rcm_host::session::Session, depth: f32| {
        seq += 1;
        s.pose(aligned_pose(seq, u64::from(seq) * 100_000, depth, 0.0)).expect("one twist per pose")
    };
    let refused = Err(rcm_host::session::SessionError::Nack { what: What::Start, reason: NackReason::TipPastIncision });
    // Outside: Stop and Start restart the approach, as before.
    let r = pose(session, -2e-3);
    assert_eq!(r.telemetry.map(|t| t.phase), Some(Phase::Approach), "{r:?}");
    session.request(&HostMessage::Stop, What::Stop).expect("stop");
    session.request(&HostMessage::Start, What::Start).expect("a new approach from outside");
    // The tip at R: insertion begins. Stop, then Start resumes it.
    let r = pose(session, 0.0);
    assert_eq!(r.telemetry.map(|t| t.phase), Some(Phase::Insertion), "{r:?}");
    let r = pose(session, 1e-3);
    assert!(!zero(&r.twist) && r.telemetry.map(|t| t.phase) == Some(Phase::Insertion), "{r:?}");
    session.request(&HostMessage::Stop, What::Stop).expect("stop");
    assert!(zero(&pose(session, 1e-3).twist), "stopped");
    session.request(&HostMessage::Start, What::Start).expect("resume");
    let r = pose(session, 1e-3);
    assert!(!zero(&r.twist) && r.telemetry.map(|t| t.phase) == Some(Phase::Insertion), "resumed: {r:?}");
    // EStop, Reset, Start: the insertion again, never the approach.
    let estop = session.wire.exchange(&HostMessage::EStop);
    assert!(estop.contains(&DeviceMessage::Ack { what: What::EStop }), "{estop:?}");
    session.request(&HostMessage::Reset, What::Reset).expect("reset");
    session.request(&HostMessage::Start, What::Start).expect("resume after reset");
    let r = pose(session, 1.5e-3);
    assert_eq!(r.telemetry.map(|t| t.phase), Some(Phase::Insertion), "{r:?}");
    // A replaced configuration restarts the controller at the approach: refused.
    session.request(&HostMessage::Stop, What::Stop).expect("stop");
    session.request(&HostMessage::Configure(*another), What::Configure).expect("configure");
    assert_eq!(session.request(&HostMessage::Start, What::Start).map(|_| ()), refused);
    assert!(session.wire.state().is_none_or(|s| s == State::Armed), "state (unknown on a remote device)");
    let r = pose(session, 1.5e-3);
    assert!(zero(&r.twist) && r.telemetry.is_none(), "{r:?}");
    assert!(
        r.others.contains(&DeviceMessage::Nack {
            what: What::Pose,
            reason: NackReason::WrongState { state: State::Armed }
        })
    );
    // So does a new path; and `Done` is refused too. (A fresh upload is accepted: only
    // the approach is refused.)
    session.upload(&straight_path(40)).expect("upload");
    assert_eq!(session.request(&HostMessage::Start, What::Start).map(|_| ()), refused);
}

/// With the tip past the end of the path, the run is `Done`, and `Start` is refused
/// with `TipPastIncision`; poses get zero twists, each after a `Status` naming `Done`
/// (no step runs, so no telemetry), and `GetStatus` says `Done` with the tip inside.
/// `session` as for [`check_no_new_approach_from_inside`].
///
/// # Panics
/// When the device breaks the rule.
pub fn check_no_new_approach_from_done(session: &mut rcm_host::session::Session) {
    use protocol::{DeviceMessage, HostMessage, NackReason, Phase, State, StatusMsg, What};
    let zero = |t: &protocol::TwistMsg| t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0);
    // Along the path in steps shorter than the projection's window, to past its end.
    let mut seq = 0;
    let r = loop {
        seq += 1;
        let r = session.pose(aligned_pose(seq, u64::from(seq) * 100_000, (seq - 1) as f32 * 4e-4, 0.0)).expect("twist");
        if zero(&r.twist) || seq == 100 {
            break r;
        }
    };
    assert!(zero(&r.twist) && seq > 40, "{seq} {r:?}");
    assert!(session.wire.state().is_none_or(|s| s == State::Done), "state (unknown on a remote device)");
    assert_eq!(
        session.request(&HostMessage::Start, What::Start).map(|_| ()),
        Err(rcm_host::session::SessionError::Nack { what: What::Start, reason: NackReason::TipPastIncision })
    );
    assert!(session.wire.state().is_none_or(|s| s == State::Done), "state (unknown on a remote device)");
    let r = session.pose(aligned_pose(seq + 1, u64::from(seq + 1) * 100_000, 25e-3, 0.0)).expect("zero");
    assert!(zero(&r.twist) && r.telemetry.is_none(), "{r:?}");
    // A pose at rest is not used: the last accepted one is still the end's.
    let done = StatusMsg { state: State::Done, phase: Phase::Done, tip_inside: true, last_seq: seq };
    assert_eq!(r.others, [DeviceMessage::Status(done)], "the state with the zero twist at rest");
    assert_eq!(session.status(), Ok(done));
}

/// From `Done`, `Retract` withdraws (the twists move the tip back, the telemetry says
/// `Retraction`) until the tip is the clearance outside R (`Retracted`, zero twists);
/// then, the tip known to be out (`GetStatus` and the `Status` with each pose at rest say
/// so), `Start` begins a new approach. `session` as for
/// [`check_no_new_approach_from_done`], with the default retraction settings.
///
/// # Panics
/// When the device breaks the rule.
pub fn check_retraction_lets_a_new_approach_begin(session: &mut rcm_host::session::Session) {
    use protocol::{DeviceMessage, HostMessage, Phase, State, StatusMsg, What};
    let zero = |t: &protocol::TwistMsg| t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0);
    let mut seq = 0;
    let mut depth = 0.0f32;
    // To the end of the path, as in `check_no_new_approach_from_done`.
    loop {
        seq += 1;
        let r = session.pose(aligned_pose(seq, u64::from(seq) * 100_000, depth, 0.0)).expect("twist");
        if zero(&r.twist) || seq == 100 {
            break;
        }
        depth += 4e-4;
    }
    assert_eq!(session.request(&HostMessage::Retract, What::Retract).map(|_| ()), Ok(()));
    // Back along the path and out along the axis, in steps the window follows.
    let mut phases = Vec::new();
    for _ in 0..200 {
        seq += 1;
        depth -= 4e-4;
        let r = session.pose(aligned_pose(seq, u64::from(seq) * 100_000, depth, 0.0)).expect("twist");
        let phase = r.telemetry.map(|t| t.phase);
        if phase == Some(Phase::Retraction) {
            assert!(r.twist.v_ee.iter().any(|c| *c != 0.0), "retracting: {r:?}");
        }
        phases.push(phase);
        if phase == Some(Phase::Retracted) {
            assert!(zero(&r.twist), "{r:?}");
            break;
        }
    }
    assert_eq!(phases.last(), Some(&Some(Phase::Retracted)), "{phases:?}");
    assert!(depth < -5e-3 + 4e-4, "outside by the clearance: depth {depth}");
    assert!(session.wire.state().is_none_or(|s| s == State::Retracted), "state (unknown on a remote device)");
    let retracted = StatusMsg { state: State::Retracted, phase: Phase::Retracted, tip_inside: false, last_seq: seq };
    assert_eq!(session.status(), Ok(retracted));
    seq += 1;
    let r = session.pose(aligned_pose(seq, u64::from(seq) * 100_000, depth, 0.0)).expect("twist");
    assert!(zero(&r.twist) && r.telemetry.is_none(), "{r:?}");
    assert_eq!(r.others, [DeviceMessage::Status(retracted)], "at rest");
    session.request(&HostMessage::Start, What::Start).expect("a new approach once retracted");
    seq += 1;
    let r = session.pose(aligned_pose(seq, u64::from(seq) * 100_000, -2e-2, 0.0)).expect("twist");
    assert_eq!(r.telemetry.map(|t| t.phase), Some(Phase::Approach), "{r:?}");
}
