"""Event Stream `.es` files (neuromorphic-paris) through `faery`.

Conventions: DVS and ATIS streams (ATIS exposure measurements are skipped); t in
microseconds from the start of the file; polarity 1 = light increase (`is_increase`);
y counted from the top row (the file's y counts from the bottom, faery flips it:
y = height - 1 - y_file). Sensor size from the file (bytes 16-19).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from emotive_core.recordings.base import Recording, RecordingFormatError, build_chunk

__all__ = ["EventStreamRecording"]


class EventStreamRecording(Recording):
    """Event Stream v2 DVS / ATIS file read with faery (module docstring)."""

    format = "event-stream"

    def __init__(self, path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None) -> None:
        import faery

        path = Path(path)
        try:
            dec = faery.file_decoder.Decoder(path, file_type="es")
            w, h = dec.dimensions()
        except Exception as err:  # noqa: BLE001 - faery raises plain Exceptions for bad files
            raise RecordingFormatError(
                f"{path}: not a readable Event Stream DVS / ATIS file: {err}"
            ) from None
        super().__init__(path, sensor_size or (int(h), int(w)))
        self._decoder = dec

    def _parts(self) -> Iterator[np.ndarray]:
        try:
            for ev in self._decoder:
                if len(ev):
                    yield build_chunk(ev["x"], ev["y"], ev["t"].astype(np.int64), ev["on"])
        except Exception as err:  # noqa: BLE001
            raise RecordingFormatError(f"{self.path}: Event Stream data does not decode: {err}") from None
