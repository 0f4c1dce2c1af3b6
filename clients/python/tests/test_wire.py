"""The encoding, framing and envelopes, without a device: the document's example frames
and the checks any implementation must pass."""

from __future__ import annotations

import hashlib
import math

import pytest

from rcm_host import (
    Ack,
    EStop,
    GetStatus,
    FrameDecoder,
    Hello,
    Nack,
    NackKind,
    NackReason,
    Pose,
    Ready,
    Start,
    Status,
    Telemetry,
    Twist,
    What,
    Phase,
    State,
    crc32,
    decode_device_message,
    encode_frame,
    encode_host_message,
    plain_host,
    sealed_host,
)
from rcm_host.auth import HostAuthenticator, decode_device_envelope, tag
from rcm_host.framing import cobs_decode, cobs_encode, CobsError, decode_frame_content
from rcm_host.messages import Configure, DeviceMessage, encode_device_message, path_crc, path_chunks
from rcm_host.plant import TwistDigest
from rcm_host.postcard import DecodeError, Reader, Writer

DOC_POSE = Pose(seq=1, t_us=100_000, age_us=15_000, position_m=(0.4, 0.1, 0.35), orientation_wxyz=(1, 0, 0, 0))


def hx(s: str) -> bytes:
    return bytes.fromhex(s.replace(" ", ""))


def test_doc_start_frame() -> None:
    assert encode_frame(encode_host_message(Start())) == hx("00 06 05 02 1b 68 a2 00")


def test_doc_estop_frame() -> None:
    assert encode_frame(encode_host_message(EStop())) == hx("00 06 07 2e 7a 66 4c 00")


def test_doc_unsigned_estop_envelope() -> None:
    assert encode_frame(plain_host(EStop())) == hx("00 01 06 07 5c 87 bd df 00")


def test_doc_pose_frame() -> None:
    body = encode_host_message(DOC_POSE)
    assert len(body) == 36
    assert body.startswith(hx("09 01 a0 8d 06 98 75 cd cc cc 3e"))
    assert body[-1] == 0  # no observation of R
    assert crc32(body).to_bytes(4, "little") == hx("d4 c5 94 ad")
    frame = encode_frame(body)
    assert len(frame) == 43
    assert decode_frame_content(frame[1:-1]) == body


def test_crc_check_value() -> None:
    assert crc32(b"123456789") == 0xCBF43926


def test_varints() -> None:
    assert Writer().u32(0).to_bytes() == b"\x00"
    assert Writer().u32(127).to_bytes() == b"\x7f"
    assert Writer().u32(128).to_bytes() == b"\x80\x01"
    assert Writer().u64(2**64 - 1).to_bytes() == b"\xff" * 9 + b"\x01"
    assert Reader(b"\x80\x01").u32() == 128
    with pytest.raises(DecodeError):
        Reader(b"\x80\x00").u32()  # overlong
    with pytest.raises(DecodeError):
        Reader(b"\xff\xff\xff\xff\x10").u32()  # past u32
    with pytest.raises(ValueError):
        Writer().u16(70_000)


def test_cobs_round_trips_and_is_canonical() -> None:
    for data in [b"", b"\x00", b"\x00\x00", b"\x11\x22\x00\x33", bytes(range(1, 255)), bytes(300)]:
        assert cobs_decode(cobs_encode(data)) == data
    with pytest.raises(CobsError):
        cobs_decode(b"\x05\x11")  # block runs past the end
    with pytest.raises(CobsError):
        cobs_decode(b"\x01\x00")


def test_decoder_resyncs_after_garbage_and_bad_crc() -> None:
    good = encode_frame(b"\x02\x05")
    bad = bytearray(good)
    bad[2] ^= 0x40
    d = FrameDecoder()
    out = d.feed(b"\x13\x37" + bytes(bad) + good[:3])
    out += d.feed(good[3:])
    assert out == [b"\x02\x05"]
    assert d.stats.crc_errors + d.stats.cobs_errors == 2  # the garbage and the damaged frame
    assert d.feed(b"\x01" * 200 + b"\x00" + good) == [b"\x02\x05"]
    assert d.stats.oversize == 1


def test_path_crc_and_chunks() -> None:
    points = [(0.0, 0.0, 0.0), (0.0, 0.001, 0.0), (0.0, 0.002, 0.0), (0.0, 0.003, 0.0), (0.0, 0.004, 0.0)]
    w = Writer()
    for p in points:
        w.f32_array(p, 3)
    assert path_crc(points) == crc32(w.to_bytes())
    chunks = path_chunks(points)
    assert [(c.offset, len(c.points)) for c in chunks] == [(0, 4), (4, 1)]
    # offset u16, count u8, always 4 points of 3 f32.
    assert len(encode_host_message(chunks[1])) == 1 + 1 + 1 + 48


def test_configure_size() -> None:
    # 1 variant + 1 method + 14 f32 (incl. R) + 2×u32(1e6: 3 bytes) + mode + u16 + None
    # + shape + 3 f32 + failsafe (3+1+3+1+1) + None.
    assert len(encode_host_message(Configure())) == 1 + 1 + 14 * 4 + 3 + 3 + 1 + 1 + 1 + 1 + 12 + 9 + 1


def test_sealed_host_envelope() -> None:
    key = bytes(range(1, 33))
    env = sealed_host(key, 5, Start())
    body = encode_host_message(Start())
    expected = hashlib.blake2s(b"H" + (5).to_bytes(8, "little") + body, key=key, digest_size=32).digest()[:8]
    assert env == b"\x01\x05" + body + expected


def _device_envelope(key: bytes, session: int, counter: int, message: DeviceMessage) -> bytes:
    body = encode_device_message(message)
    return Writer().u8(1).u64(counter).raw(body).raw(tag(key, b"D", counter, body, session)).to_bytes()


def test_host_opens_only_authentic_fresh_device_frames() -> None:
    key = bytes(range(1, 33))
    a = HostAuthenticator(key, first_counter=1000)
    ready = Ready(Hello(7, 1))
    assert a.open(decode_device_envelope(_device_envelope(key, 0, 1, ready))) == ready
    a.seal(Hello(7, 1))  # the session is now 1000
    ack = Ack(What.HELLO)
    from rcm_host.auth import AuthRefused

    with pytest.raises(AuthRefused):  # bound to another session
        a.open(decode_device_envelope(_device_envelope(key, 0, 2, ack)))
    assert a.open(decode_device_envelope(_device_envelope(key, 1000, 2, ack))) == ack
    with pytest.raises(AuthRefused):  # replayed
        a.open(decode_device_envelope(_device_envelope(key, 1000, 2, ack)))
    with pytest.raises(AuthRefused):  # plain after authentication
        a.open(decode_device_envelope(b"\x00" + encode_device_message(ack)))


def test_device_messages_round_trip() -> None:
    messages: list[DeviceMessage] = [
        Ready(Hello(7, 0x38B612559B1E34B6)),
        Ack(What.SHUTDOWN),
        Nack(What.HELLO, NackReason(NackKind.SCHEMA_MISMATCH, {"device": 2**63 + 5})),
        Nack(What.POSE, NackReason(NackKind.NOT_UNIT_QUATERNION)),
        Twist(3, 300_000, (0.5, 0.0, -1.0), (0.0, 0.25, 0.0)),
        Telemetry(3, Phase.INSERTION, State.RUNNING, (0.0, 0.0, 0.0), (1.0, 0.5, 0.25), 0.0, 0.0, 0.125, True, 9),
        Status(State.RETRACTED, Phase.RETRACTED, False, 0),
    ]
    for m in messages:
        assert decode_device_message(encode_device_message(m)) == m
    with pytest.raises(DecodeError):
        decode_device_message(encode_device_message(Ack(What.START)) + b"\x00")  # trailing byte
    with pytest.raises(DecodeError):
        decode_device_message(b"\x02\x0e")  # What has no 14


def test_status_bytes() -> None:
    """``Status { Done, done, tip_inside, last_seq: 4321 }``: variant 11, the two enums'
    indices, the bool, the varint."""
    m = Status(State.DONE, Phase.DONE, True, 4321)
    assert encode_device_message(m) == bytes([0x0B, 0x05, 0x02, 0x01, 0xE1, 0x21])
    assert decode_device_message(encode_device_message(m)) == m
    assert encode_host_message(GetStatus()) == b"\x0d"


def test_twist_digest_is_fnv1a64() -> None:
    d = TwistDigest()
    assert d.hexdigest() == "cbf29ce484222325"  # FNV-1a 64 of nothing
    d.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    h = 0xCBF29CE484222325
    for _ in range(24):
        h = (h * 0x100000001B3) & (2**64 - 1)
    assert d.value == h


def test_nan_and_overflow_encode() -> None:
    assert Writer().f32(math.nan).to_bytes()[3] & 0x7F == 0x7F
    assert Writer().f32(1e300).to_bytes() == b"\x00\x00\x80\x7f"


def test_frame_sizes_of_the_link_budget() -> None:
    """The sizes ``frame_sizes_of_the_link_budget`` (protocol/tests/auth.rs) pins.
    (docs/PROTOCOL.md says 62 instead of 45 for a Pose: out of date by the incision
    option byte; the Rust test says 63 instead of 46.)"""
    key = bytes([7] * 32)
    pose = Pose(12_345, 1_234_500_000, 15_000, (0.4, 0.1, 0.35), (0.5, 0.5, 0.5, 0.5))
    twist = Twist(12_345, 1_234_500_000, (0.1, 0.2, 0.3), (0.01, 0.02, 0.03))
    tel = Telemetry(12_345, Phase.INSERTION, State.RUNNING, (1e-6,) * 3, (1e-6,) * 3, 1e-8, 1e-8, 0.01, False,
                    2_000)
    sizes = [
        len(encode_frame(encode_host_message(pose))),
        len(encode_frame(plain_host(pose))),
        len(encode_frame(sealed_host(key, 1_765_000_000_000_000, pose))),
        len(encode_frame(encode_device_message(twist))),
        len(encode_frame(_device_envelope(key, 0, 1_000_000, twist))),
        len(encode_frame(encode_device_message(tel))),
        len(encode_frame(_device_envelope(key, 0, 1_000_001, tel))),
    ]
    assert sizes == [46, 47, 63, 39, 51, 51, 63]
