"""Minimal little-endian CDR (XCDR1, the ROS 2 default) writer and reader for plain structs.

ROS 2 serialized messages start with a 4-byte encapsulation header ``00 01 00 00``
(CDR little endian); every primitive is aligned to its own size, counted from the end of that
header. Sequences are a ``uint32`` count followed by the elements; strings a ``uint32`` length
that includes the terminating NUL, then the bytes and the NUL.
"""

from __future__ import annotations

import struct

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"


class CdrWriter:
    """Appends aligned primitives; :meth:`bytes` returns the message with its header."""

    def __init__(self) -> None:
        self._parts: list[bytes] = [ENCAPSULATION]
        self._size = 0  # bytes after the header
        self.padding: list[int] = []
        """Offsets (in the full message) of the alignment bytes written."""

    def _align(self, n: int) -> None:
        pad = -self._size % n
        if pad:
            self.padding.extend(range(4 + self._size, 4 + self._size + pad))
            self._parts.append(b"\x00" * pad)
            self._size += pad

    def _raw(self, data: bytes) -> None:
        self._parts.append(data)
        self._size += len(data)

    def uint32(self, value: int) -> None:
        self._align(4)
        self._raw(struct.pack("<I", value))

    def int32(self, value: int) -> None:
        self._align(4)
        self._raw(struct.pack("<i", value))

    def uint8(self, value: int) -> None:
        """One byte (also a bool); no alignment."""
        self._raw(struct.pack("<B", value))

    def float32_block(self, values: np.ndarray) -> None:
        """Consecutive float32 fields (e.g. a ColorRGBA); an empty block writes nothing."""
        data = np.ascontiguousarray(values, dtype="<f4").tobytes()
        if data:
            self._align(4)
            self._raw(data)

    def string(self, value: str) -> None:
        data = value.encode()
        self.uint32(len(data) + 1)
        self._raw(data + b"\x00")

    def float64_block(self, values: np.ndarray) -> None:
        """Consecutive float64 fields (a struct of doubles, or an array of such structs); an empty
        block writes nothing, not even alignment."""
        data = np.ascontiguousarray(values, dtype="<f8").tobytes()
        if data:
            self._align(8)
            self._raw(data)

    def bytes(self) -> bytes:
        return b"".join(self._parts)


class CdrReader:
    """Reads aligned primitives from a serialized message (header included)."""

    def __init__(self, data: bytes | bytearray | memoryview):
        self._data = memoryview(data)
        if len(self._data) < 4 or bytes(self._data[:4]) != ENCAPSULATION:
            raise ValueError("not a little-endian CDR message (bad encapsulation header)")
        self._pos = 4

    def _align(self, n: int) -> None:
        self._pos += -(self._pos - 4) % n

    def _take(self, n: int) -> memoryview:
        if self._pos + n > len(self._data):
            raise ValueError(f"message truncated: needs {self._pos + n} bytes, has {len(self._data)}")
        view = self._data[self._pos : self._pos + n]
        self._pos += n
        return view

    def uint32(self) -> int:
        self._align(4)
        return struct.unpack("<I", self._take(4))[0]

    def int32(self) -> int:
        self._align(4)
        return struct.unpack("<i", self._take(4))[0]

    def string(self) -> str:
        n = self.uint32()
        if n == 0:
            raise ValueError("string without its terminating NUL")
        return bytes(self._take(n)[:-1]).decode()

    def float64_block(self, count: int) -> np.ndarray:
        """``count`` consecutive float64 values (a copy)."""
        if count == 0:
            return np.zeros(0)
        self._align(8)
        return np.frombuffer(self._take(8 * count), dtype="<f8").copy()

    def sequence_length(self, element_bytes: int) -> int:
        """A sequence count, checked against the bytes left (``element_bytes`` each at least)."""
        n = self.uint32()
        if n * element_bytes > len(self._data) - self._pos:
            raise ValueError(f"sequence of {n} elements does not fit the {len(self._data) - self._pos} bytes left")
        return n
