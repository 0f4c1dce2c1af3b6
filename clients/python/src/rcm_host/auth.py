"""Authenticated envelopes (docs/PROTOCOL.md, "Authentication"; Rust:
``protocol/src/auth.rs``).

An envelope is ``Plain`` (index 0, then the message) or ``Sealed`` (index 1, then the
counter as a u64 varint, the message, and an 8-byte tag). The tag is the first 8 bytes
of keyed BLAKE2s-256 (key = the 32-byte link key) over
``b'H' ‖ counter (8 LE) ‖ message`` host → device and
``b'D' ‖ session (8 LE) ‖ counter (8 LE) ‖ message`` device → host.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from dataclasses import dataclass
from typing import Optional

from .messages import DeviceMessage, HostMessage, Nack, NackKind, Ready, encode_host_message, read_device_message
from .postcard import DecodeError, Reader, Writer

KEY_LEN = 32
TAG_LEN = 8
HOST_TO_DEVICE = b"H"
DEVICE_TO_HOST = b"D"
PLAIN = 0
SEALED = 1


class KeyError_(ValueError):
    """Not a link key (not 64 hex characters, or a blank page)."""


def check_key(key: bytes) -> bytes:
    """``key`` if it is a link key: 32 bytes, not all 0x00 nor all 0xFF."""
    if len(key) != KEY_LEN:
        raise KeyError_("a link key is 32 bytes")
    if key == b"\x00" * KEY_LEN or key == b"\xff" * KEY_LEN:
        raise KeyError_("a key of all 0x00 or all 0xFF is a blank key page, not a key")
    return key


def key_from_hex(text: str) -> bytes:
    """A key from 64 hexadecimal characters (surrounding whitespace ignored)."""
    text = text.strip()
    if len(text) != 2 * KEY_LEN:
        raise KeyError_("a link key is 64 hexadecimal characters")
    try:
        return check_key(bytes.fromhex(text))
    except ValueError as e:
        if isinstance(e, KeyError_):
            raise
        raise KeyError_("a link key is 64 hexadecimal characters") from None


def tag(key: bytes, direction: bytes, counter: int, message: bytes, session: Optional[int] = None) -> bytes:
    """The 8-byte tag; ``session`` only device → host."""
    mac = hashlib.blake2s(key=key, digest_size=32)
    mac.update(direction)
    if session is not None:
        mac.update(session.to_bytes(8, "little"))
    mac.update(counter.to_bytes(8, "little"))
    mac.update(message)
    return mac.digest()[:TAG_LEN]


def plain_host(message: HostMessage) -> bytes:
    """A ``HostFrame::Plain`` envelope (the device takes only ``EStop`` so)."""
    return bytes([PLAIN]) + encode_host_message(message)


def sealed_host(key: bytes, counter: int, message: HostMessage) -> bytes:
    """A ``HostFrame::Sealed`` envelope."""
    body = encode_host_message(message)
    return Writer().u8(SEALED).u64(counter).raw(body).raw(tag(key, HOST_TO_DEVICE, counter, body)).to_bytes()


@dataclass(frozen=True)
class DeviceEnvelope:
    """A decoded device envelope: ``counter`` and ``tag`` are ``None`` when plain;
    ``body`` is the message's postcard bytes (what the tag covers)."""

    message: DeviceMessage
    body: bytes
    counter: Optional[int] = None
    tag: Optional[bytes] = None


def decode_device_envelope(data: bytes) -> DeviceEnvelope:
    """Decodes a ``DeviceFrame`` (using every byte); does not authenticate it."""
    r = Reader(data)
    kind = r.variant()
    if kind == PLAIN:
        m = read_device_message(r)
        r.finish()
        return DeviceEnvelope(m, data[1:])
    if kind == SEALED:
        counter = r.u64()
        start = len(data) - r.remaining
        m = read_device_message(r)
        end = len(data) - r.remaining
        t = r.take(TAG_LEN)
        r.finish()
        return DeviceEnvelope(m, data[start:end], counter, t)
    raise DecodeError(f"DeviceFrame has no variant {kind}")


class AuthRefused(Exception):
    """A device envelope the host does not take."""


class HostAuthenticator:
    """The host's end of the link: its key, its next counter (starting from its clock in
    µs since the Unix epoch), the session (the counter of the last ``Hello`` sealed), and
    the last device counter accepted."""

    def __init__(self, key: bytes, first_counter: Optional[int] = None) -> None:
        self.key = check_key(key)
        self.next_counter = time.time_ns() // 1000 if first_counter is None else first_counter
        self.session = 0
        self.last_received: Optional[int] = None
        self.authenticated_once = False
        self.opened = 0
        self.refused = 0

    def seal(self, message: HostMessage) -> bytes:
        counter = self.next_counter
        self.next_counter += 1
        from .messages import Hello  # local: avoid a cycle in type checkers

        if isinstance(message, Hello):
            self.session = counter
        return sealed_host(self.key, counter, message)

    def skip_past(self, counter: int) -> None:
        """Send from above ``counter`` on (another holder of the key spoke)."""
        self.next_counter = max(self.next_counter, counter + 1)

    def open(self, envelope: DeviceEnvelope) -> DeviceMessage:
        """The message if the host takes it, else :class:`AuthRefused` (counted)."""
        try:
            m = self._open(envelope)
        except AuthRefused:
            self.refused += 1
            raise
        self.opened += 1
        return m

    def _open(self, env: DeviceEnvelope) -> DeviceMessage:
        if env.counter is None or env.tag is None:
            unprovisioned = isinstance(env.message, Ready) or (
                isinstance(env.message, Nack) and env.message.reason.kind == NackKind.NO_KEY
            )
            if unprovisioned and not self.authenticated_once:
                return env.message
            raise AuthRefused("plain device frame")
        restarts = isinstance(env.message, Ready)
        session = 0 if restarts else self.session
        expected = tag(self.key, DEVICE_TO_HOST, env.counter, env.body, session)
        if not hmac.compare_digest(expected, env.tag):
            raise AuthRefused("tag does not match")
        if self.last_received is not None and env.counter <= self.last_received and not restarts:
            raise AuthRefused(f"replayed counter {env.counter} (last {self.last_received})")
        self.last_received = env.counter
        self.authenticated_once = True
        return env.message
