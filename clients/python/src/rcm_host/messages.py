"""The messages (docs/PROTOCOL.md, "Encoding"; Rust: ``protocol/src/messages.rs``).

Host → device messages are dataclasses with ``encode()`` (their postcard bytes);
device → host messages are decoded by :func:`decode_device_message`. All quantities
are SI (m, m/s, rad, rad/s); times are integer µs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Mapping, Optional, Sequence, Union

from .framing import crc32
from .postcard import DecodeError, Reader, Writer

#: The protocol version this package speaks (``protocol::PROTOCOL_VERSION``).
PROTOCOL_VERSION = 8
#: The schema hash of the definitions this package was written from
#: (``protocol::SCHEMA_HASH``; read it from the firmware's ``Ready``).
SCHEMA_HASH = 0xBA71_D76C_19DF_F92F

#: Points per ``PathPoints`` chunk.
PATH_CHUNK = 4

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class What(IntEnum):
    """A host message's index: which request an ``Ack`` or ``Nack`` answers."""

    HELLO = 0
    CONFIGURE = 1
    PATH_BEGIN = 2
    PATH_POINTS = 3
    PATH_COMMIT = 4
    START = 5
    STOP = 6
    ESTOP = 7
    RESET = 8
    POSE = 9
    HEARTBEAT = 10
    SHUTDOWN = 11
    RETRACT = 12
    GET_STATUS = 13


class Method(IntEnum):
    PAPER = 0
    PRECISE = 1


class Mode(IntEnum):
    LOCKSTEP = 0
    FREE_RUNNING = 1


class PathShape(IntEnum):
    POLYLINE = 0
    SMOOTH = 1


class FailsafeAction(IntEnum):
    HOLD = 0
    RETRACT = 1
    ESTOP = 2


class Trigger(IntEnum):
    TRACKING_LOST = 0
    LINK_SILENT = 1
    RCM_ERROR_LIMIT = 2


class State(IntEnum):
    IDLE = 0
    CONFIGURED = 1
    ARMED = 2
    RUNNING = 3
    HOLD = 4
    DONE = 5
    FAULT = 6
    ESTOP = 7
    RETRACTED = 8
    PAUSED = 9


class Phase(IntEnum):
    APPROACH = 0
    INSERTION = 1
    DONE = 2
    RETRACTION = 3
    RETRACTED = 4


class FaultCode(IntEnum):
    LINK_SILENT = 0
    RCM_ERROR_LIMIT = 1
    TRACKING_LOST = 2


class ConfigField(IntEnum):
    LAMBDA = 0
    GAMMA = 1
    BETA = 2
    V_TISSUE = 3
    PERIOD = 4
    TOOL_LENGTH = 5
    INCISION_POINT = 6
    PHASE_SWITCH_TOLERANCE = 7
    MAX_LINEAR_SPEED = 8
    MAX_ANGULAR_SPEED = 9
    MIN_LEVER_ARM = 10
    RCM_FAULT_LIMIT = 11
    POSE_TIMEOUT = 12
    LINK_TIMEOUT = 13
    ESTIMATOR_GAIN = 14
    ESTIMATOR_GATE_POSITION = 15
    ESTIMATOR_GATE_ROTATION = 16
    ESTIMATOR_MAX_PREDICTION = 17
    ESTIMATOR_ROBOT_LATENCY = 18
    ESTIMATOR_ROBOT_LAG = 19
    INCISION_NOISE = 20
    INCISION_JERK = 21
    INCISION_MAX_PREDICTION = 22
    RETRACT_SPEED = 23
    RETRACT_CLEARANCE = 24
    RESUME_TOLERANCE = 25
    FAILSAFE_TRACKING_LOST_AFTER = 26
    FAILSAFE_LINK_ESCALATE_AFTER = 27


class ConfigProblem(IntEnum):
    NON_FINITE = 0
    NOT_POSITIVE = 1
    NEGATIVE = 2
    OUT_OF_RANGE = 3
    TOO_LARGE = 4


class PathProblem(IntEnum):
    TOO_FEW_POINTS = 0
    TOO_MANY_POINTS = 1
    NON_FINITE_POINT = 2
    POINT_OUT_OF_RANGE = 3
    ZERO_LENGTH_SEGMENT = 4
    TOO_DENSE_FOR_SPEED = 5


class NackKind(IntEnum):
    """``NackReason``'s variants."""

    PROTOCOL_VERSION_MISMATCH = 0
    SCHEMA_MISMATCH = 1
    NO_HELLO = 2
    INVALID_CONFIG = 3
    WRONG_STATE = 4
    NO_UPLOAD_IN_PROGRESS = 5
    CHUNK_OUT_OF_ORDER = 6
    CHUNK_PAST_END = 7
    PATH_INCOMPLETE = 8
    PATH_CRC_MISMATCH = 9
    INVALID_PATH = 10
    NON_FINITE_POSE = 11
    NOT_UNIT_QUATERNION = 12
    SEQUENCE_NOT_INCREASING = 13
    STALE_POSE = 14
    POSE_REFUSED = 15
    LATCHED = 16
    ESTOP_INPUT_ASSERTED = 17
    SEQUENCE_JUMP = 18
    TIME_OUT_OF_RANGE = 19
    TIP_PAST_INCISION = 20
    UNAUTHENTICATED = 21
    REPLAYED = 22
    NO_KEY = 23
    OFF_PATH_TO_RESUME = 24


# Each NackReason variant's fields, in order: (name, kind), kind a width or an enum.
_Kind = Union[str, type[IntEnum]]
_NACK_FIELDS: dict[NackKind, tuple[tuple[str, _Kind], ...]] = {
    NackKind.PROTOCOL_VERSION_MISMATCH: (("device", "u16"),),
    NackKind.SCHEMA_MISMATCH: (("device", "u64"),),
    NackKind.INVALID_CONFIG: (("field", ConfigField), ("problem", ConfigProblem)),
    NackKind.WRONG_STATE: (("state", State),),
    NackKind.CHUNK_OUT_OF_ORDER: (("expected", "u16"),),
    NackKind.PATH_INCOMPLETE: (("received", "u16"),),
    NackKind.PATH_CRC_MISMATCH: (("computed", "u32"),),
    NackKind.INVALID_PATH: (("index", "u16"), ("problem", PathProblem)),
    NackKind.SEQUENCE_NOT_INCREASING: (("last", "u32"),),
    NackKind.SEQUENCE_JUMP: (("last", "u32"),),
    NackKind.TIME_OUT_OF_RANGE: (("last_t_us", "u64"),),
    NackKind.REPLAYED: (("last_counter", "u64"),),
    NackKind.OFF_PATH_TO_RESUME: (("error_um", "u32"),),
}


def _read_enum(r: Reader, enum: type[IntEnum]) -> IntEnum:
    index = r.variant()
    try:
        return enum(index)
    except ValueError:
        raise DecodeError(f"{enum.__name__} has no variant {index}") from None


def _read_kind(r: Reader, kind: _Kind) -> int:
    if isinstance(kind, str):
        return {"u16": r.u16, "u32": r.u32, "u64": r.u64}[kind]()
    return _read_enum(r, kind)


def _write_kind(w: Writer, kind: _Kind, value: int) -> None:
    if isinstance(kind, str):
        {"u16": w.u16, "u32": w.u32, "u64": w.u64}[kind](value)
    else:
        w.variant(int(kind(value)))


@dataclass(frozen=True)
class NackReason:
    """Why a request was refused: ``kind`` and its fields by name (e.g.
    ``NackReason(NackKind.SCHEMA_MISMATCH, {"device": 0x1234})``)."""

    kind: NackKind
    values: Mapping[str, int] = field(default_factory=dict)

    def __getitem__(self, name: str) -> int:
        return self.values[name]

    def encode_into(self, w: Writer) -> None:
        w.variant(int(self.kind))
        for name, kind in _NACK_FIELDS.get(self.kind, ()):
            _write_kind(w, kind, self.values[name])

    @staticmethod
    def read(r: Reader) -> NackReason:
        kind = NackKind(_read_enum(r, NackKind))
        values = {name: _read_kind(r, k) for name, k in _NACK_FIELDS.get(kind, ())}
        return NackReason(kind, values)

    def __str__(self) -> str:
        if not self.values:
            return self.kind.name
        inner = ", ".join(f"{k}={v!r}" for k, v in self.values.items())
        return f"{self.kind.name}({inner})"


# ---------------------------------------------------------------------------------
# Host → device


@dataclass(frozen=True)
class Hello:
    protocol_version: int = PROTOCOL_VERSION
    schema_hash: int = 0

    def encode_fields(self, w: Writer) -> None:
        w.u16(self.protocol_version).u64(self.schema_hash)

    @staticmethod
    def read(r: Reader) -> Hello:
        return Hello(r.u16(), r.u64())


@dataclass(frozen=True)
class Estimator:
    """The pose estimator's settings (``EstimatorMsg``)."""

    gain: float
    gate_position_m: float
    gate_rotation_rad: float
    max_prediction_s: float
    robot_latency_s: float = 0.0
    robot_lag_s: float = 0.0

    def encode_fields(self, w: Writer) -> None:
        for v in (self.gain, self.gate_position_m, self.gate_rotation_rad, self.max_prediction_s,
                  self.robot_latency_s, self.robot_lag_s):
            w.f32(v)


@dataclass(frozen=True)
class IncisionMotion:
    """A moving incision point (``IncisionMotionMsg``)."""

    observation_noise_m: float
    jerk_rms_m_s3: float
    max_prediction_s: float
    predict: bool

    def encode_fields(self, w: Writer) -> None:
        w.f32(self.observation_noise_m).f32(self.jerk_rms_m_s3).f32(self.max_prediction_s).boolean(self.predict)


@dataclass(frozen=True)
class Failsafe:
    """The failsafe ladder; the defaults are ``Failsafe::DEFAULT``."""

    tracking_lost_after_us: int = 500_000
    tracking_lost: FailsafeAction = FailsafeAction.RETRACT
    link_escalate_after_us: int = 2_000_000
    link_silent: FailsafeAction = FailsafeAction.RETRACT
    rcm_error_limit: FailsafeAction = FailsafeAction.HOLD

    def encode_fields(self, w: Writer) -> None:
        w.u32(self.tracking_lost_after_us).variant(int(self.tracking_lost))
        w.u32(self.link_escalate_after_us).variant(int(self.link_silent)).variant(int(self.rcm_error_limit))


@dataclass(frozen=True)
class Configure:
    """``Configure``. The defaults are the paper's scenario (``Config::DEFAULT``) and the
    firmware's ``Supervision::default()``.

    Wire order note: the fields are encoded in the order of the Rust struct
    (``protocol/src/messages.rs``), in which ``incision`` comes *last*, after
    ``failsafe``.
    """

    method: Method = Method.PRECISE
    lambda_per_s: float = 0.3
    gamma: float = 0.3
    beta_per_s: float = -10.0
    v_tissue_m_s: float = 0.001
    period_s: float = 0.1
    tool_length_m: float = 0.2
    incision_point_world_m: Vec3 = (0.45, 0.05, 0.10)
    phase_switch_tolerance_m: float = 1e-4
    max_linear_speed_m_s: float = 0.1
    max_angular_speed_rad_s: float = 1.0
    min_lever_arm_m: float = 1e-4
    rcm_fault_limit_m: float = 1e-3
    pose_timeout_us: int = 1_000_000
    link_timeout_us: int = 1_000_000
    mode: Mode = Mode.LOCKSTEP
    telemetry_every: int = 1
    estimator: Optional[Estimator] = None
    path_shape: PathShape = PathShape.SMOOTH
    retract_speed_m_s: float = 0.002
    retract_clearance_m: float = 0.005
    resume_tolerance_m: float = 5e-4
    failsafe: Failsafe = field(default_factory=Failsafe)
    incision: Optional[IncisionMotion] = None

    def encode_fields(self, w: Writer) -> None:
        w.variant(int(self.method))
        for v in (self.lambda_per_s, self.gamma, self.beta_per_s, self.v_tissue_m_s, self.period_s,
                  self.tool_length_m):
            w.f32(v)
        w.f32_array(self.incision_point_world_m, 3)
        for v in (self.phase_switch_tolerance_m, self.max_linear_speed_m_s, self.max_angular_speed_rad_s,
                  self.min_lever_arm_m, self.rcm_fault_limit_m):
            w.f32(v)
        w.u32(self.pose_timeout_us).u32(self.link_timeout_us)
        w.variant(int(self.mode)).u16(self.telemetry_every)
        w.option(self.estimator, lambda w_, e: e.encode_fields(w_))
        w.variant(int(self.path_shape))
        w.f32(self.retract_speed_m_s).f32(self.retract_clearance_m).f32(self.resume_tolerance_m)
        self.failsafe.encode_fields(w)
        w.option(self.incision, lambda w_, i: i.encode_fields(w_))


@dataclass(frozen=True)
class PathBegin:
    points: int

    def encode_fields(self, w: Writer) -> None:
        w.u16(self.points)


@dataclass(frozen=True)
class PathPoints:
    """One chunk: ``points`` holds 1..=4 points (insertion frame, m); the unused
    entries travel as zeros."""

    offset: int
    points: Sequence[Sequence[float]]

    def encode_fields(self, w: Writer) -> None:
        if not 1 <= len(self.points) <= PATH_CHUNK:
            raise ValueError(f"a chunk holds 1..={PATH_CHUNK} points")
        w.u16(self.offset).u8(len(self.points))
        padded = list(self.points) + [(0.0, 0.0, 0.0)] * (PATH_CHUNK - len(self.points))
        for p in padded:
            w.f32_array(p, 3)


@dataclass(frozen=True)
class PathCommit:
    crc: int

    def encode_fields(self, w: Writer) -> None:
        w.u32(self.crc)


@dataclass(frozen=True)
class IncisionObservation:
    """An observation of R sent with a ``Pose`` (``IncisionMsg``)."""

    position_m: Vec3
    age_us: int

    def encode_fields(self, w: Writer) -> None:
        w.f32_array(self.position_m, 3).u32(self.age_us)


@dataclass(frozen=True)
class Pose:
    """A measured pose of E: ``position_m`` (world), ``orientation_wxyz`` (world ← E)."""

    seq: int
    t_us: int
    age_us: int
    position_m: Sequence[float]
    orientation_wxyz: Sequence[float]
    incision: Optional[IncisionObservation] = None

    def encode_fields(self, w: Writer) -> None:
        w.u32(self.seq).u64(self.t_us).u32(self.age_us)
        w.f32_array(self.position_m, 3).f32_array(self.orientation_wxyz, 4)
        w.option(self.incision, lambda w_, i: i.encode_fields(w_))


@dataclass(frozen=True)
class _Unit:
    def encode_fields(self, w: Writer) -> None:
        pass


@dataclass(frozen=True)
class Start(_Unit):
    pass


@dataclass(frozen=True)
class Stop(_Unit):
    pass


@dataclass(frozen=True)
class EStop(_Unit):
    pass


@dataclass(frozen=True)
class Reset(_Unit):
    pass


@dataclass(frozen=True)
class Heartbeat(_Unit):
    pass


@dataclass(frozen=True)
class Shutdown(_Unit):
    pass


@dataclass(frozen=True)
class Retract(_Unit):
    pass


@dataclass(frozen=True)
class GetStatus(_Unit):
    """Asks for the device's state (since v8): answered ``Status``."""


HostMessage = Union[Hello, Configure, PathBegin, PathPoints, PathCommit, Start, Stop, EStop, Reset, Pose,
                    Heartbeat, Shutdown, Retract, GetStatus]

_HOST_INDEX: dict[type, What] = {
    Hello: What.HELLO,
    Configure: What.CONFIGURE,
    PathBegin: What.PATH_BEGIN,
    PathPoints: What.PATH_POINTS,
    PathCommit: What.PATH_COMMIT,
    Start: What.START,
    Stop: What.STOP,
    EStop: What.ESTOP,
    Reset: What.RESET,
    Pose: What.POSE,
    Heartbeat: What.HEARTBEAT,
    Shutdown: What.SHUTDOWN,
    Retract: What.RETRACT,
    GetStatus: What.GET_STATUS,
}


def what(message: HostMessage) -> What:
    """The index of a host message (what its ``Ack``/``Nack`` names)."""
    return _HOST_INDEX[type(message)]


def encode_host_message(message: HostMessage) -> bytes:
    """The postcard bytes of a host message (``protocol::encode`` before framing)."""
    w = Writer().variant(int(what(message)))
    message.encode_fields(w)
    return w.to_bytes()


def path_crc(points: Sequence[Sequence[float]]) -> int:
    """``PathCommit.crc``: CRC-32 of every coordinate's 4 LE f32 bytes, in order."""
    w = Writer()
    for p in points:
        w.f32_array(p, 3)
    return crc32(w.to_bytes())


def path_chunks(points: Sequence[Sequence[float]]) -> list[PathPoints]:
    """The ``PathPoints`` chunks of an upload."""
    return [PathPoints(i, list(points[i : i + PATH_CHUNK])) for i in range(0, len(points), PATH_CHUNK)]


# ---------------------------------------------------------------------------------
# Device → host


@dataclass(frozen=True)
class Ready:
    hello: Hello


@dataclass(frozen=True)
class HelloAck:
    hello: Hello


@dataclass(frozen=True)
class Ack:
    what: What


@dataclass(frozen=True)
class Nack:
    what: What
    reason: NackReason


@dataclass(frozen=True)
class Twist:
    """The command for one period: ``v_ee`` (m/s), ``w_ee`` (rad/s), both in E."""

    seq: int
    t_us: int
    v_ee: Vec3
    w_ee: Vec3

    @property
    def is_zero(self) -> bool:
        return all(c == 0.0 for c in self.v_ee + self.w_ee)


@dataclass(frozen=True)
class Telemetry:
    seq: int
    phase: Phase
    state: State
    e1: Vec3
    e2: Vec3
    rcm_error: float
    path_error: float
    s: float
    saturated: bool
    step_cycles: int


@dataclass(frozen=True)
class Fault:
    code: FaultCode


@dataclass(frozen=True)
class TimingStats:
    count: int
    mean_ns: int
    max_ns: int


@dataclass(frozen=True)
class Report:
    stack_used_bytes: int
    stack_size_bytes: int
    rx_overruns: int
    tx_frames_dropped: int
    control_overruns: int
    auth_refused: int
    period: TimingStats
    pose_to_twist: TimingStats


@dataclass(frozen=True)
class EStopInput:
    asserted: bool


@dataclass(frozen=True)
class Held:
    reason: NackReason


@dataclass(frozen=True)
class FailsafeTaken:
    """``DeviceMessage::Failsafe``."""

    trigger: Trigger
    action: FailsafeAction


@dataclass(frozen=True)
class Status:
    """The device's state (since v8): the reply to ``GetStatus``, and, in lockstep at rest
    with a fixed R (``DONE``, ``RETRACTED``), sent before each pose's zero twist.
    ``tip_inside``: a new approach would be refused; ``last_seq``: the last accepted pose's
    (0 if none)."""

    state: State
    phase: Phase
    tip_inside: bool
    last_seq: int


DeviceMessage = Union[Ready, HelloAck, Ack, Nack, Twist, Telemetry, Fault, Report, EStopInput, Held,
                      FailsafeTaken, Status]


def _vec3(r: Reader) -> Vec3:
    x, y, z = r.f32_array(3)
    return (x, y, z)


def _timing(r: Reader) -> TimingStats:
    return TimingStats(r.u32(), r.u32(), r.u32())


def read_device_message(r: Reader) -> DeviceMessage:
    """One device message from ``r`` (not checking that the bytes end there)."""
    index = r.variant()
    if index == 0:
        return Ready(Hello.read(r))
    if index == 1:
        return HelloAck(Hello.read(r))
    if index == 2:
        return Ack(What(_read_enum(r, What)))
    if index == 3:
        w = What(_read_enum(r, What))
        return Nack(w, NackReason.read(r))
    if index == 4:
        return Twist(r.u32(), r.u64(), _vec3(r), _vec3(r))
    if index == 5:
        return Telemetry(r.u32(), Phase(_read_enum(r, Phase)), State(_read_enum(r, State)), _vec3(r), _vec3(r),
                         r.f32(), r.f32(), r.f32(), r.boolean(), r.u32())
    if index == 6:
        return Fault(FaultCode(_read_enum(r, FaultCode)))
    if index == 7:
        return Report(r.u32(), r.u32(), r.u32(), r.u32(), r.u32(), r.u32(), _timing(r), _timing(r))
    if index == 8:
        return EStopInput(r.boolean())
    if index == 9:
        return Held(NackReason.read(r))
    if index == 10:
        return FailsafeTaken(Trigger(_read_enum(r, Trigger)), FailsafeAction(_read_enum(r, FailsafeAction)))
    if index == 11:
        return Status(State(_read_enum(r, State)), Phase(_read_enum(r, Phase)), r.boolean(), r.u32())
    raise DecodeError(f"DeviceMessage has no variant {index}")


def decode_device_message(data: bytes) -> DeviceMessage:
    """A device message from exactly its postcard bytes."""
    r = Reader(data)
    m = read_device_message(r)
    r.finish()
    return m


def encode_device_message(message: DeviceMessage) -> bytes:
    """The postcard bytes of a device message (for tests and simulators)."""
    w = Writer()
    if isinstance(message, (Ready, HelloAck)):
        w.variant(0 if isinstance(message, Ready) else 1)
        message.hello.encode_fields(w)
    elif isinstance(message, Ack):
        w.variant(2).variant(int(message.what))
    elif isinstance(message, Nack):
        w.variant(3).variant(int(message.what))
        message.reason.encode_into(w)
    elif isinstance(message, Twist):
        w.variant(4).u32(message.seq).u64(message.t_us).f32_array(message.v_ee, 3).f32_array(message.w_ee, 3)
    elif isinstance(message, Telemetry):
        w.variant(5).u32(message.seq).variant(int(message.phase)).variant(int(message.state))
        w.f32_array(message.e1, 3).f32_array(message.e2, 3)
        w.f32(message.rcm_error).f32(message.path_error).f32(message.s).boolean(message.saturated)
        w.u32(message.step_cycles)
    elif isinstance(message, Fault):
        w.variant(6).variant(int(message.code))
    elif isinstance(message, Report):
        w.variant(7)
        for v in (message.stack_used_bytes, message.stack_size_bytes, message.rx_overruns,
                  message.tx_frames_dropped, message.control_overruns, message.auth_refused):
            w.u32(v)
        for t in (message.period, message.pose_to_twist):
            w.u32(t.count).u32(t.mean_ns).u32(t.max_ns)
    elif isinstance(message, EStopInput):
        w.variant(8).boolean(message.asserted)
    elif isinstance(message, Held):
        w.variant(9)
        message.reason.encode_into(w)
    elif isinstance(message, FailsafeTaken):
        w.variant(10).variant(int(message.trigger)).variant(int(message.action))
    elif isinstance(message, Status):
        w.variant(11).variant(int(message.state)).variant(int(message.phase)).boolean(message.tip_inside)
        w.u32(message.last_seq)
    else:  # pragma: no cover
        raise TypeError(type(message))
    return w.to_bytes()
