"""Which reader opens a file: magic bytes first, then the header, then the suffix."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from emotive_core.recordings.base import Recording, RecordingError, RecordingFormatError, UnknownFormatError

__all__ = ["FORMATS", "detect_format", "open_recording", "read_events"]

Opener = Callable[[Path, "tuple[int, int] | None"], Recording]


def _raw(p: Path, s: tuple[int, int] | None) -> Recording:
    from emotive_core.recordings.prophesee import RawRecording

    return RawRecording(p, s)


def _dat(p: Path, s: tuple[int, int] | None) -> Recording:
    from emotive_core.recordings.prophesee import DatRecording

    return DatRecording(p, s)


def _aedat4(p: Path, s: tuple[int, int] | None) -> Recording:
    from emotive_core.recordings.inivation import Aedat4Recording

    return Aedat4Recording(p, s)


def _aedat2(p: Path, s: tuple[int, int] | None) -> Recording:
    from emotive_core.recordings.inivation import Aedat2Recording

    return Aedat2Recording(p, s)


def _es(p: Path, s: tuple[int, int] | None) -> Recording:
    from emotive_core.recordings.eventstream import EventStreamRecording

    return EventStreamRecording(p, s)


def _text(p: Path, s: tuple[int, int] | None) -> Recording:
    from emotive_core.recordings.text import TextRecording

    return TextRecording(p, s)


def _h5(p: Path, s: tuple[int, int] | None) -> Recording:
    from emotive_core.recordings.arrays import H5Recording

    return H5Recording(p, s)


def _npz(p: Path, s: tuple[int, int] | None) -> Recording:
    from emotive_core.recordings.arrays import NpzRecording

    return NpzRecording(p, s)


def _npy(p: Path, s: tuple[int, int] | None) -> Recording:
    from emotive_core.recordings.arrays import NpyRecording

    return NpyRecording(p, s)


def _mat(p: Path, s: tuple[int, int] | None) -> Recording:
    from emotive_core.recordings.matlab import MatRecording

    return MatRecording(p, s)


#: format family -> opener (the `format` attribute of a recording is finer, e.g. prophesee-raw-evt3)
FORMATS: dict[str, Opener] = {
    "prophesee-raw": _raw,
    "prophesee-dat": _dat,
    "aedat4": _aedat4,
    "aedat2": _aedat2,
    "event-stream": _es,
    "text-txyp": _text,
    "hdf5": _h5,
    "npz": _npz,
    "npy": _npy,
    "matlab": _mat,
}
_SUFFIX = {
    ".raw": "prophesee-raw",
    ".dat": "prophesee-dat",
    ".aedat4": "aedat4",
    ".aedat": "aedat2",
    ".es": "event-stream",
    ".txt": "text-txyp",
    ".h5": "hdf5",
    ".hdf5": "hdf5",
    ".npz": "npz",
    ".npy": "npy",
    ".mat": "matlab",
}


def detect_format(path: Path) -> str:
    """The format family of `path` (a key of FORMATS), by magic bytes, header, then suffix."""
    with open(path, "rb") as f:
        head = f.read(512)
    if head.startswith(b"#!END-HEADER") or head.startswith(b"#!AER-DAT4"):
        return "aedat4"
    if head.startswith(b"#!AER-DAT2"):
        return "aedat2"
    if head.startswith(b"#!AER-DAT"):
        raise UnknownFormatError(f"{path}: AEDAT version {head[9:12]!r} is not read (AEDAT 2 and 4 are)")
    if head.startswith(b"Event Stream"):
        return "event-stream"
    if head.startswith(b"\x89HDF\r\n\x1a\n"):
        return "hdf5"
    if head.startswith(b"\x93NUMPY"):
        return "npy"
    if head.startswith(b"MATLAB 5.0 MAT-file"):
        return "matlab"
    if head.startswith(b"PK\x03\x04") and path.suffix.lower() == ".npz":
        return "npz"
    if head.startswith(b"%"):
        text = head.decode("latin-1").lower()
        if "% format evt" in text or "% evt " in text or "% geometry" in text:
            return "prophesee-raw"
        if path.suffix.lower() == ".dat" or "% version" in text:
            return "prophesee-dat"
    fmt = _SUFFIX.get(path.suffix.lower())
    if fmt is None:
        raise UnknownFormatError(
            f"{path}: unknown event file format (magic {head[:12]!r}); readable: "
            + ", ".join(sorted(set(_SUFFIX)))
        )
    return fmt


def open_recording(path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None) -> Recording:
    """Open an event recording file; `sensor_size` (H, W) overrides the file's, and is required
    for formats without one (MissingSensorSizeError otherwise)."""
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: no such file")
    if p.stat().st_size == 0:
        raise RecordingFormatError(f"{p}: the file is empty")
    return FORMATS[detect_format(p)](p, sensor_size)


def read_events(
    path: str | os.PathLike[str],
    sensor_size: tuple[int, int] | None = None,
    t_start_us: int | None = None,
    t_end_us: int | None = None,
) -> tuple[np.ndarray, tuple[int, int]]:
    """All events of a recording with `t_start_us <= t < t_end_us` (None: unbounded), and (H, W)."""
    from emotive_core.events import EVENT_DTYPE

    rec = open_recording(path, sensor_size)
    parts = []
    for chunk in rec.chunks():
        if t_end_us is not None and int(chunk["t"][0]) >= t_end_us:
            break
        t = chunk["t"]
        a = 0 if t_start_us is None else int(np.searchsorted(t, t_start_us, side="left"))
        b = t.size if t_end_us is None else int(np.searchsorted(t, t_end_us, side="left"))
        if b > a:
            parts.append(chunk[a:b])
    events = np.concatenate(parts) if parts else np.empty(0, dtype=EVENT_DTYPE)
    return events, rec.sensor_size
