"""event_camera_msgs/EventPacket read straight from its serialised (CDR) bytes.

The node's decode thread takes EventPackets from DDS serialised (`take_message(..., raw=True)`,
7.6-9.8 us per 22 kB packet here, against 23-39 us for rclpy's conversion to a Python message) and
reads them here: the header fields by `struct`, the payload as a zero-copy numpy view of the bytes.
The result has the attribute names of the message (`header.stamp.sec`, `encoding`, `events`, ...),
so the decoder takes it like a message. Layout (XCDR1, as rmw_fastrtps writes it; the field order of
`msg_adapters/msg_defs/event_camera_msgs/msg/EventPacket.msg`): a 4-byte encapsulation header
(`00 01` little-endian, `00 00` big-endian), then each field aligned to its own size from the end
of that header; strings are a uint32 length that counts a terminating NUL, then the bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from msg_adapters.events import EventMessageError

__all__ = ["EventPacketCdrError", "EventPacketView", "Header", "Stamp", "event_packet_from_cdr"]

_ENCAPSULATION = {b"\x00\x00": ">", b"\x00\x01": "<"}  # CDR_BE, CDR_LE


class EventPacketCdrError(EventMessageError):
    """Serialised bytes that are not a whole EventPacket (truncated, unknown encapsulation, bad string)."""


@dataclass(frozen=True)
class Stamp:
    """builtin_interfaces/Time."""

    sec: int
    nanosec: int


@dataclass(frozen=True)
class Header:
    """std_msgs/Header."""

    stamp: Stamp
    frame_id: str


@dataclass(frozen=True)
class EventPacketView:
    """One EventPacket's fields; `events` is a read-only uint8 view [N] into the serialised bytes."""

    header: Header
    height: int
    width: int
    seq: int
    time_base: int
    encoding: str
    is_bigendian: bool
    events: np.ndarray


class _Reader:
    """Aligned CDR primitives from `buf` after the encapsulation header; every read bounds-checked."""

    def __init__(self, buf: bytes) -> None:
        self.buf, self.pos = buf, 4
        head = bytes(buf[:2])
        if len(buf) < 4 or head not in _ENCAPSULATION:
            raise EventPacketCdrError(
                f"EventPacket CDR: encapsulation {head.hex() or 'missing'} is not CDR_LE (0001) or "
                "CDR_BE (0000)"
            )
        self.order = _ENCAPSULATION[head]

    def take(self, size: int, align: int, what: str) -> int:
        """Offset of the next `size` bytes aligned to `align` (relative to the encapsulation end)."""
        start = 4 + -(-(self.pos - 4) // align) * align
        if start + size > len(self.buf):
            raise EventPacketCdrError(
                f"EventPacket CDR: truncated in {what} ({len(self.buf)} bytes, {start + size} needed)"
            )
        self.pos = start + size
        return start

    def unpack(self, fmt: str, size: int, what: str) -> tuple[int, ...]:
        return struct.unpack_from(self.order + fmt, self.buf, self.take(size, size // len(fmt), what))

    def string(self, what: str) -> str:
        (n,) = self.unpack("I", 4, what)
        at = self.take(n, 1, what)
        if n == 0:
            return ""
        if self.buf[at + n - 1] != 0:
            raise EventPacketCdrError(f"EventPacket CDR: {what} is not NUL-terminated")
        try:
            return bytes(self.buf[at : at + n - 1]).decode()
        except UnicodeDecodeError as err:
            raise EventPacketCdrError(f"EventPacket CDR: {what} is not UTF-8 ({err})") from None


def event_packet_from_cdr(buf: bytes) -> EventPacketView:
    """An EventPacket's fields from its serialised bytes (see the module docstring); raises
    EventPacketCdrError (an EventMessageError) naming the field where the bytes end or go wrong."""
    r = _Reader(buf)
    sec, nanosec = r.unpack("iI", 8, "header.stamp")
    frame_id = r.string("header.frame_id")
    height, width = r.unpack("II", 8, "height / width")
    seq, time_base = r.unpack("QQ", 16, "seq / time_base")
    encoding = r.string("encoding")
    (is_bigendian,) = r.unpack("B", 1, "is_bigendian")
    (n,) = r.unpack("I", 4, "events length")
    at = r.take(n, 1, "events")
    events = np.frombuffer(buf, np.uint8, n, at)
    return EventPacketView(
        Header(Stamp(sec, nanosec), frame_id), height, width, seq, time_base, encoding, bool(is_bigendian),
        events,
    )
