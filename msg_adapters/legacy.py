"""Legacy per-event arrays: `dvs_msgs/EventArray` and `prophesee_event_msgs/EventArray`.

Each `Event` has `x`, `y` (uint16), `ts` (builtin_interfaces/Time, ROS time) and `polarity`
(bool). The core event time is `ts.sec * 1_000_000 + ts.nanosec // 1000` microseconds
(sub-microsecond part rounded down), so ROS time (ns) is `t * 1000` to within 1 us.
Works on rclpy and rosbags messages alike (duck-typed on the fields). The events are
Python objects, so reading their fields is one attribute access per event (np.fromiter);
the rest is vectorised.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE

__all__ = ["LegacyDecodeResult", "LegacyFormatError", "decode_legacy"]


class LegacyFormatError(EmotiveError):
    """A legacy event list whose entries lack the `x`, `y`, `ts`, `polarity` fields."""


@dataclass
class LegacyDecodeResult:
    """Events [N] `EVENT_DTYPE` (t in us) and how many were outside the sensor."""

    events: np.ndarray
    out_of_range: int = 0


def decode_legacy(event_list: Sequence[Any], *, width: int, height: int) -> LegacyDecodeResult:
    """Decode a list of `Event` messages (rclpy or rosbags classes, untyped: read by attribute)
    to events with `x < width`, `y < height`."""
    if width <= 0 or height <= 0:
        raise LegacyFormatError(
            f"legacy EventArray: sensor size must be positive, got width={width} height={height}"
        )
    n = len(event_list)
    try:
        x = np.fromiter((e.x for e in event_list), dtype=np.int64, count=n)
        y = np.fromiter((e.y for e in event_list), dtype=np.int64, count=n)
        sec = np.fromiter((e.ts.sec for e in event_list), dtype=np.int64, count=n)
        nsec = np.fromiter((e.ts.nanosec for e in event_list), dtype=np.int64, count=n)
        pol = np.fromiter((bool(e.polarity) for e in event_list), dtype=np.int8, count=n)
    except AttributeError as err:
        raise LegacyFormatError(
            f"legacy EventArray: an event lacks a field ({err}); expected x, y, ts, polarity"
        ) from None
    if n and (int(nsec.min()) < 0 or int(nsec.max()) >= 1_000_000_000):
        raise LegacyFormatError("legacy EventArray: ts.nanosec outside [0, 1e9)")
    inside = (x >= 0) & (x < width) & (y >= 0) & (y < height)
    n_in = int(np.count_nonzero(inside))
    events = np.empty(n_in, dtype=EVENT_DTYPE)
    events["x"] = x[inside]
    events["y"] = y[inside]
    events["t"] = sec[inside] * 1_000_000 + nsec[inside] // 1000
    events["p"] = pol[inside]
    return LegacyDecodeResult(events=events, out_of_range=n - n_in)
