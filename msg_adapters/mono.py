"""`mono` encoding (event_camera_msgs): one little-endian uint64 per event.

Bit 63 polarity, bits 48..62 y (15 bits), bits 32..47 x (16 bits), bits 0..31 time offset
in nanoseconds. Sensor time = `time_base + offset` (ns); the core event time is that in
microseconds, rounded down (`// 1000`). The best-estimate ROS time of an event is
`header.stamp + offset` (event_camera_msgs README).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE

__all__ = ["MonoDecodeResult", "MonoFormatError", "as_bytes", "decode_mono", "encode_mono"]

_Y_MAX = (1 << 15) - 1
_OFFSET_MAX = (1 << 32) - 1


class MonoFormatError(EmotiveError):
    """A mono buffer that is not whole 8-byte words, or events that mono cannot encode."""


@dataclass
class MonoDecodeResult:
    """Events [N] `EVENT_DTYPE` (t in us) and how many were outside the sensor."""

    events: np.ndarray
    out_of_range: int = 0


def as_bytes(buf: object, what: str = "payload") -> np.ndarray:
    """A 1-D uint8 view of a payload: numpy uint8, bytes / bytearray / memoryview, array('B'), list."""
    if isinstance(buf, np.ndarray):
        if buf.dtype != np.uint8 or buf.ndim != 1:
            raise MonoFormatError(f"{what}: expected 1-D uint8 bytes, got {buf.dtype} shape {buf.shape}")
        return buf
    if isinstance(buf, list | tuple):
        raw = np.asarray(buf)
        if raw.size and (raw.dtype.kind not in "iu" or raw.min() < 0 or raw.max() > 255):
            raise MonoFormatError(f"{what}: a list payload must hold integers 0..255")
        return raw.astype(np.uint8)
    try:
        # any payload object may come in: a non-buffer raises TypeError, caught below
        return np.frombuffer(buf, dtype=np.uint8)  # type: ignore[call-overload]
    except TypeError:
        raise MonoFormatError(f"{what}: unsupported payload type {type(buf).__name__}") from None


def decode_mono(buf: object, time_base_ns: int, *, width: int, height: int) -> MonoDecodeResult:
    """Decode mono bytes to events with `x < width`, `y < height` (others counted, dropped).

    t (us) = (time_base_ns + offset_ns) // 1000. Raises MonoFormatError unless the byte count
    is a multiple of 8.
    """
    if width <= 0 or height <= 0:
        raise MonoFormatError(f"mono: sensor size must be positive, got width={width} height={height}")
    raw = as_bytes(buf, "mono payload")
    if raw.size % 8:
        raise MonoFormatError(f"mono payload: {raw.size} bytes is not a whole number of 8-byte events")
    w = np.ascontiguousarray(raw).view("<u8")
    x = ((w >> np.uint64(32)) & np.uint64(0xFFFF)).astype(np.uint16)
    y = ((w >> np.uint64(48)) & np.uint64(_Y_MAX)).astype(np.uint16)
    inside = (x < width) & (y < height)
    n_in = int(np.count_nonzero(inside))
    out_of_range = w.size - n_in
    if out_of_range:
        w, x, y = w[inside], x[inside], y[inside]
    events = np.empty(n_in, dtype=EVENT_DTYPE)
    events["x"] = x
    events["y"] = y
    base = int(time_base_ns)
    if not 0 <= base < 1 << 64:
        raise MonoFormatError(f"mono: time_base {base} ns is not a uint64")
    # split the base so that no intermediate leaves int64 (time_base may be up to 2^64 - 1 ns)
    off = (w & np.uint64(_OFFSET_MAX)).astype(np.int64) + base % 1000
    events["t"] = base // 1000 + off // 1000
    events["p"] = (w >> np.uint64(63)).astype(np.int8)
    return MonoDecodeResult(events=events, out_of_range=int(out_of_range))


def encode_mono(events: np.ndarray, time_base_ns: int | None = None) -> tuple[np.ndarray, int]:
    """Encode `EVENT_DTYPE` events [N] to mono bytes; returns (uint8 [8 N], time_base_ns).

    `time_base_ns` defaults to the earliest event time (in ns); every offset
    `t * 1000 - time_base_ns` must fit in 32 bits (about 4.29 s per packet) and y in 15 bits.
    """
    if events.dtype != EVENT_DTYPE or events.ndim != 1:
        raise MonoFormatError(
            f"encode_mono: expected a 1-D EVENT_DTYPE array, got {events.dtype} {events.shape}"
        )
    if events.size == 0:
        return np.empty(0, dtype=np.uint8), int(time_base_ns or 0)
    t_ns = events["t"] * 1000
    base = int(t_ns.min()) if time_base_ns is None else int(time_base_ns)
    off = t_ns - base
    if int(off.min()) < 0 or int(off.max()) > _OFFSET_MAX:
        raise MonoFormatError(
            f"encode_mono: time offsets span [{int(off.min())}, {int(off.max())}] ns, outside the 32-bit "
            f"range [0, {_OFFSET_MAX}] of time_base {base} ns; split into shorter packets"
        )
    if int(events["y"].max()) > _Y_MAX:
        raise MonoFormatError(f"encode_mono: y > {_Y_MAX} cannot be encoded (15 bits)")
    p = events["p"]
    if ((p != 0) & (p != 1)).any():
        raise MonoFormatError("encode_mono: polarity must be 0 or 1")
    w = (
        (p.astype(np.uint64) << np.uint64(63))
        | (events["y"].astype(np.uint64) << np.uint64(48))
        | (events["x"].astype(np.uint64) << np.uint64(32))
        | off.astype(np.uint64)
    )
    return w.astype("<u8").view(np.uint8), base
