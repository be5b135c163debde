"""Recordings in, cut into windows: loading, window starts, the held-back tail, per-window events."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import slice_time, sort_events, validate_events

#: window length of the label-free scores and of adaptation, us (the model's training window)
WINDOW_US = 100_000
#: fraction of each recording (its last part in time) held back from adaptation and scored
HELD_BACK_FRACTION = 0.3


class RecordingError(EmotiveError):
    """A recording that cannot be read or is too short for one window."""


def load_events(
    path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None
) -> tuple[np.ndarray, tuple[int, int]]:
    """`(events EVENT_DTYPE sorted by t, (H, W))` of a recording in any format `emotive_core.recordings`
    reads (exported `.npz` / `.h5` included); `sensor_size` for files without one."""
    from emotive_core.recordings import read_events

    events, size = read_events(Path(path), sensor_size=sensor_size)
    size = (int(size[0]), int(size[1]))
    if events.size and not bool((events["t"][1:] >= events["t"][:-1]).all()):
        events = sort_events(events)
    validate_events(events, size, require_sorted=True)
    return events, size


def window_starts(t_begin: int, t_end: int, window_us: int = WINDOW_US) -> list[int]:
    """Starts of consecutive whole windows in `[t_begin, t_end]`, us."""
    return list(range(int(t_begin), int(t_end) - int(window_us) + 1, int(window_us)))


def held_back_split(events: np.ndarray, fraction: float = HELD_BACK_FRACTION) -> int:
    """The time (us) from which the last `fraction` of the recording's duration is held back."""
    if events.size == 0:
        raise RecordingError("the recording has no events")
    t0, t1 = int(events["t"][0]), int(events["t"][-1])
    return t0 + int(round((1.0 - float(fraction)) * (t1 - t0)))


def window_events(events: np.ndarray, t0: int, window_us: int = WINDOW_US) -> tuple[np.ndarray, np.ndarray]:
    """`(previous window [t0 - dt, t0), current window [t0, t0 + dt))` of sorted events."""
    dt = int(window_us)
    return (
        slice_time(events, t0 - dt, t0, assume_sorted=True),
        slice_time(events, t0, t0 + dt, assume_sorted=True),
    )
