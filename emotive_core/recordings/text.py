"""Text events in the Event Camera Dataset layout: one `t x y p` line per event.

Conventions: t in seconds (float, converted to integer microseconds, rounded); x, y
integer pixels from the top-left; p 1 (or any value > 0) = ON, 0 / -1 = OFF. Blank lines
and lines starting with `#` are skipped. No sensor size in the file: `--sensor-size` is
required. Read in blocks of lines (bounded memory).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from itertools import islice
from pathlib import Path

import numpy as np

from emotive_core.recordings.base import (
    SIZE_HINT,
    MissingSensorSizeError,
    Recording,
    RecordingFormatError,
    build_chunk,
)

__all__ = ["TextRecording"]

_LINES = 1 << 18


class TextRecording(Recording):
    """`t x y p` text file (module docstring)."""

    format = "text-txyp"

    def __init__(self, path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None) -> None:
        if sensor_size is None:
            raise MissingSensorSizeError(
                f"{path}: text event files hold no sensor size; {SIZE_HINT}"
            )
        super().__init__(Path(path), sensor_size)

    def _parts(self) -> Iterator[np.ndarray]:
        with open(self.path, encoding="ascii", errors="replace") as f:
            line_no = 0
            while block := list(islice(f, _LINES)):
                rows = [
                    (i, s)
                    for i, s in enumerate(block, line_no + 1)
                    if s.strip() and not s.lstrip().startswith("#")
                ]
                line_no += len(block)
                if not rows:
                    continue
                try:
                    a = np.loadtxt([s for _, s in rows], dtype=np.float64, ndmin=2)
                except ValueError as err:
                    raise RecordingFormatError(
                        f"{self.path}: lines {rows[0][0]}-{rows[-1][0]}: expected 't x y p' numbers ({err})"
                    ) from None
                if a.shape[1] != 4:
                    raise RecordingFormatError(f"{self.path}: expected 4 columns 't x y p', got {a.shape[1]}")
                x, y = a[:, 1], a[:, 2]
                if (x < 0).any() or (y < 0).any() or (x != np.floor(x)).any() or (y != np.floor(y)).any():
                    raise RecordingFormatError(f"{self.path}: x and y must be non-negative integers")
                yield build_chunk(
                    x, y, np.rint(a[:, 0] * 1e6).astype(np.int64), (a[:, 3] > 0).astype(np.int8)
                )
