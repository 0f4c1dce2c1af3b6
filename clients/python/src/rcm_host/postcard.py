"""The subset of the postcard wire format the protocol uses (docs/PROTOCOL.md, "Encoding").

- ``u8``: one byte; ``u16``, ``u32``, ``u64``: unsigned LEB128 varints.
- ``f32``: 4 bytes little-endian; ``bool``: one byte, 0 or 1.
- fixed-size arrays: their elements, no length prefix; structs: their fields in order;
  enums: the variant index as a varint, then the variant's fields;
  ``Option``: a byte 0 (none) or 1 (some), then the value.

The reader is strict, as the device is: no overlong varint, no value past its type's
range, a bool only 0 or 1, and (checked by the caller) every byte used.
"""

from __future__ import annotations

import math
import struct
from typing import Callable, Optional, Sequence, TypeVar

T = TypeVar("T")

_F32 = struct.Struct("<f")

#: Largest varint length (bytes) of each unsigned width.
_VARINT_MAX_BYTES = {16: 3, 32: 5, 64: 10}


class DecodeError(ValueError):
    """The bytes are not a canonical postcard encoding of the expected type."""


def f32(x: float) -> float:
    """``x`` rounded to the nearest f32 (as the wire carries it)."""
    return float(_F32.unpack(_F32.pack(x))[0])


def f32_bits(x: float) -> int:
    """The f32 bit pattern of ``x`` (rounded to f32), as an unsigned 32-bit integer."""
    return int(struct.unpack("<I", _F32.pack(x))[0])


class Writer:
    """Appends postcard-encoded values to a buffer."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def to_bytes(self) -> bytes:
        """What was written."""
        return bytes(self._buf)

    def u8(self, v: int) -> Writer:
        if not 0 <= v <= 0xFF:
            raise ValueError(f"u8 out of range: {v}")
        self._buf.append(v)
        return self

    def _varint(self, v: int, bits: int) -> Writer:
        if not 0 <= v < (1 << bits):
            raise ValueError(f"u{bits} out of range: {v}")
        while True:
            byte = v & 0x7F
            v >>= 7
            if v:
                self._buf.append(byte | 0x80)
            else:
                self._buf.append(byte)
                return self

    def u16(self, v: int) -> Writer:
        return self._varint(v, 16)

    def u32(self, v: int) -> Writer:
        return self._varint(v, 32)

    def u64(self, v: int) -> Writer:
        return self._varint(v, 64)

    def variant(self, index: int) -> Writer:
        """An enum's variant index (a u32 varint)."""
        return self._varint(index, 32)

    def f32(self, v: float) -> Writer:
        try:
            self._buf += _F32.pack(v)
        except OverflowError:
            # A finite f64 beyond f32's range: the f32 cast saturates to infinity.
            self._buf += _F32.pack(math.copysign(math.inf, v))
        return self

    def boolean(self, v: bool) -> Writer:
        self._buf.append(1 if v else 0)
        return self

    def f32_array(self, values: Sequence[float], n: int) -> Writer:
        if len(values) != n:
            raise ValueError(f"expected {n} values, got {len(values)}")
        for v in values:
            self.f32(v)
        return self

    def raw(self, data: bytes) -> Writer:
        self._buf += data
        return self

    def option(self, value: Optional[T], write: Callable[[Writer, T], object]) -> Writer:
        if value is None:
            self._buf.append(0)
        else:
            self._buf.append(1)
            write(self, value)
        return self


class Reader:
    """Reads postcard-encoded values from ``data``, strictly."""

    def __init__(self, data: bytes) -> None:
        self._data = data
        self._at = 0

    @property
    def remaining(self) -> int:
        return len(self._data) - self._at

    def finish(self) -> None:
        """Raises unless every byte was used."""
        if self.remaining:
            raise DecodeError(f"{self.remaining} trailing bytes")

    def take(self, n: int) -> bytes:
        if self.remaining < n:
            raise DecodeError("unexpected end of data")
        out = self._data[self._at : self._at + n]
        self._at += n
        return bytes(out)

    def u8(self) -> int:
        return self.take(1)[0]

    def _varint(self, bits: int) -> int:
        value = 0
        for i in range(_VARINT_MAX_BYTES[bits]):
            byte = self.u8()
            value |= (byte & 0x7F) << (7 * i)
            if not byte & 0x80:
                if i > 0 and byte == 0:
                    raise DecodeError("overlong varint")
                if value >= (1 << bits):
                    raise DecodeError(f"varint past u{bits}")
                return value
        raise DecodeError(f"varint longer than u{bits} allows")

    def u16(self) -> int:
        return self._varint(16)

    def u32(self) -> int:
        return self._varint(32)

    def u64(self) -> int:
        return self._varint(64)

    def variant(self) -> int:
        return self._varint(32)

    def f32(self) -> float:
        return float(_F32.unpack(self.take(4))[0])

    def boolean(self) -> bool:
        b = self.u8()
        if b > 1:
            raise DecodeError(f"bool byte {b}")
        return b == 1

    def f32_array(self, n: int) -> tuple[float, ...]:
        return tuple(self.f32() for _ in range(n))

    def option(self, read: Callable[[Reader], T]) -> Optional[T]:
        tag = self.u8()
        if tag == 0:
            return None
        if tag == 1:
            return read(self)
        raise DecodeError(f"Option tag {tag}")
