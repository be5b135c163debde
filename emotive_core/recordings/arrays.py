"""Events stored as arrays x, y, t, p: HDF5 (`.h5` / `.hdf5`), `.npz`, `.npy`.

Layouts read:
- HDF5: DSEC `events.h5` (group `events/` with x, y, t, p, plus `ms_to_idx` and `t_offset`;
  read through `emotive_core.data.h5events.EventsH5`, 100 ms at a time), or datasets x, y, t, p
  at the root or in `events/` (read in index blocks). Sensor size from the file's `height` /
  `width` attributes (what `emotive-bag export-events` writes), else `--sensor-size`.
- `.npz`: arrays x, y, t, p (and optional `sensor_size` [H, W], as `export-events` writes).
  A zip member cannot be memory-mapped: an npz is read whole.
- `.npy`: a structured array with fields x, y, t, p, memory-mapped.

Conventions: t integer = microseconds (DSEC: after `t_offset`); t floating point = seconds;
p > 0 = ON (so 0/1 and -1/+1 both read right).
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

__all__ = ["H5Recording", "NpyRecording", "NpzRecording", "columns_chunk"]

_FIELDS = ("x", "y", "t", "p")
_BLOCK = 1 << 20
_DSEC_SPAN_US = 100_000


def columns_chunk(path: Path, x: np.ndarray, y: np.ndarray, t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """`EVENT_DTYPE` from raw columns with the module's conventions (float t in s, p > 0 = ON)."""
    t = np.asarray(t)
    t_us = np.rint(t * 1e6).astype(np.int64) if t.dtype.kind == "f" else t.astype(np.int64)
    x, y = np.asarray(x), np.asarray(y)
    if x.size and (min(int(x.min()), int(y.min())) < 0):
        raise RecordingFormatError(f"{path}: negative x or y coordinates")
    return build_chunk(x, y, t_us, (np.asarray(p) > 0).astype(np.int8))


def _size(
    path: Path, found: tuple[int, int] | None, given: tuple[int, int] | None, what: str
) -> tuple[int, int]:
    if given is not None:
        return given
    if found is None:
        raise MissingSensorSizeError(f"{path}: {what} holds no sensor size; {SIZE_HINT}")
    return found


class H5Recording(Recording):
    """HDF5 events (module docstring)."""

    format = "hdf5"

    def __init__(self, path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None) -> None:
        import h5py
        import hdf5plugin  # noqa: F401  (Blosc filter of DSEC files)

        path = Path(path)
        try:
            with h5py.File(path, "r") as f:
                group = next(
                    (g for g in ("events", "/") if all(f"{g}/{k}".lstrip("/") in f for k in _FIELDS)), None
                )
                if group is None:
                    raise RecordingFormatError(f"{path}: no datasets x, y, t, p at the root or in events/")
                self._group = group
                self.dsec = group == "events" and "ms_to_idx" in f
                attrs = f.attrs
                found = (
                    (int(attrs["height"]), int(attrs["width"]))
                    if "height" in attrs and "width" in attrs
                    else None
                )
                lengths = {k: f[f"{group}/{k}".lstrip("/")].shape[0] for k in _FIELDS}
        except OSError as err:
            raise RecordingFormatError(f"{path}: not a readable HDF5 file ({err})") from None
        if len(set(lengths.values())) != 1:
            raise RecordingFormatError(f"{path}: x, y, t, p lengths differ: {lengths}")
        self.num_events = lengths["t"]
        if self.dsec:
            self.format = "hdf5-dsec"
        super().__init__(path, _size(path, found, sensor_size, "this HDF5 file"))

    def _parts(self) -> Iterator[np.ndarray]:
        if self.dsec:
            from emotive_core.data.h5events import EventsH5

            with EventsH5(self.path) as h5:
                if not h5.num_events:
                    return
                # the millisecond of the first event: the last one whose first index is 0
                first_ms = int(np.searchsorted(h5.ms_to_idx, 0, side="right")) - 1
                t0 = h5.t_offset + max(first_ms, 0) * 1000
                for a in range(t0, h5.t_final_us + 1, _DSEC_SPAN_US):
                    ev = h5.slice(a, a + _DSEC_SPAN_US)
                    if ev.size:
                        yield ev
            return
        import h5py

        with h5py.File(self.path, "r") as f:
            ds = {k: f[f"{self._group}/{k}".lstrip("/")] for k in _FIELDS}
            for a in range(0, self.num_events, _BLOCK):
                cols = [ds[k][a : a + _BLOCK] for k in _FIELDS]
                yield columns_chunk(self.path, *cols)


class NpzRecording(Recording):
    """`.npz` with arrays x, y, t, p (module docstring)."""

    format = "npz"

    def __init__(self, path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None) -> None:
        import zipfile

        path = Path(path)
        try:
            with np.load(path) as z:
                missing = [k for k in _FIELDS if k not in z.files]
                if missing:
                    raise RecordingFormatError(f"{path}: npz lacks arrays {missing} (needs x, y, t, p)")
                s = z["sensor_size"] if "sensor_size" in z.files else None
        except RecordingFormatError:
            raise
        except (zipfile.BadZipFile, EOFError, ValueError) as err:
            raise TruncatedRecordingError(f"{path}: not a complete npz file ({err})") from None
        found = (int(s[0]), int(s[1])) if s is not None and s.size == 2 and int(s.min()) > 0 else None
        super().__init__(path, _size(path, found, sensor_size, "this npz"))

    def _parts(self) -> Iterator[np.ndarray]:
        with np.load(self.path) as z:
            cols = [z[k] for k in _FIELDS]
        if len({c.shape[0] for c in cols}) != 1:
            raise RecordingFormatError(f"{self.path}: x, y, t, p lengths differ")
        for a in range(0, cols[0].shape[0], _BLOCK):
            yield columns_chunk(self.path, *(c[a : a + _BLOCK] for c in cols))


class NpyRecording(Recording):
    """`.npy` structured array with fields x, y, t, p, memory-mapped (module docstring)."""

    format = "npy"

    def __init__(self, path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None) -> None:
        path = Path(path)
        try:
            arr = np.load(path, mmap_mode="r")
        except ValueError as err:
            raise TruncatedRecordingError(f"{path}: not a complete .npy file ({err})") from None
        names = arr.dtype.names or ()
        if arr.ndim != 1 or any(k not in names for k in _FIELDS):
            raise RecordingFormatError(
                f"{path}: expected a 1-D structured array with fields x, y, t, p, got {arr.dtype} {arr.shape}"
            )
        self._n = arr.shape[0]
        del arr
        super().__init__(path, _size(path, None, sensor_size, "a .npy file"))

    def _parts(self) -> Iterator[np.ndarray]:
        arr = np.load(self.path, mmap_mode="r")
        for a in range(0, self._n, _BLOCK):
            b = arr[a : a + _BLOCK]
            yield columns_chunk(self.path, b["x"], b["y"], b["t"], b["p"])
