"""A host session over a byte stream (docs/PROTOCOL.md, "A session").

Every request gets exactly one *final* reply, which comes last: a ``Twist`` with the
pose's ``seq`` for a ``Pose``; ``HelloAck`` or ``Nack`` for ``Hello``; ``Ack`` or
``Nack`` for everything else. The session reads until it, and re-sends (in a new
envelope) when it did not come within ``reply_timeout_s``.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass, field
from typing import Optional, Protocol, Sequence

from .auth import AuthRefused, HostAuthenticator, decode_device_envelope, plain_host
from .framing import DEVICE_FRAME_MAX, FrameDecoder, encode_frame
from .messages import (
    PROTOCOL_VERSION,
    SCHEMA_HASH,
    Ack,
    Configure,
    DeviceMessage,
    EStop,
    Fault,
    GetStatus,
    Heartbeat,
    Hello,
    HelloAck,
    HostMessage,
    IncisionObservation,
    Nack,
    NackKind,
    NackReason,
    PathBegin,
    PathCommit,
    Pose,
    Ready,
    Report,
    Reset,
    Retract,
    Shutdown,
    Start,
    State,
    Status,
    Stop,
    Telemetry,
    Twist,
    What,
    path_chunks,
    path_crc,
    what,
)
from .postcard import DecodeError


class Transport(Protocol):
    """What a session needs of a link: a stream socket's ``sendall``/``recv``/``settimeout``."""

    def sendall(self, data: bytes, /) -> None: ...

    def recv(self, bufsize: int, /) -> bytes: ...

    def settimeout(self, value: Optional[float], /) -> None: ...


class SessionError(Exception):
    """A session failed."""


class NackError(SessionError):
    """The device refused a request."""

    def __init__(self, what: What, reason: NackReason, replies: Sequence[DeviceMessage] = ()) -> None:
        super().__init__(f"{what.name} refused: {reason}")
        self.what = what
        self.reason = reason
        self.replies = list(replies)


class NoAnswer(SessionError):
    """No final reply after every retry."""


class KeyMismatch(SessionError):
    """Frames came and none authenticated: the device holds another key."""


class DeviceRebooted(SessionError):
    """A ``Ready`` came in the middle of a session."""


class LinkClosed(SessionError):
    """The other end closed the link."""


@dataclass
class PoseReply:
    """What one pose got: its twist, its telemetry if any (a step ran), its ``Status`` if
    any (at rest with a fixed R: ``DONE`` or ``RETRACTED``, no step), everything else that
    came (``Nack``, ``Fault``, ``Failsafe``...)."""

    twist: Twist
    telemetry: Optional[Telemetry] = None
    others: list[DeviceMessage] = field(default_factory=list)
    status: Optional[Status] = None

    @property
    def state(self) -> Optional[State]:
        """The device's state after this pose, where a reply names it: the telemetry's, the
        status's, or a ``WrongState`` refusal's."""
        if self.telemetry is not None:
            return self.telemetry.state
        if self.status is not None:
            return self.status.state
        nack = self.nack
        if nack is not None and nack.kind == NackKind.WRONG_STATE:
            return State(nack["state"])
        return None

    @property
    def nack(self) -> Optional[NackReason]:
        """The reason the pose was refused, if it was."""
        for m in self.others:
            if isinstance(m, Nack) and m.what == What.POSE:
                return m.reason
        return None


def _ignorable_nack(m: DeviceMessage) -> bool:
    """A ``Nack(Replayed)`` or ``Nack(Unauthenticated)`` is never the answer to a request."""
    return isinstance(m, Nack) and m.reason.kind in (NackKind.REPLAYED, NackKind.UNAUTHENTICATED)


class Session:
    """One host session with a device on ``link``, holding the link ``key``.

    ``first_counter``: the host's first envelope counter (default: µs since the epoch).
    """

    def __init__(
        self,
        link: Transport,
        key: bytes,
        *,
        first_counter: Optional[int] = None,
        reply_timeout_s: float = 2.0,
        retries: int = 3,
        hello: Optional[Hello] = None,
    ) -> None:
        self.link = link
        self.auth = HostAuthenticator(key, first_counter)
        self.reply_timeout_s = reply_timeout_s
        self.retries = retries
        self.hello_message = hello or Hello(PROTOCOL_VERSION, SCHEMA_HASH)
        self.decoder = FrameDecoder(DEVICE_FRAME_MAX)
        self.decode_errors = 0
        self.ready: Optional[Hello] = None
        self.next_seq = 1
        self._pending: list[DeviceMessage] = []

    # -- the wire ------------------------------------------------------------------

    def send_raw(self, frame: bytes) -> None:
        """Writes bytes to the link as they are (e.g. a ready-made frame)."""
        self.link.sendall(frame)

    def send(self, message: HostMessage) -> None:
        """Seals ``message`` in a new envelope and sends it."""
        self.link.sendall(encode_frame(self.auth.seal(message)))

    def send_plain(self, message: HostMessage) -> None:
        """Sends ``message`` in a plain envelope (the device takes only ``EStop`` so)."""
        self.link.sendall(encode_frame(plain_host(message)))

    def receive(self, timeout_s: float) -> Optional[DeviceMessage]:
        """The next message the host takes, or ``None`` after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not self._pending:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.link.settimeout(left)
            try:
                data = self.link.recv(4096)
            except (socket.timeout, TimeoutError):
                return None
            if not data:
                raise LinkClosed("the device closed the link")
            for body in self.decoder.feed(data):
                try:
                    env = decode_device_envelope(body)
                except (DecodeError, ValueError):
                    self.decode_errors += 1
                    continue
                try:
                    self._pending.append(self.auth.open(env))
                except AuthRefused:
                    continue
        return self._pending.pop(0)

    def wait_ready(self, timeout_s: float = 10.0) -> Hello:
        """Waits for the device's boot ``Ready``; its version and schema hash."""
        deadline = time.monotonic() + timeout_s
        while True:
            m = self.receive(max(0.0, deadline - time.monotonic()))
            if m is None:
                if self.auth.refused and not self.auth.opened:
                    raise KeyMismatch("every frame from the device failed authentication: it holds another key")
                raise NoAnswer("no Ready from the device")
            if isinstance(m, Ready):
                self.ready = m.hello
                return m.hello

    # -- requests ------------------------------------------------------------------

    def exchange(self, message: HostMessage, *, plain: bool = False) -> list[DeviceMessage]:
        """Sends ``message`` and returns every message up to and including its final
        reply, re-sending in a new envelope while none came."""
        w = what(message)
        opened_before = self.auth.opened
        refused_before = self.auth.refused
        for _attempt in range(1 + self.retries):
            if plain:
                self.send_plain(message)
            else:
                self.send(message)
            replies: list[DeviceMessage] = []
            deadline = time.monotonic() + self.reply_timeout_s
            while True:
                m = self.receive(max(0.0, deadline - time.monotonic()))
                if m is None:
                    break
                if isinstance(m, Ready):
                    raise DeviceRebooted(f"the device rebooted during {w.name}")
                if isinstance(m, Nack) and _ignorable_nack(m):
                    if m.reason.kind == NackKind.REPLAYED:
                        self.auth.skip_past(m.reason["last_counter"])
                    continue
                replies.append(m)
                if self._is_final(message, m):
                    return replies
        if self.auth.refused > refused_before and self.auth.opened == opened_before:
            raise KeyMismatch(f"{w.name}: every frame from the device failed authentication")
        raise NoAnswer(f"{w.name}: no final reply after {1 + self.retries} attempts")

    @staticmethod
    def _is_final(message: HostMessage, m: DeviceMessage) -> bool:
        w = what(message)
        if isinstance(message, Pose):
            return isinstance(m, Twist) and m.seq == message.seq
        if isinstance(message, Hello) and isinstance(m, HelloAck):
            return True
        if isinstance(message, GetStatus) and isinstance(m, Status):
            return True
        return isinstance(m, (Ack, Nack)) and m.what == w

    def request(self, message: HostMessage) -> list[DeviceMessage]:
        """:meth:`exchange`, raising :class:`NackError` unless it was acknowledged."""
        replies = self.exchange(message)
        final = replies[-1]
        if isinstance(final, Nack):
            raise NackError(final.what, final.reason, replies)
        return replies

    def hello(self, hello: Optional[Hello] = None) -> Hello:
        """The handshake; the device's ``HelloAck``."""
        final = self.request(hello or self.hello_message)[-1]
        assert isinstance(final, HelloAck)
        return final.hello

    def configure(self, configure: Configure) -> None:
        self.request(configure)

    def upload(self, points: Sequence[Sequence[float]]) -> None:
        """``PathBegin``, the chunks, ``PathCommit`` (insertion frame, m)."""
        self.request(PathBegin(len(points)))
        for chunk in path_chunks(points):
            self.request(chunk)
        self.request(PathCommit(path_crc(points)))

    def start(self) -> None:
        self.request(Start())

    def stop(self) -> list[DeviceMessage]:
        return self.request(Stop())

    def reset(self) -> None:
        self.request(Reset())

    def retract(self) -> None:
        self.request(Retract())

    def heartbeat(self) -> None:
        self.request(Heartbeat())

    def status(self) -> Status:
        """``GetStatus``: the device's state, phase, whether the tip is inside, and the
        last accepted pose's ``seq``. Changes nothing on the device."""
        final = self.request(GetStatus())[-1]
        assert isinstance(final, Status)
        return final

    def open(self, configure: Configure, points: Sequence[Sequence[float]]) -> None:
        """Hello, Configure, the upload, Start."""
        self.hello()
        self.configure(configure)
        self.upload(points)
        self.start()

    def pose(self, pose: Pose) -> PoseReply:
        """Sends one pose; its twist (and whatever came with it)."""
        replies = self.exchange(pose)
        twist = replies[-1]
        assert isinstance(twist, Twist)
        telemetry = next((m for m in replies if isinstance(m, Telemetry) and m.seq == pose.seq), None)
        status = next((m for m in replies[:-1] if isinstance(m, Status)), None)
        others = [m for m in replies[:-1]
                  if m is not telemetry and m is not status and not (isinstance(m, Twist) and m.seq < pose.seq)]
        if pose.seq >= self.next_seq:
            self.next_seq = pose.seq + 1
        return PoseReply(twist, telemetry, others, status)

    def step(
        self,
        t_us: int,
        position_m: Sequence[float],
        orientation_wxyz: Sequence[float],
        *,
        age_us: int = 0,
        incision: Optional[IncisionObservation] = None,
    ) -> PoseReply:
        """One period: a pose with the next ``seq``; its twist."""
        return self.pose(Pose(self.next_seq, t_us, age_us, position_m, orientation_wxyz, incision))

    def estop(self, *, plain: bool = True) -> list[DeviceMessage]:
        """``EStop`` (plain by default, so its counter can never be refused): the
        replies, a zero ``Twist`` then ``Ack``."""
        return self.exchange(EStop(), plain=plain)

    def shutdown(self, timeout_s: float = 5.0) -> Optional[Report]:
        """``Shutdown``: its ``Ack``, then the board's ``Report``."""
        self.request(Shutdown())
        deadline = time.monotonic() + timeout_s
        while True:
            m = self.receive(max(0.0, deadline - time.monotonic()))
            if m is None:
                return None
            if isinstance(m, Report):
                return m
            if isinstance(m, Fault):
                continue
