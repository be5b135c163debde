"""iniVation / jAER files: AEDAT 4 (through `dv-processing`) and jAER AEDAT 2 (DAVIS).

Conventions:
- AEDAT 4: `dv-processing` (`dv.io.MonoCameraRecording`) batches; t = the camera's
  microsecond timestamp (Unix-epoch us), polarity 1 = ON; sensor size from the file.
- AEDAT 2 (jAER, `#!AER-DAT2.0` header lines starting with `#`): big-endian pairs of
  32-bit words (address, timestamp us, 32-bit signed, unrolled where it wraps). DAVIS
  address layout: bit 31 = 0 for a DVS event (APS / IMU samples are skipped), bit 10 = 0
  (external events skipped), y = bits 22-30, x = bits 12-21, polarity = bit 11 (1 = ON). The
  coordinates are written as the chip gives them (no flip). Sensor size: 180x240 when the
  header names a DAVIS240, otherwise `--sensor-size`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from emotive_core.recordings.base import (
    SIZE_HINT,
    MissingSensorSizeError,
    Recording,
    RecordingFormatError,
    TruncatedRecordingError,
    build_chunk,
)

__all__ = ["Aedat2Recording", "Aedat4Recording"]

_AEDAT2_BLOCK = 1 << 20  # events per step


class Aedat4Recording(Recording):
    """AEDAT 4 event stream read with dv-processing (module docstring)."""

    format = "aedat4"

    def __init__(self, path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None) -> None:
        import dv_processing as dv

        path = Path(path)
        try:
            rec = dv.io.MonoCameraRecording(str(path))
        except RuntimeError as err:
            raise RecordingFormatError(
                f"{path}: dv-processing cannot open this AEDAT 4 file: {err}"
            ) from None
        if not rec.isEventStreamAvailable():
            raise RecordingFormatError(f"{path}: the AEDAT 4 file has no event stream")
        res = rec.getEventResolution()
        size = (int(res[1]), int(res[0])) if res is not None else None
        if size is None and sensor_size is None:
            raise MissingSensorSizeError(
                f"{path}: the AEDAT 4 stream has no resolution; {SIZE_HINT}"
            )
        # not both None: the MissingSensorSizeError above
        super().__init__(path, sensor_size or size)  # type: ignore[arg-type]

    def _parts(self) -> Iterator[np.ndarray]:
        import dv_processing as dv

        rec = dv.io.MonoCameraRecording(str(self.path))
        while True:
            try:
                batch = rec.getNextEventBatch()
            except RuntimeError as err:
                raise TruncatedRecordingError(
                    f"{self.path}: AEDAT 4 event packet does not decode: {err}"
                ) from None
            if batch is None:
                return
            a = batch.numpy()
            if a.size:
                yield build_chunk(a["x"], a["y"], a["timestamp"], a["polarity"])


def _aedat2_header(path: Path) -> tuple[list[str], int]:
    """Header lines (starting with '#') and the byte offset of the first event."""
    lines: list[str] = []
    offset = 0
    with open(path, "rb") as f:
        while f.peek(1)[:1] == b"#":
            line = f.readline()
            offset += len(line)
            lines.append(line.decode("latin-1").strip())
    return lines, offset


class Aedat2Recording(Recording):
    """jAER AEDAT 2.0, DAVIS address layout (module docstring)."""

    format = "aedat2"

    def __init__(self, path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None) -> None:
        path = Path(path)
        lines, self._offset = _aedat2_header(path)
        if not lines or not lines[0].startswith("#!AER-DAT2"):
            raise RecordingFormatError(f"{path}: an AEDAT 2 file starts with '#!AER-DAT2.0'; got {lines[:1]}")
        size = (180, 240) if any("davis240" in line.lower() for line in lines) else None
        if size is None and sensor_size is None:
            raise MissingSensorSizeError(
                f"{path}: the AEDAT 2 header names no known sensor; {SIZE_HINT}"
            )
        # not both None: the MissingSensorSizeError above
        super().__init__(path, sensor_size or size)  # type: ignore[arg-type]
        n = path.stat().st_size - self._offset
        if n % 8:
            raise TruncatedRecordingError(f"{path}: {n} event bytes is not a whole number of 8-byte events")
        self.num_words = n // 8

    def _parts(self) -> Iterator[np.ndarray]:
        if not self.num_words:
            return
        raw = np.memmap(self.path, dtype=">u4", mode="r", offset=self._offset, shape=(self.num_words, 2))
        epoch = 0
        last: int | None = None
        for a in range(0, self.num_words, _AEDAT2_BLOCK):
            blk = np.asarray(raw[a : a + _AEDAT2_BLOCK])
            addr = blk[:, 0]
            t32 = blk[:, 1].astype(np.int64)
            prev = np.concatenate(([t32[0] if last is None else last], t32[:-1]))
            wrap = np.cumsum(prev - t32 > (1 << 31))  # 32-bit counter wraps (jAER: every 71.6 min)
            t = t32 + ((epoch + wrap) << 32)
            epoch += int(wrap[-1])
            last = int(t32[-1])
            dvs = ((addr >> 31) == 0) & (((addr >> 10) & 1) == 0)
            addr, t = addr[dvs], t[dvs]
            if addr.size:
                yield build_chunk(
                    (addr >> 12) & 0x3FF, (addr >> 22) & 0x1FF, t, ((addr >> 11) & 1).astype(np.int8)
                )
        del raw
