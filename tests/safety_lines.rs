//! The hardware safety lines, in process: the real `Firmware` over a virtual serial link,
//! with embedded-hal pins the test drives and reads.
//!
//! - The E-stop *pin* latches EStop in the same poll, the twist is zero and the host is
//!   told; `Reset` is refused until the pin is released.
//! - The motion-enable output is high only while Running with a fresh command (or, with
//!   a moving R, Paused with one): low at boot, Idle, Configured, Armed, Hold, Done,
//!   Fault, EStop, and when commands go stale.
//! - A property test over random sessions checks both against every state transition.
//! - Staleness with a device clock an hour off and drifting: still refused, both modes.

use std::cell::Cell;
use std::convert::Infallible;
use std::rc::Rc;

use controller_core::Config;
use embedded_hal::digital::{ErrorType, InputPin, OutputPin};
use firmware::{Clock, EStopPolarity, Firmware, SafetyLines, SerialLink};
use host_sim::scenarios::scenario::paper_initial_pose;
use nalgebra::Vector3;
use proptest::prelude::*;
use protocol::{DeviceMessage, HELLO, HostMessage, Mode, NackReason, PATH_CHUNK, PathPoints, PoseMsg, State, path_crc};
use rcm_host::keys::{HostAuth, random_key};
use rcm_host::link::{HostEnd, PipeEnd, SerialHost, pipe_pair};
use rcm_host::session::{DeviceClock, LinkKind, Session, Supervision, configure_message};

#[derive(Clone, Default)]
struct Wire(Rc<Cell<bool>>);

impl ErrorType for Wire {
    type Error = Infallible;
}

impl InputPin for Wire {
    fn is_high(&mut self) -> Result<bool, Infallible> {
        Ok(self.0.get())
    }
    fn is_low(&mut self) -> Result<bool, Infallible> {
        Ok(!self.0.get())
    }
}

impl OutputPin for Wire {
    fn set_low(&mut self) -> Result<(), Infallible> {
        self.0.set(false);
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Infallible> {
        self.0.set(true);
        Ok(())
    }
}

#[derive(Clone, Default)]
struct TestClock(Rc<Cell<u64>>);

impl Clock for TestClock {
    fn now_us(&mut self) -> u64 {
        self.0.get()
    }
}

/// A firmware with pins the test holds the other ends of.
struct Bench {
    fw: Firmware<SerialLink<PipeEnd>, TestClock, Wire, Wire, Wire>,
    host: SerialHost,
    auth: HostAuth,
    clock: TestClock,
    estop: Wire,
    enable: Wire,
    seq: u32,
}

impl Bench {
    fn new() -> Self {
        let (host, device) = pipe_pair();
        let (clock, estop, enable, led) =
            (TestClock::default(), Wire::default(), Wire(Rc::new(Cell::new(true))), Wire::default());
        let lines = SafetyLines::new(estop.clone(), EStopPolarity::ActiveHigh, enable.clone(), led);
        let key = random_key();
        let fw = Firmware::new(SerialLink::new(device), clock.clone(), lines, Some(key.clone()));
        let mut b = Self { fw, host: SerialHost::new(host), auth: HostAuth::new(key), clock, estop, enable, seq: 0 };
        b.fw.boot().unwrap();
        assert_eq!(b.replies(), vec![DeviceMessage::Ready(HELLO)]);
        b
    }

    fn replies(&mut self) -> Vec<DeviceMessage> {
        let now = self.clock.0.get();
        let frames: Vec<_> = std::iter::from_fn(|| self.host.receive(now)).collect();
        frames.iter().filter_map(|f| self.auth.open(f)).collect()
    }

    fn send(&mut self, m: &HostMessage) -> Vec<DeviceMessage> {
        let frame = self.auth.seal(m);
        self.host.send(&frame);
        self.fw.poll().unwrap();
        self.replies()
    }

    fn poll(&mut self) -> Vec<DeviceMessage> {
        self.fw.poll().unwrap();
        self.replies()
    }

    fn advance(&mut self, us: u64) {
        self.clock.0.set(self.clock.0.get() + us);
    }

    fn enable_high(&self) -> bool {
        self.enable.0.get()
    }

    fn state(&self) -> State {
        self.fw.app().state()
    }

    /// Hello, Configure (lockstep, pose timeout 100 ms), a straight 40-point path.
    fn arm(&mut self) {
        let sup = Supervision { pose_timeout_us: 100_000, ..Supervision::default() };
        self.send(&HostMessage::Hello(HELLO));
        self.send(&HostMessage::Configure(configure_message(&Config::default(), &sup)));
        self.arm_with_path();
    }

    /// Uploads and commits a straight 40-point path.
    fn arm_with_path(&mut self) {
        let points: Vec<Vector3<f32>> = (0..40).map(|i| Vector3::new(0.0, i as f32 * 5e-4, 0.0)).collect();
        self.send(&HostMessage::PathBegin { points: 40 });
        for (i, c) in points.chunks(PATH_CHUNK).enumerate() {
            let mut m =
                PathPoints { offset: (i * PATH_CHUNK) as u16, count: c.len() as u8, points: [[0.0; 3]; PATH_CHUNK] };
            for (slot, p) in m.points.iter_mut().zip(c) {
                *slot = [p.x, p.y, p.z];
            }
            self.send(&HostMessage::PathPoints(m));
        }
        let crc = path_crc(points.iter().map(|p| [p.x, p.y, p.z]));
        self.send(&HostMessage::PathCommit { crc });
        assert_eq!(self.state(), State::Armed);
    }

    /// A good pose 1 ms after the last event, at the device's time (the paper's initial
    /// pose: the approach moves; the controller needs time to increase).
    fn pose(&mut self) -> Vec<DeviceMessage> {
        self.advance(1_000);
        self.seq += 1;
        let (position_m, orientation_wxyz) =
            paper_initial_pose(&Config::default().incision_point_world_m.cast()).measured_raw();
        let t_us = self.clock.0.get();
        self.send(&HostMessage::Pose(PoseMsg {
            seq: self.seq,
            t_us,
            age_us: 0,
            position_m,
            orientation_wxyz,
            incision: None,
        }))
    }
}

fn twist_is_zero(m: &DeviceMessage) -> bool {
    matches!(m, DeviceMessage::Twist(t) if t.v_ee.iter().chain(&t.w_ee).all(|c| *c == 0.0))
}

#[test]
fn the_estop_pin_latches_in_the_same_poll_and_needs_release_and_reset() {
    let mut b = Bench::new();
    b.arm();
    b.send(&HostMessage::Start);
    b.advance(10_000);
    let r = b.pose();
    assert!(!twist_is_zero(r.last().unwrap()) && b.enable_high(), "running with a fresh command: {r:?}");

    b.estop.0.set(true);
    let r = b.poll();
    assert_eq!(b.state(), State::EStop, "latched in the very poll that saw the pin");
    assert!(!b.enable_high(), "motion enable low in the same poll");
    assert!(twist_is_zero(&r[0]), "{r:?}");
    assert_eq!(r[1], DeviceMessage::EStopInput { asserted: true });
    // Every pose now gets a zero twist; nothing moves while the pin is held.
    b.advance(10_000);
    let r = b.pose();
    assert!(twist_is_zero(r.last().unwrap()) && !b.enable_high());
    assert!(b.poll().is_empty(), "the assertion is reported once");
    // Reset is refused while the pin is asserted.
    let r = b.send(&HostMessage::Reset);
    assert_eq!(r, vec![DeviceMessage::Nack { what: protocol::What::Reset, reason: NackReason::EStopInputAsserted }]);
    assert_eq!(b.state(), State::EStop);
    // Released: reported, still latched until Reset.
    b.estop.0.set(false);
    assert_eq!(b.poll(), vec![DeviceMessage::EStopInput { asserted: false }]);
    assert_eq!(b.state(), State::EStop);
    assert!(matches!(b.send(&HostMessage::Reset)[..], [DeviceMessage::Ack { .. }]));
    assert_eq!(b.state(), State::Armed);
    assert!(!b.enable_high());
}

#[test]
fn an_estop_pin_held_at_boot_latches_before_hello() {
    let mut b = Bench::new();
    b.estop.0.set(true);
    let r = b.poll();
    assert_eq!(r[1..], [DeviceMessage::EStopInput { asserted: true }]);
    assert_eq!(b.state(), State::EStop);
    assert!(!b.enable_high());
}

#[test]
fn motion_enable_is_low_in_every_state_but_running_with_a_fresh_command() {
    let mut b = Bench::new();
    assert!(!b.enable_high(), "low at boot (the pin started high)");
    assert_eq!(b.state(), State::Idle);
    b.send(&HostMessage::Hello(HELLO));
    assert!(!b.enable_high());
    b.arm();
    assert!(!b.enable_high(), "Armed");
    b.send(&HostMessage::Start);
    assert!(!b.enable_high(), "Running, but no command yet");
    b.pose();
    assert!(b.enable_high(), "Running with a fresh command");
    // Stale by time: no pose for longer than the pose timeout (100 ms).
    b.advance(100_001);
    b.poll();
    assert_eq!(b.state(), State::Running);
    assert!(!b.enable_high(), "commands stale: low before any fault");
    b.pose();
    assert!(b.enable_high());
    // Hold: a bad pose.
    b.seq += 1;
    let bad = PoseMsg {
        seq: b.seq,
        t_us: 0,
        age_us: 0,
        position_m: [f32::NAN; 3],
        orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        incision: None,
    };
    b.send(&HostMessage::Pose(bad));
    assert_eq!(b.state(), State::Hold);
    assert!(!b.enable_high(), "Hold");
    b.pose();
    assert!(b.enable_high());
    // Stop → Armed.
    b.send(&HostMessage::Stop);
    assert!(!b.enable_high(), "Armed after Stop");
    // Link silence → Hold (the failsafe ladder's first step), the line low.
    b.send(&HostMessage::Start);
    b.pose();
    assert!(b.enable_high());
    b.advance(1_000_001);
    b.fw.tick().unwrap();
    assert_eq!(b.state(), State::Hold);
    assert!(!b.enable_high(), "Hold after a silent link");
    b.send(&HostMessage::Reset);
    b.send(&HostMessage::Stop);
    // EStop message.
    b.send(&HostMessage::Start);
    b.pose();
    assert!(b.enable_high());
    b.send(&HostMessage::EStop);
    assert!(!b.enable_high(), "EStop");
}

/// In a pause (`Stop` during insertion) the line is high only with a moving R, whose
/// steps keep the tool with it, and only while the command is fresh; with a fixed R a
/// paused device commands nothing and the line is low.
#[test]
fn motion_enable_in_a_pause_only_with_a_moving_r_and_a_fresh_command() {
    for moving in [false, true] {
        let mut b = Bench::new();
        let config =
            Config { incision: moving.then_some(controller_core::IncisionConfig::DEFAULT), ..Config::default() };
        let sup = Supervision { pose_timeout_us: 100_000, ..Supervision::default() };
        b.send(&HostMessage::Hello(HELLO));
        b.send(&HostMessage::Configure(configure_message(&config, &sup)));
        b.arm_with_path();
        b.send(&HostMessage::Start);
        let pose = |b: &mut Bench, depth: f32| {
            b.advance(1_000);
            b.seq += 1;
            let mut p = integration_tests::aligned_pose(b.seq, b.clock.0.get(), depth, 0.0);
            if moving {
                p.incision =
                    Some(protocol::IncisionMsg { position_m: config.incision_point_world_m.into(), age_us: 0 });
            }
            b.send(&HostMessage::Pose(p))
        };
        pose(&mut b, -5e-5);
        pose(&mut b, 1e-4);
        assert_eq!(b.state(), State::Running);
        assert!(b.enable_high(), "inserting");
        b.send(&HostMessage::Stop);
        assert_eq!(b.state(), State::Paused);
        assert!(!b.enable_high(), "moving {moving}: no command since the Stop");
        pose(&mut b, 1e-4);
        assert_eq!(b.state(), State::Paused);
        assert_eq!(b.enable_high(), moving, "a paused step");
        b.advance(100_001);
        b.poll();
        assert!(!b.enable_high(), "moving {moving}: the command stale");
    }
}

/// What a random session does next.
#[derive(Debug, Clone)]
enum Act {
    Hello,
    Arm,
    Start,
    Stop,
    EStop,
    Reset,
    Pose,
    BadPose,
    Pin(bool),
    Wait(u64),
    Tick,
}

fn act() -> impl Strategy<Value = Act> {
    prop_oneof![
        1 => Just(Act::Hello),
        1 => Just(Act::Arm),
        3 => Just(Act::Start),
        1 => Just(Act::Stop),
        1 => Just(Act::EStop),
        2 => Just(Act::Reset),
        6 => Just(Act::Pose),
        1 => Just(Act::BadPose),
        2 => any::<bool>().prop_map(Act::Pin),
        2 => (0u64..250_000).prop_map(Act::Wait),
        1 => Just(Act::Tick),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// After every step of a random session: the enable line is high only when Running
    /// with a command from the last pose timeout, never with the pin asserted; the pin
    /// asserted means EStop.
    #[test]
    fn the_lines_hold_their_rules_through_random_sessions(acts in proptest::collection::vec(act(), 1..60)) {
        let mut b = Bench::new();
        let mut last_command_us: Option<u64> = None;
        for a in acts {
            let replies = match a {
                Act::Hello => b.send(&HostMessage::Hello(HELLO)),
                Act::Arm => {
                    if matches!(b.state(), State::Idle | State::Configured | State::Armed) && b.fw.app().path().is_none() {
                        b.send(&HostMessage::Hello(HELLO));
                        b.arm_if_possible();
                    }
                    Vec::new()
                }
                Act::Start => b.send(&HostMessage::Start),
                Act::Stop => b.send(&HostMessage::Stop),
                Act::EStop => b.send(&HostMessage::EStop),
                Act::Reset => b.send(&HostMessage::Reset),
                Act::Pose => b.pose(),
                Act::BadPose => {
                    b.seq += 1;
                    let p = PoseMsg { seq: b.seq, t_us: 0, age_us: 0, position_m: [0.0; 3], orientation_wxyz: [2.0, 0.0, 0.0, 0.0], incision: None };
                    b.send(&HostMessage::Pose(p))
                }
                Act::Pin(level) => {
                    b.estop.0.set(level);
                    b.poll()
                }
                Act::Wait(us) => {
                    b.advance(us);
                    b.poll()
                }
                Act::Tick => {
                    b.fw.tick().unwrap();
                    b.replies()
                }
            };
            let now = b.clock.0.get();
            if b.state() == State::Running && replies.iter().any(|m| matches!(m, DeviceMessage::Twist(_)) && !twist_is_zero(m)) {
                last_command_us = Some(now);
            }
            if b.state() != State::Running {
                last_command_us = None;
            }
            let fresh = last_command_us.is_some_and(|t| now - t <= 100_000);
            if b.estop.0.get() {
                prop_assert_eq!(b.state(), State::EStop);
            }
            prop_assert!(!b.enable_high() || (b.state() == State::Running && fresh),
                "enable high in {:?} (fresh: {})", b.state(), fresh);
            prop_assert!(!(b.estop.0.get() && b.enable_high()));
            for m in &replies {
                if matches!(m, DeviceMessage::Twist(_)) && b.state() != State::Running && b.state() != State::Done {
                    prop_assert!(twist_is_zero(m), "{:?} sent {:?}", b.state(), m);
                }
            }
        }
    }
}

impl Bench {
    fn arm_if_possible(&mut self) {
        if self.fw.app().state() != State::EStop && self.fw.app().state() != State::Fault {
            self.arm();
        }
    }
}

/// With the device's clock an hour ahead and drifting 200 ppm, a pose older than the
/// timeout is still refused: lockstep by its `age_us`, free-running by its age plus the
/// time since it arrived on the device's clock.
#[test]
fn stale_poses_are_refused_whatever_the_device_clock() {
    let clock = DeviceClock { offset_us: 3_600_000_000, drift_ppm: 200.0 };
    let (position_m, orientation_wxyz) =
        paper_initial_pose(&Config::default().incision_point_world_m.cast()).measured_raw();
    let pose = |seq, t_us, age_us| PoseMsg { seq, t_us, age_us, position_m, orientation_wxyz, incision: None };
    let points: Vec<Vector3<f32>> = (0..40).map(|i| Vector3::new(0.0, i as f32 * 5e-4, 0.0)).collect();
    for kind in [LinkKind::Serial, LinkKind::Can] {
        // Lockstep.
        let sup = Supervision { pose_timeout_us: 50_000, ..Supervision::default() };
        let mut s = Session::connect_with_clock(kind, clock).unwrap();
        s.open(&configure_message(&Config::default(), &sup), &points).unwrap();
        let r = s.pose(pose(1, 100_000, 0)).unwrap();
        assert!(r.others.is_empty(), "fresh: {r:?}");
        let r = s.pose(pose(2, 200_000, 50_001)).unwrap();
        assert_eq!(r.others, vec![DeviceMessage::Nack { what: protocol::What::Pose, reason: NackReason::StalePose }]);
        assert_eq!(s.wire.state(), Some(State::Hold));

        // Free-running: fresh on arrival, stale 150 ms later on the device's clock.
        let sup = Supervision { mode: Mode::FreeRunning, pose_timeout_us: 150_000, ..Supervision::default() };
        let mut s = Session::connect_with_clock(kind, clock).unwrap();
        s.open(&configure_message(&Config::default(), &sup), &points).unwrap();
        s.wire.set_time(100_000);
        s.wire.exchange(&HostMessage::Pose(pose(1, 100_000, 20_000)));
        s.wire.set_time(200_000);
        let r = s.wire.tick();
        assert!(matches!(r.first(), Some(m @ DeviceMessage::Twist(_)) if !twist_is_zero(m)), "{kind:?} {r:?}");
        s.wire.set_time(231_000);
        let r = s.wire.tick();
        assert!(
            matches!(r.as_slice(), [m @ DeviceMessage::Twist(_), DeviceMessage::Held { reason: NackReason::StalePose }] if twist_is_zero(m)),
            "{kind:?} {r:?}"
        );
        assert_eq!(s.wire.state(), Some(State::Hold));
    }
}

/// The watchdog gate: fed only after a poll ran to its end, and, while a free-running
/// run controls, only while its control steps keep coming (one period plus 10 ms).
#[test]
fn the_watchdog_gate_needs_polls_and_control_steps() {
    let mut b = Bench::new();
    assert!(!b.fw.watchdog_may_feed(), "no poll yet");
    b.poll();
    assert!(b.fw.watchdog_may_feed());
    assert!(!b.fw.watchdog_may_feed(), "each check needs a new poll");
    // Free-running, Ts = 0.1 s (the default configuration).
    let sup = Supervision { mode: Mode::FreeRunning, ..Supervision::default() };
    b.send(&HostMessage::Hello(HELLO));
    b.send(&HostMessage::Configure(configure_message(&Config::default(), &sup)));
    b.arm_with_path();
    b.send(&HostMessage::Start);
    b.pose();
    for _ in 0..5 {
        b.advance(100_000);
        b.fw.tick().unwrap();
        b.poll();
        assert!(b.fw.watchdog_may_feed(), "steps on time");
    }
    // The timer stops being served: after one period plus 10 ms, no more feeding, even
    // though the loop and the link go on.
    b.advance(100_000);
    b.poll();
    assert!(b.fw.watchdog_may_feed(), "one period late is still within bounds");
    b.advance(10_001);
    b.poll();
    assert!(!b.fw.watchdog_may_feed(), "the control step stalled");
    // Stopped: no control is due, the gate opens again.
    b.send(&HostMessage::Stop);
    assert!(b.fw.watchdog_may_feed());
}

/// The control timer's period is `period_s` rounded to the µs: 0.01 s is 9,999.9998 µs
/// in f32, and truncating it ran the timer 100 ppm fast.
#[test]
fn the_control_period_is_rounded_not_truncated() {
    for (period_s, us) in [(0.01f32, 10_000u64), (0.02, 20_000), (0.005, 5_000), (0.1, 100_000), (0.001, 1_000)] {
        let mut b = Bench::new();
        b.send(&HostMessage::Hello(HELLO));
        let c = Config { period_s, ..Config::default() };
        let r = b.send(&HostMessage::Configure(configure_message(&c, &Supervision::default())));
        assert!(matches!(r[..], [DeviceMessage::Ack { .. }]), "{period_s}: {r:?}");
        assert_eq!(b.fw.app().period_us(), Some(us), "{period_s}");
    }
}
