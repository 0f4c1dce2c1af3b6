//! The messages. Every number is SI (m, s, rad; times in µs as integers); every vector
//! says its frame. Arrays are fixed-size so that every message has a `MaxSize` and
//! decoding never allocates.

use postcard::experimental::max_size::MaxSize;
use postcard_schema::Schema;
use serde::{Deserialize, Serialize};

/// Points per [`HostMessage::PathPoints`] chunk.
pub const PATH_CHUNK: usize = 4;

/// Control laws, as in `controller_core::Method`.
///
/// The wire's own type, not the controller's: the wire's definitions are what
/// [`crate::SCHEMA_HASH`] hashes and what postcard encodes (by variant index), so they
/// change only with the protocol, never with the controller crate, which this crate does
/// not depend on. `firmware::wire` maps the two, one `match` each way; hosts name them
/// by the controller's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum Method {
    /// The paper's laws with the errata fixed.
    Paper,
    /// Exact pose increments (default).
    Precise,
}

/// How the precise method joins the path's points, as in `controller_core::PathShape`
/// (the paper's method always follows the polyline). The wire's own type, as
/// [`Method`] is, for the same reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum PathShape {
    /// Straight segments between the points.
    Polyline,
    /// A centripetal Catmull–Rom curve through the points, corners kept (default).
    Smooth,
}

/// How the device paces its control steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum Mode {
    /// One `Twist` for each accepted `Pose`, computed when the pose arrives.
    Lockstep,
    /// A periodic tick computes the twist from the latest pose; older than
    /// `pose_timeout_us`, it holds.
    FreeRunning,
}

/// `Hello`: the host's protocol version and schema hash.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub struct Hello {
    /// [`crate::PROTOCOL_VERSION`] of the host.
    pub protocol_version: u16,
    /// [`crate::SCHEMA_HASH`] of the host.
    pub schema_hash: u64,
}

/// `Configure`: the controller configuration and the supervisor's limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct Configure {
    /// Control laws.
    pub method: Method,
    /// λ, 1/s.
    pub lambda_per_s: f32,
    /// γ, dimensionless.
    pub gamma: f32,
    /// β, 1/s, in (−2/Ts, 0).
    pub beta_per_s: f32,
    /// Tip speed along the tissue, m/s.
    pub v_tissue_m_s: f32,
    /// Control period Ts, s.
    pub period_s: f32,
    /// Tool length along +y of E, m.
    pub tool_length_m: f32,
    /// Incision point R, world frame, m.
    pub incision_point_world_m: [f32; 3],
    /// Approach → insertion switch, and end-of-path tolerance, m.
    pub phase_switch_tolerance_m: f32,
    /// Linear speed limit of E, m/s.
    pub max_linear_speed_m_s: f32,
    /// Angular speed limit, rad/s.
    pub max_angular_speed_rad_s: f32,
    /// No tool rotation while the tip is closer than this to R, m.
    pub min_lever_arm_m: f32,
    /// `failsafe.rcm_error_limit` when the measured RCM error exceeds this with the tip inside, m.
    pub rcm_fault_limit_m: f32,
    /// A pose older than this is stale: Hold, µs. Its age is `age_us` when it arrives,
    /// plus the time since it arrived on the device's clock (free-running); the host's
    /// `t_us` is never compared with the device's clock.
    pub pose_timeout_us: u32,
    /// No message for this long while running: Hold, then `failsafe.link_silent` (µs, device clock).
    pub link_timeout_us: u32,
    /// Pacing.
    pub mode: Mode,
    /// Send a `Telemetry` every this many control steps (0: never).
    pub telemetry_every: u16,
    /// The pose estimator; `None` uses each measured pose as it is.
    pub estimator: Option<EstimatorMsg>,
    /// How the precise method joins the path's points.
    pub path_shape: PathShape,
    /// Retraction speed (tip along the path, then E along the axis), m/s.
    pub retract_speed_m_s: f32,
    /// Retraction ends with the tip this far outside R, m.
    pub retract_clearance_m: f32,
    /// A paused insertion resumes only within this of the path and of R, m.
    pub resume_tolerance_m: f32,
    /// What the device does when something fails ([`Failsafe`]).
    pub failsafe: Failsafe,
    /// A moving incision point, observed with each `Pose` ([`PoseMsg::incision`]);
    /// `None`: R is fixed at `incision_point_world_m`.
    pub incision: Option<IncisionMotionMsg>,
}

/// How the device follows a moving incision point (`controller_core::IncisionConfig`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct IncisionMotionMsg {
    /// RMS error of each coordinate of an observation of R, m.
    pub observation_noise_m: f32,
    /// RMS jerk of R the filter allows for, m/s³.
    pub jerk_rms_m_s3: f32,
    /// Longest time without an accepted observation of R, s.
    pub max_prediction_s: f32,
    /// Filter, predict and feed forward (`true`), or use the newest observation as it is.
    pub predict: bool,
}

/// A failsafe action, from the mildest: the most severe active one wins (PX4's
/// failsafe ladder).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, MaxSize, Schema)]
pub enum FailsafeAction {
    /// Zero twist, the motion line low; the run goes on when the trigger clears.
    Hold,
    /// Withdraw keeping the RCM (as `Retract`; along the tool axis only after an RCM
    /// error past its limit). Without fresh poses the device holds until they return,
    /// and then retracts: it never moves blind.
    Retract,
    /// Latched `Fault` (zero twist until `Reset`).
    EStop,
}

/// What triggered a failsafe action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum Trigger {
    /// No pose usable (stale, refused, tracking of the tool or of R lost) for longer
    /// than `tracking_lost_after_us`.
    TrackingLost,
    /// No message for `link_timeout_us` (Hold), and for `link_escalate_after_us` more
    /// (the configured action).
    LinkSilent,
    /// The measured RCM error exceeded `rcm_fault_limit_m` with the tip inside.
    RcmErrorLimit,
}

/// The failsafe ladder's settings: an action per trigger. Defaults
/// ([`Failsafe::DEFAULT`]): tracking lost for 0.5 s → Retract; link silent → Hold, and
/// Retract 2 s later; RCM limit → Hold (retraction along the tool axis only).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub struct Failsafe {
    /// No usable pose for this long: `tracking_lost`, µs.
    pub tracking_lost_after_us: u32,
    /// The action for [`Trigger::TrackingLost`].
    pub tracking_lost: FailsafeAction,
    /// After the link has been silent for `link_timeout_us` (Hold) and this much more:
    /// `link_silent`, µs.
    pub link_escalate_after_us: u32,
    /// The action for a link silent that long (at least Hold).
    pub link_silent: FailsafeAction,
    /// The action for [`Trigger::RcmErrorLimit`].
    pub rcm_error_limit: FailsafeAction,
}

impl Failsafe {
    /// The safe defaults (see the type's docs).
    pub const DEFAULT: Self = Self {
        tracking_lost_after_us: 500_000,
        tracking_lost: FailsafeAction::Retract,
        link_escalate_after_us: 2_000_000,
        link_silent: FailsafeAction::Retract,
        rcm_error_limit: FailsafeAction::Hold,
    };
}

impl Default for Failsafe {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// An observation of the incision point R by the tracker, sent with a `Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct IncisionMsg {
    /// R, world frame, m.
    pub position_m: [f32; 3],
    /// How long before the pose's `t_us` it was acquired, µs.
    pub age_us: u32,
}

/// The pose estimator's settings (`controller_core::EstimatorConfig`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct EstimatorMsg {
    /// Fraction of each measurement's innovation taken, in (0, 1].
    pub gain: f32,
    /// Position innovation beyond which a measurement is an outlier, m.
    pub gate_position_m: f32,
    /// Rotation innovation beyond which a measurement is an outlier, rad.
    pub gate_rotation_rad: f32,
    /// Longest time without an accepted measurement, s.
    pub max_prediction_s: f32,
    /// The robot's command latency the prediction assumes, s, in [0, 1].
    pub robot_latency_s: f32,
    /// The robot's first-order lag time constant the prediction assumes, s, in [0, 1].
    pub robot_lag_s: f32,
}

/// `PathPoints`: one chunk of the path upload.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct PathPoints {
    /// Index of the first point of this chunk.
    pub offset: u16,
    /// Points used in `points` (1..=[`PATH_CHUNK`]).
    pub count: u8,
    /// Points in the insertion frame, m; entries past `count` are ignored.
    pub points: [[f32; 3]; PATH_CHUNK],
}

/// `Pose`: the measured end-effector pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct PoseMsg {
    /// Strictly increasing sequence number.
    pub seq: u32,
    /// The control instant this pose is for, µs, on the host's clock. The controller
    /// uses only differences of these (lockstep); the device never compares it with
    /// its own clock.
    pub t_us: u64,
    /// How long before `t_us` the pose was acquired, µs: the tracker's latency plus the
    /// time since its last frame. A clock difference, so it needs no clock sync.
    pub age_us: u32,
    /// Position of E, world frame, m.
    pub position_m: [f32; 3],
    /// Orientation world ← E, unit quaternion `[w, x, y, z]`.
    pub orientation_wxyz: [f32; 4],
    /// The tracker's newest observation of the incision point, if it sees one (used
    /// only when `Configure.incision` is set). The tracker repeats its last one when it
    /// has no newer: the device ignores an observation not newer than the last.
    pub incision: Option<IncisionMsg>,
}

/// Host → device.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub enum HostMessage {
    /// Version and schema handshake; must come first.
    Hello(Hello),
    /// Configuration (Idle, Configured or Armed).
    Configure(Configure),
    /// Starts a path upload of `points` points.
    PathBegin {
        /// Number of points that will follow.
        points: u16,
    },
    /// One chunk of points.
    PathPoints(PathPoints),
    /// Ends the upload: `crc` is [`crate::path_crc`] of all points.
    PathCommit {
        /// CRC-32 of the points.
        crc: u32,
    },
    /// Start the approach (Armed).
    Start,
    /// Stop moving, back to Armed.
    Stop,
    /// Emergency stop: zero twist at once, latched until `Reset`.
    EStop,
    /// Clears a latched EStop or Fault.
    Reset,
    /// A measured pose.
    Pose(PoseMsg),
    /// Keeps the link alive.
    Heartbeat,
    /// Ends the session: the device answers `Ack`, then sends its `Report`; an
    /// emulated board then exits (status 0), a real one keeps running.
    Shutdown,
    /// Withdraw the tool, keeping the RCM: back along the path to R, then along the
    /// tool axis to `retract_clearance_m` outside R (Running, Hold, Done, or Armed after
    /// a `Stop`; again after a `Stop` during the retraction, it resumes it). The
    /// device then reports [`State::Retracted`], and a new `Start` may begin a new
    /// approach.
    Retract,
    /// Asks for the device's state (since v8): answered `Status` in every state once
    /// `Hello` succeeded, latched or not, and changes nothing.
    GetStatus,
}

impl HostMessage {
    /// Which request this is, as an `Ack` or `Nack` names it.
    #[must_use]
    pub fn what(&self) -> What {
        match self {
            Self::Hello(_) => What::Hello,
            Self::Configure(_) => What::Configure,
            Self::PathBegin { .. } => What::PathBegin,
            Self::PathPoints(_) => What::PathPoints,
            Self::PathCommit { .. } => What::PathCommit,
            Self::Start => What::Start,
            Self::Stop => What::Stop,
            Self::EStop => What::EStop,
            Self::Reset => What::Reset,
            Self::Pose(_) => What::Pose,
            Self::Heartbeat => What::Heartbeat,
            Self::Shutdown => What::Shutdown,
            Self::Retract => What::Retract,
            Self::GetStatus => What::GetStatus,
        }
    }
}

/// Which request an `Ack` or `Nack` answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum What {
    /// `Hello`.
    Hello,
    /// `Configure`.
    Configure,
    /// `PathBegin`.
    PathBegin,
    /// `PathPoints`.
    PathPoints,
    /// `PathCommit`.
    PathCommit,
    /// `Start`.
    Start,
    /// `Stop`.
    Stop,
    /// `EStop`.
    EStop,
    /// `Reset`.
    Reset,
    /// `Pose`.
    Pose,
    /// `Heartbeat`.
    Heartbeat,
    /// `Shutdown`.
    Shutdown,
    /// `Retract`.
    Retract,
    /// `GetStatus` (since v8; only ever refused with `NoHello`).
    GetStatus,
}

/// A configuration field, for [`NackReason::InvalidConfig`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum ConfigField {
    /// λ.
    Lambda,
    /// γ.
    Gamma,
    /// β.
    Beta,
    /// v_tissue.
    VTissue,
    /// Ts.
    Period,
    /// Tool length.
    ToolLength,
    /// Incision point.
    IncisionPoint,
    /// Phase switch tolerance.
    PhaseSwitchTolerance,
    /// Linear speed limit.
    MaxLinearSpeed,
    /// Angular speed limit.
    MaxAngularSpeed,
    /// Minimum lever arm.
    MinLeverArm,
    /// RCM fault limit.
    RcmFaultLimit,
    /// Pose timeout.
    PoseTimeout,
    /// Link timeout.
    LinkTimeout,
    /// Estimator gain.
    EstimatorGain,
    /// Estimator position gate.
    EstimatorGatePosition,
    /// Estimator rotation gate.
    EstimatorGateRotation,
    /// Estimator prediction limit.
    EstimatorMaxPrediction,
    /// Estimator's robot latency.
    EstimatorRobotLatency,
    /// Estimator's robot lag time constant.
    EstimatorRobotLag,
    /// Incision point observation noise.
    IncisionNoise,
    /// Incision point jerk.
    IncisionJerk,
    /// Incision point prediction limit.
    IncisionMaxPrediction,
    /// Retraction speed.
    RetractSpeed,
    /// Retraction clearance.
    RetractClearance,
    /// Resume tolerance.
    ResumeTolerance,
    /// `failsafe.tracking_lost_after_us`.
    FailsafeTrackingLostAfter,
    /// `failsafe.link_escalate_after_us`.
    FailsafeLinkEscalateAfter,
}

/// What is wrong with a configuration field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum ConfigProblem {
    /// NaN or infinite.
    NonFinite,
    /// Must be > 0.
    NotPositive,
    /// Must be ≥ 0.
    Negative,
    /// Outside its range (β in (−2/Ts, 0), λ·Ts < 2, λγ·Ts < 2, estimator gain in
    /// (0, 1], estimator prediction limit at least Ts).
    OutOfRange,
    /// Must be below the tool length.
    TooLarge,
}

/// What is wrong with an uploaded path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum PathProblem {
    /// Fewer than 2 points.
    TooFewPoints,
    /// More points than the device holds.
    TooManyPoints,
    /// NaN or infinite coordinate.
    NonFinitePoint,
    /// Farther than 10 m from R.
    PointOutOfRange,
    /// Two consecutive points closer than 1 µm.
    ZeroLengthSegment,
    /// At the configured speed and period the tip would outrun the projection window.
    TooDenseForSpeed,
}

/// Why a request was refused: something a user can act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum NackReason {
    /// The host speaks another protocol version.
    ProtocolVersionMismatch {
        /// The device's version.
        device: u16,
    },
    /// Host and device were built from different message definitions.
    SchemaMismatch {
        /// The device's schema hash.
        device: u64,
    },
    /// `Hello` must come first.
    NoHello,
    /// A configuration value is invalid.
    InvalidConfig {
        /// Which field.
        field: ConfigField,
        /// What is wrong.
        problem: ConfigProblem,
    },
    /// Not allowed in the current state.
    WrongState {
        /// The state the device is in.
        state: State,
    },
    /// `PathPoints` or `PathCommit` without a `PathBegin`.
    NoUploadInProgress,
    /// A chunk's offset is not the next expected point.
    ChunkOutOfOrder {
        /// The offset the device expected.
        expected: u16,
    },
    /// A chunk reaches past the size announced by `PathBegin`, or has a bad count.
    ChunkPastEnd,
    /// `PathCommit` before all points arrived.
    PathIncomplete {
        /// Points received.
        received: u16,
    },
    /// The CRC of the received points differs from the one in `PathCommit`.
    PathCrcMismatch {
        /// The CRC the device computed.
        computed: u32,
    },
    /// The path is invalid.
    InvalidPath {
        /// Index of the first bad point (or the segment's first point).
        index: u16,
        /// What is wrong.
        problem: PathProblem,
    },
    /// A pose number is NaN or infinite.
    NonFinitePose,
    /// The pose's quaternion is not unit.
    NotUnitQuaternion,
    /// `seq` did not increase.
    SequenceNotIncreasing {
        /// The last accepted `seq`.
        last: u32,
    },
    /// The pose is older than `pose_timeout_us`.
    StalePose,
    /// The controller refused the pose (tool pointing away from R, E at R, time not
    /// increasing, tracking of the tool or of R lost).
    PoseRefused,
    /// EStop or Fault is latched: send `Reset`.
    Latched,
    /// `Reset` while the hardware E-stop input is still asserted: release it first.
    EStopInputAsserted,
    /// `seq` jumped more than [`crate::MAX_SEQ_STEP`] past the last accepted one: refused,
    /// and the last accepted `seq` stays the reference.
    SequenceJump {
        /// The last accepted `seq`.
        last: u32,
    },
    /// Lockstep: `t_us` is not after the last accepted pose's, or more than
    /// `link_timeout_us` after it (or, for the first pose of a run, past
    /// [`crate::MAX_FIRST_T_US`]): refused, the reference stays.
    TimeOutOfRange {
        /// The last accepted pose's `t_us` (0 before the first).
        last_t_us: u64,
    },
    /// `Start` would begin a new approach while the tip is past the incision point (the
    /// run reached insertion or the end of the path): the approach's first twists pull
    /// the tool towards R without the insertion's RCM guarantee. From inside, `Start`
    /// only resumes an insertion that was stopped (same path, same insertion frame).
    TipPastIncision,
    /// The frame has no tag (a plain message other than `EStop`) or a tag that does not
    /// match: not from a holder of the link key. Nothing was done; counted.
    Unauthenticated,
    /// The frame's counter is not above the last one accepted: a replay, a reordered
    /// frame or a duplicate. Nothing was done; counted.
    Replayed {
        /// The last counter accepted.
        last_counter: u64,
    },
    /// The device has no link key (its key page is blank): it takes only `EStop`.
    NoKey,
    /// The first pose after a resume found the tip farther from the path, or the tool
    /// axis farther from R, than `resume_tolerance_m`: the device is stopped again
    /// (Armed, the tip inside). `Retract` withdraws along the tool axis from there.
    OffPathToResume {
        /// The larger of the two distances, µm (saturating).
        error_um: u32,
    },
}

/// Supervisor state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum State {
    /// Waiting for `Hello` and `Configure`.
    Idle,
    /// Valid configuration, no path.
    Configured,
    /// Configuration and path committed: `Start` allowed.
    Armed,
    /// Running the controller.
    Running,
    /// Running, but the last pose was stale or invalid: zero twist.
    Hold,
    /// End of the path: zero twist.
    Done,
    /// Latched fault: zero twist until `Reset`.
    Fault,
    /// Latched emergency stop: zero twist until `Reset`.
    EStop,
    /// Retraction done: the tip is outside R by the clearance; zero twist. `Start`
    /// begins a new approach.
    Retracted,
    /// `Stop` during insertion: paused at the arc length reached, no progress along the
    /// path. With a moving incision point the poses are still stepped and the tool is
    /// kept with R (at zero tissue speed: R's velocity fed forward, the path offset and
    /// the RCM miss corrected); with a fixed R the twist is zero. `Start` resumes,
    /// `Retract` withdraws.
    Paused,
}

/// Controller phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum Phase {
    /// Approach.
    Approach,
    /// Insertion.
    Insertion,
    /// End of path.
    Done,
    /// Withdrawing (along the path back to R, then along the tool axis).
    Retraction,
    /// Outside R by the clearance.
    Retracted,
}

/// Why the device faulted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub enum FaultCode {
    /// No message within `link_timeout_us` while running.
    LinkSilent,
    /// The measured RCM error exceeded `rcm_fault_limit_m` in insertion.
    RcmErrorLimit,
    /// No usable pose for `failsafe.tracking_lost_after_us` (with the action EStop).
    TrackingLost,
}

/// `Twist`: the command for one period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct TwistMsg {
    /// `seq` of the pose it answers.
    pub seq: u32,
    /// `t_us` of that pose.
    pub t_us: u64,
    /// Linear velocity of E, E frame, m/s.
    pub v_ee: [f32; 3],
    /// Angular velocity, E frame, rad/s.
    pub w_ee: [f32; 3],
}

/// `Telemetry`: what the controller saw.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct TelemetryMsg {
    /// `seq` of the pose.
    pub seq: u32,
    /// Controller phase.
    pub phase: Phase,
    /// Supervisor state.
    pub state: State,
    /// e1 = y × u_er (E frame).
    pub e1: [f32; 3],
    /// e2, m (ᵉTR in approach, d = T − S in insertion, insertion frame).
    pub e2: [f32; 3],
    /// Measured RCM error, m.
    pub rcm_error: f32,
    /// Measured path error, m.
    pub path_error: f32,
    /// Arc length s, m.
    pub s: f32,
    /// Whether the twist was limited by the velocity limits.
    pub saturated: bool,
    /// Cycles (or instructions under emulation) spent in the control step; 0 if the
    /// board has no counter.
    pub step_cycles: u32,
}

/// `Status` (since v8): the device's state, whether or not a control step runs. The
/// reply to `GetStatus`, and, at rest with a fixed R (`Done`, `Retracted`), sent before
/// the zero `Twist` of each pose in lockstep, so that a host sees the state every period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub struct StatusMsg {
    /// Supervisor state.
    pub state: State,
    /// Controller phase (`Approach` until a path has been run).
    pub phase: Phase,
    /// The tip has been past R since the last retraction (or boot): `Start` would be
    /// refused with `TipPastIncision` except to resume a pause.
    pub tip_inside: bool,
    /// `seq` of the last accepted pose, 0 if none yet.
    pub last_seq: u32,
}

/// Device → host.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub enum DeviceMessage {
    /// Sent once at boot.
    Ready(Hello),
    /// The handshake succeeded.
    HelloAck(Hello),
    /// A request was carried out.
    Ack {
        /// Which.
        what: What,
    },
    /// A request was refused.
    Nack {
        /// Which.
        what: What,
        /// Why.
        reason: NackReason,
    },
    /// The command for one period.
    Twist(TwistMsg),
    /// Controller telemetry.
    Telemetry(TelemetryMsg),
    /// A latched fault.
    Fault {
        /// Why.
        code: FaultCode,
    },
    /// The board's resource and timing report, sent after the `Ack` to `Shutdown`.
    Report(BoardReport),
    /// The hardware E-stop input changed: `asserted` latches EStop (with a zero twist
    /// before this message); after `asserted: false` a `Reset` may clear the latch.
    EStopInput {
        /// Whether the input is now asserted.
        asserted: bool,
    },
    /// Free-running: a control tick held (zero twist just before) for this reason: the
    /// latest pose went stale, or the controller refused it. Unsolicited, never the reply
    /// to a request.
    Held {
        /// Why.
        reason: NackReason,
    },
    /// A failsafe action was taken (or escalated) for this trigger. Sent once per
    /// transition, before the twist it concerns.
    Failsafe {
        /// What triggered it.
        trigger: Trigger,
        /// What the device does now.
        action: FailsafeAction,
    },
    /// The device's state (since v8): see [`StatusMsg`].
    Status(StatusMsg),
}

/// Durations of one kind measured on the device's own clock, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub struct TimingStats {
    /// How many were measured.
    pub count: u32,
    /// Their mean, ns (0 if none).
    pub mean_ns: u32,
    /// The largest, ns; for the control period, the largest |interval − period|.
    pub max_ns: u32,
}

/// What a board measured about itself since boot ([`DeviceMessage::Report`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize, Schema)]
pub struct BoardReport {
    /// Deepest stack use seen since boot (painted-stack high-water mark), bytes.
    pub stack_used_bytes: u32,
    /// Stack size, bytes.
    pub stack_size_bytes: u32,
    /// Received bytes (serial) or frames (CAN) lost: the receive queue was full or the
    /// peripheral overran.
    pub rx_overruns: u32,
    /// Replies (serial frames) or CAN frames dropped because the transmit queue had no
    /// room for them.
    pub tx_frames_dropped: u32,
    /// Control-timer periods that passed with no control step (the step before ran
    /// over, or the loop was late).
    pub control_overruns: u32,
    /// Frames refused by authentication (no tag, a bad tag, a replayed counter, or no
    /// key on the device).
    pub auth_refused: u32,
    /// Intervals between the starts of consecutive free-running control steps:
    /// `mean_ns` their mean, `max_ns` the largest deviation from `period_s`.
    pub period: TimingStats,
    /// From the last byte (or frame) of a `Pose` received to the first byte (or frame) of
    /// its `Twist` handed to the transmitter, lockstep mode.
    pub pose_to_twist: TimingStats,
}
