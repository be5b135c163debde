"""MATLAB v5 `.mat` files with event vectors x, y, ts, p (`scipy.io.loadmat`).

Layouts read: top-level variables `x`, `y`, `ts` and `p` or `pol` (e.g. the evbench DAVIS
sequences), or a struct with those fields; with several, the struct `TD` (ATIS
change-detection events; `EM` exposure measurements are skipped). Conventions: ts in
microseconds; p (or pol) > 0 = ON; x, y 0-based for top-level variables, 1-based inside a
`TD` / `EM` struct (the ATIS MATLAB toolbox convention), shifted to 0-based here. No
sensor size in the file: `--sensor-size` is required. A v5 file is read whole (it cannot be
streamed); v7.3 files are HDF5 (read those as `.h5`).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from emotive_core.recordings.arrays import columns_chunk
from emotive_core.recordings.base import SIZE_HINT, MissingSensorSizeError, Recording, RecordingFormatError

__all__ = ["MatRecording", "mat_columns"]

_ONE_BASED = ("TD", "EM")


def mat_columns(path: Path) -> tuple[dict[str, np.ndarray], str]:
    """The x, y, ts, p columns (1-D) of a .mat file and where they came from ("" = top level)."""
    import scipy.io

    try:
        m = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=True)
    except (ValueError, TypeError, OSError, NotImplementedError) as err:
        raise RecordingFormatError(f"{path}: not a readable MATLAB v5 file ({err})") from None

    def pick(
        get: dict[str, object] | np.void | np.ndarray, names: tuple[str, ...]
    ) -> dict[str, np.ndarray] | None:
        """The columns `names` from a dict of variables or a struct record (np.void; a 0-d
        structured array reads the same)."""
        keys = set(get.keys()) if isinstance(get, dict) else set(get.dtype.names or ())
        p = "p" if "p" in keys else ("pol" if "pol" in keys else None)
        if p is None or not {"x", "y", "ts"} <= keys:
            return None
        return {
            k: np.atleast_1d(np.asarray(get[s])).ravel()
            for k, s in zip(names, ("x", "y", "ts", p), strict=True)
        }

    top = pick({k: v for k, v in m.items() if not k.startswith("__")}, ("x", "y", "t", "p"))
    if top is not None:
        return top, ""
    structs = {
        k: v for k, v in m.items() if not k.startswith("__") and isinstance(v, np.ndarray) and v.dtype.names
    }
    order = sorted(structs, key=lambda k: (k != "TD", k))
    for k in order:
        cols = pick(structs[k][()] if structs[k].shape == () else structs[k].ravel()[0], ("x", "y", "t", "p"))
        if cols is not None:
            return cols, k
    raise RecordingFormatError(f"{path}: no variables (or struct fields) x, y, ts and p / pol")


class MatRecording(Recording):
    """MATLAB v5 events (module docstring)."""

    format = "matlab"

    def __init__(self, path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None) -> None:
        path = Path(path)
        if sensor_size is None:
            raise MissingSensorSizeError(
                f"{path}: .mat event files hold no sensor size; {SIZE_HINT}"
            )
        self._cols, self.source = mat_columns(path)
        super().__init__(path, sensor_size)

    def _parts(self) -> Iterator[np.ndarray]:
        c = self._cols
        n = {k: v.size for k, v in c.items()}
        if len(set(n.values())) != 1:
            raise RecordingFormatError(f"{self.path}: x, y, ts, p lengths differ: {n}")
        x, y = c["x"].astype(np.int64), c["y"].astype(np.int64)
        if self.source in _ONE_BASED:
            x, y = x - 1, y - 1
        yield columns_chunk(self.path, x, y, c["t"].astype(np.int64), c["p"])
