"""Serial frames (docs/PROTOCOL.md, "Serial frames").

``0x00 ‖ COBS(body ‖ CRC-32(body) as 4 LE bytes) ‖ 0x00``, CRC-32/ISO-HDLC. ``body`` is
an envelope (or, for the document's check frames, a bare message). A receiver takes
only canonical COBS, a matching CRC, and (checked by the message decoder) a body that
uses every byte; anything else is dropped and counted, and reception resumes at the
next ``0x00``.
"""

from __future__ import annotations

import binascii
from dataclasses import dataclass
from typing import Optional

#: Largest frame host → device, both delimiters included (``HOST_FRAME_MAX``).
HOST_FRAME_MAX = 163
#: Largest frame device → host, both delimiters included (``DEVICE_FRAME_MAX``).
DEVICE_FRAME_MAX = 87


def crc32(data: bytes) -> int:
    """CRC-32/ISO-HDLC (check value ``0xCBF43926``)."""
    return binascii.crc32(data) & 0xFFFFFFFF


def cobs_encode(data: bytes) -> bytes:
    """COBS of ``data`` (no delimiters)."""
    out = bytearray([0])
    code_at = 0
    code = 1
    for b in data:
        if b == 0:
            out[code_at] = code
            code_at = len(out)
            out.append(0)
            code = 1
        else:
            out.append(b)
            code += 1
            if code == 0xFF:
                out[code_at] = code
                code_at = len(out)
                out.append(0)
                code = 1
    out[code_at] = code
    return bytes(out)


class CobsError(ValueError):
    """Not canonical COBS."""


def cobs_decode(data: bytes) -> bytes:
    """Decodes COBS (no delimiters), refusing anything but the canonical encoding."""
    out = bytearray()
    i = 0
    n = len(data)
    if n == 0:
        raise CobsError("empty")
    while i < n:
        code = data[i]
        if code == 0:
            raise CobsError("zero byte inside a frame")
        end = i + code
        if end > n:
            raise CobsError("block runs past the frame")
        block = data[i + 1 : end]
        if 0 in block:
            raise CobsError("zero byte inside a block")
        out += block
        i = end
        if i < n and code != 0xFF:
            out.append(0)
    if cobs_encode(bytes(out)) != bytes(data):
        raise CobsError("not the canonical encoding")
    return bytes(out)


def encode_frame(body: bytes) -> bytes:
    """The serial frame carrying ``body``: delimiter, COBS(body ‖ CRC), delimiter."""
    return b"\x00" + cobs_encode(body + crc32(body).to_bytes(4, "little")) + b"\x00"


class FrameError(ValueError):
    """Why a frame was dropped."""


def decode_frame_content(content: bytes) -> bytes:
    """The body of a frame's content (between delimiters): COBS-decoded, CRC checked."""
    raw = cobs_decode(content)
    if len(raw) < 4:
        raise FrameError("too short for a CRC")
    body, crc = raw[:-4], raw[-4:]
    if crc32(body).to_bytes(4, "little") != crc:
        raise FrameError("CRC mismatch")
    return body


@dataclass
class DecoderStats:
    """What a :class:`FrameDecoder` delivered and dropped."""

    frames: int = 0
    cobs_errors: int = 0
    crc_errors: int = 0
    oversize: int = 0


class FrameDecoder:
    """Streaming frame decoder: feed bytes in any chunking, get frame bodies.

    ``max_frame``: the largest frame, delimiters included (``DEVICE_FRAME_MAX`` for a
    host reading a device); a longer one is dropped up to the next delimiter.
    """

    def __init__(self, max_frame: int = DEVICE_FRAME_MAX) -> None:
        self._max_content = max_frame - 2
        self._buf = bytearray()
        self._overflow = False
        self.stats = DecoderStats()

    def feed(self, data: bytes) -> list[bytes]:
        """The bodies of the frames completed by ``data``."""
        bodies: list[bytes] = []
        for b in data:
            if b == 0:
                body = self._end()
                if body is not None:
                    bodies.append(body)
                continue
            if self._overflow:
                continue
            if len(self._buf) >= self._max_content:
                self._overflow = True
                self._buf.clear()
                continue
            self._buf.append(b)
        return bodies

    def _end(self) -> Optional[bytes]:
        if self._overflow:
            self._overflow = False
            self.stats.oversize += 1
            return None
        if not self._buf:
            return None  # an empty frame (two delimiters in a row): ignored
        content = bytes(self._buf)
        self._buf.clear()
        try:
            body = decode_frame_content(content)
        except CobsError:
            self.stats.cobs_errors += 1
            return None
        except FrameError:
            self.stats.crc_errors += 1
            return None
        self.stats.frames += 1
        return body
