"""What every recording reader shares: the `Recording` contract, typed errors, chunk helpers.

A reader yields `EVENT_DTYPE` chunks (x, y uint16; t int64 microseconds; p int8 in {0, 1}),
time non-decreasing within and across chunks, at most `max_events` events a chunk, holding
no more than a few chunks in memory (except the formats that cannot be streamed, which say
so in their docstring).
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE

__all__ = [
    "MissingSensorSizeError",
    "Recording",
    "RecordingError",
    "RecordingFormatError",
    "TruncatedRecordingError",
    "UnknownFormatError",
    "build_chunk",
    "SIZE_HINT",
    "parse_sensor_size",
    "split_recording_spec",
    "rechunk",
]

DEFAULT_CHUNK = 1_000_000


class RecordingError(EmotiveError):
    """A recording file that cannot be read as events (base class of the errors below)."""


class UnknownFormatError(RecordingError):
    """A file whose format is none of those `open_recording` reads (by magic, header, suffix)."""


class RecordingFormatError(RecordingError):
    """A file of a known format with a wrong or missing header, field or value."""


class TruncatedRecordingError(RecordingError):
    """A file that ends in the middle of an event (or record)."""


class MissingSensorSizeError(RecordingError):
    """A format with no sensor size in the file, and none given (`--sensor-size HxW`)."""


#: how a command line gives the size a file lacks (the end of every `MissingSensorSizeError`)
SIZE_HINT = "give --sensor-size HxW (FILE:HxW where a command takes several recordings)"


def parse_sensor_size(text: str) -> tuple[int, int]:
    """`"HxW"` (e.g. `480x640`) -> (height, width), both positive."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX,]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) <= 0 or int(m.group(2)) <= 0:
        raise RecordingFormatError(f"sensor size {text!r}: expected HEIGHTxWIDTH, e.g. 480x640")
    return int(m.group(1)), int(m.group(2))


def split_recording_spec(spec: str) -> tuple[str, tuple[int, int] | None]:
    """`"FILE[:HxW]"` -> (FILE, its sensor size or None): the form of command lines that take several
    recordings, some of a format without a size in the file (`.mat`, text). A `:` followed by anything
    but `HxW` stays part of the path."""
    path, sep, size_text = spec.rpartition(":")
    if sep and re.fullmatch(r"\s*\d+\s*[xX]\s*\d+\s*", size_text):
        return path, parse_sensor_size(size_text)
    return spec, None


def check_size(sensor_size: object, what: str) -> tuple[int, int]:
    """A (height, width) pair of positive ints, or RecordingFormatError naming `what`."""
    try:
        # any object may come in: a non-iterable raises TypeError, caught below
        h, w = (int(v) for v in sensor_size)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise RecordingFormatError(
            f"{what}: sensor size must be (height, width), got {sensor_size!r}"
        ) from None
    if h <= 0 or w <= 0:
        raise RecordingFormatError(f"{what}: sensor size must be positive, got (height, width) = ({h}, {w})")
    return h, w


def build_chunk(x: np.ndarray, y: np.ndarray, t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """`EVENT_DTYPE` [N] from columns (already in range: no check here)."""
    out = np.empty(len(t), dtype=EVENT_DTYPE)
    out["x"] = x
    out["y"] = y
    out["t"] = t
    out["p"] = p
    return out


def rechunk(parts: Iterable[np.ndarray], max_events: int) -> Iterator[np.ndarray]:
    """Re-cut a stream of `EVENT_DTYPE` arrays into chunks of at most `max_events` (empty ones dropped)."""
    for part in parts:
        for a in range(0, part.size, max_events):
            yield part[a : a + max_events]


class Recording:
    """One event recording file. `format` (e.g. "prophesee-raw-evt3"), `sensor_size` (H, W), `path`.

    Subclasses implement `_parts()`: the file's events as `EVENT_DTYPE` arrays in file order,
    each bounded in size. `chunks()` re-cuts them, checks coordinates and time order.
    """

    format: str = ""

    def __init__(self, path: str | os.PathLike[str], sensor_size: tuple[int, int]) -> None:
        self.path = Path(path)
        self.sensor_size = check_size(sensor_size, str(self.path))

    def __repr__(self) -> str:
        size = getattr(self, "sensor_size", None)
        path = str(getattr(self, "path", ""))
        return f"{type(self).__name__}({path!r}, format={self.format!r}, sensor_size={size})"

    def _parts(self) -> Iterator[np.ndarray]:  # pragma: no cover - abstract
        raise NotImplementedError

    def chunks(self, max_events: int = DEFAULT_CHUNK) -> Iterator[np.ndarray]:
        """`EVENT_DTYPE` chunks of at most `max_events` events, time non-decreasing across chunks.

        Raises RecordingFormatError for an event outside the sensor or time going back.
        """
        if int(max_events) < 1:
            raise RecordingFormatError(f"chunks: max_events must be >= 1, got {max_events}")
        h, w = self.sensor_size
        last_t: int | None = None
        seen = 0
        for chunk in rechunk(self._parts(), int(max_events)):
            bad = (chunk["x"] >= w) | (chunk["y"] >= h)
            if bad.any():
                i = int(np.argmax(bad))
                raise RecordingFormatError(
                    f"{self.path}: event {seen + i} at (x, y) = ({int(chunk['x'][i])}, {int(chunk['y'][i])}) "
                    f"is outside the sensor (height, width) = ({h}, {w}); give the right --sensor-size"
                )
            t = chunk["t"]
            back = t[1:] < t[:-1]
            if (last_t is not None and int(t[0]) < last_t) or back.any():
                i = 0 if last_t is not None and int(t[0]) < last_t else int(np.argmax(back)) + 1
                raise RecordingFormatError(
                    f"{self.path}: event {seen + i} goes back in time ({int(t[i])} us after "
                    f"{last_t if i == 0 else int(t[i - 1])} us); readers need time non-decreasing"
                )
            last_t = int(t[-1])
            seen += chunk.size
            yield chunk
