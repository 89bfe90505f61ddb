"""A small little-endian CDR (XCDR1) writer: what ROS 2 puts on the wire, for the scene's types.

Alignment is relative to the start of the body (after the 4-byte encapsulation header), as
Fast-CDR aligns: each primitive on a multiple of its size, 8 bytes at most. Strings are a
``uint32`` length counting the NUL, the bytes, then the NUL; sequences a ``uint32`` count, then
the elements. The tests read what this writes with mcap-ros2-support's decoder.
"""

from __future__ import annotations

import struct

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"
"""CDR_LE: plain CDR, little-endian."""


_INT32 = struct.Struct("<i")
_UINT32 = struct.Struct("<I")


class CdrWriter:
    """Appends primitives, strings and sequences to a CDR body."""

    def __init__(self) -> None:
        self.buffer = bytearray()

    @property
    def size(self) -> int:
        return len(self.buffer)

    def align(self, n: int) -> None:
        pad = -len(self.buffer) % n
        if pad:
            self.buffer += bytes(pad)

    def raw(self, data: bytes, *, align: int = 1) -> None:
        """Bytes already in CDR, which must start on a multiple of ``align`` (checked)."""
        if len(self.buffer) % align:
            raise ValueError(f"CDR: raw bytes at offset {len(self.buffer)}, need {align}-aligned")
        self.buffer += data

    def pack(self, fmt: str, *values: float | int, align: int) -> None:
        """``struct`` format ``fmt`` (little-endian added) after aligning to ``align`` bytes."""
        self.align(align)
        self.buffer += struct.pack("<" + fmt, *values)

    def int32(self, value: int) -> None:
        self.align(4)
        self.buffer += _INT32.pack(value)

    def uint32(self, value: int) -> None:
        self.align(4)
        self.buffer += _UINT32.pack(value)

    def boolean(self, value: bool) -> None:
        self.buffer.append(1 if value else 0)

    def float64s(self, *values: float) -> None:
        self.pack(f"{len(values)}d", *values, align=8)

    def float32s(self, *values: float) -> None:
        self.pack(f"{len(values)}f", *values, align=4)

    def string(self, text: str) -> None:
        data = text.encode()
        self.uint32(len(data) + 1)
        self.buffer += data + b"\x00"

    def rows(self, rows: np.ndarray, dtype: str) -> None:
        """A sequence of structs of one float type: ``"<f8"`` for ``geometry_msgs/Point[]``,
        ``"<f4"`` for ``std_msgs/ColorRGBA[]``. The count, then the rows, aligned to the type."""
        rows = np.ascontiguousarray(rows, dtype=dtype)
        self.uint32(len(rows))
        if len(rows):
            self.align(rows.itemsize)
            self.buffer += rows.tobytes()

    def message(self) -> bytes:
        """The serialized message: encapsulation header and body."""
        return ENCAPSULATION + bytes(self.buffer)
