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
from typing import NamedTuple

import numpy as np

from msg_adapters.events import EventMessageError

__all__ = ["EventPacketCdrError", "EventPacketView", "Header", "Stamp", "event_packet_from_cdr"]

_ENCAPSULATION = {b"\x00\x00": ">", b"\x00\x01": "<"}  # CDR_BE, CDR_LE


class EventPacketCdrError(EventMessageError):
    """Serialised bytes that are not a whole EventPacket (truncated, unknown encapsulation, bad string)."""


class Stamp(NamedTuple):
    """builtin_interfaces/Time."""

    sec: int
    nanosec: int


class Header(NamedTuple):
    """std_msgs/Header."""

    stamp: Stamp
    frame_id: str


class EventPacketView(NamedTuple):
    """One EventPacket's fields; `events` is a read-only uint8 view [N] into the serialised bytes."""

    header: Header
    height: int
    width: int
    seq: int
    time_base: int
    encoding: str
    is_bigendian: bool
    events: np.ndarray


#: Per byte order: (stamp sec, nanosec, frame_id length), a uint32, (height, width), (seq, time_base).
_STRUCTS = {
    order: (struct.Struct(order + "iII"), struct.Struct(order + "I"), struct.Struct(order + "II"),
            struct.Struct(order + "QQ"))
    for order in _ENCAPSULATION.values()
}


def _truncated(buf: bytes, need: int, what: str) -> EventPacketCdrError:
    return EventPacketCdrError(f"EventPacket CDR: truncated in {what} ({len(buf)} bytes, {need} needed)")


def _string(buf: bytes, at: int, n: int, what: str) -> str:
    """The CDR string of `n` bytes (NUL included) at `at`, bounds already checked."""
    if n == 0:
        return ""
    if buf[at + n - 1] != 0:
        raise EventPacketCdrError(f"EventPacket CDR: {what} is not NUL-terminated")
    try:
        return bytes(buf[at : at + n - 1]).decode()
    except UnicodeDecodeError as err:
        raise EventPacketCdrError(f"EventPacket CDR: {what} is not UTF-8 ({err})") from None


def _align(pos: int, size: int) -> int:
    """`pos` rounded up to a multiple of `size` from the end of the encapsulation header."""
    return 4 + -(-(pos - 4) // size) * size


def event_packet_from_cdr(buf: bytes) -> EventPacketView:
    """An EventPacket's fields from its serialised bytes (see the module docstring); raises
    EventPacketCdrError (an EventMessageError) naming the field where the bytes end or go wrong."""
    size = len(buf)
    head = bytes(buf[:2])
    if size < 4 or head not in _ENCAPSULATION:
        raise EventPacketCdrError(
            f"EventPacket CDR: encapsulation {head.hex() or 'missing'} is not CDR_LE (0001) or CDR_BE (0000)"
        )
    stamp_s, u32, hw, qq = _STRUCTS[_ENCAPSULATION[head]]
    if size < 16:
        raise _truncated(buf, 12, "header.stamp") if size < 12 else _truncated(buf, 16, "header.frame_id")
    sec, nanosec, n = stamp_s.unpack_from(buf, 4)
    if 16 + n > size:
        raise _truncated(buf, 16 + n, "header.frame_id")
    frame_id = _string(buf, 16, n, "header.frame_id")
    pos = _align(16 + n, 4)
    if pos + 8 > size:
        raise _truncated(buf, pos + 8, "height / width")
    height, width = hw.unpack_from(buf, pos)
    pos = _align(pos + 8, 8)
    if pos + 16 > size:
        raise _truncated(buf, pos + 16, "seq / time_base")
    seq, time_base = qq.unpack_from(buf, pos)
    pos += 16
    if pos + 4 > size:
        raise _truncated(buf, pos + 4, "encoding")
    (n,) = u32.unpack_from(buf, pos)
    if pos + 4 + n > size:
        raise _truncated(buf, pos + 4 + n, "encoding")
    encoding = _string(buf, pos + 4, n, "encoding")
    pos += 4 + n
    if pos + 1 > size:
        raise _truncated(buf, pos + 1, "is_bigendian")
    is_bigendian = buf[pos] != 0
    pos = _align(pos + 1, 4)
    if pos + 4 > size:
        raise _truncated(buf, pos + 4, "events length")
    (n,) = u32.unpack_from(buf, pos)
    if pos + 4 + n > size:
        raise _truncated(buf, pos + 4 + n, "events")
    events = np.frombuffer(buf, np.uint8, n, pos + 4)
    return EventPacketView(
        Header(Stamp(sec, nanosec), frame_id), height, width, seq, time_base, encoding, is_bigendian, events
    )
