"""Streaming event files: append `EVENT_DTYPE` chunks, bounded memory, written atomically.

    with EventFileWriter(path, overwrite=False) as w:    # .npz or .h5 / .hdf5
        for events in chunks:                             # time-sorted across chunks
            w.append(events)
        w.sensor_size = (height, width)                   # optional, before the end of the block

`.npz`: arrays x, y (uint16), t (int64 us), p (int8 0/1), sensor_size [height, width] (as
`np.load` reads them). Each field is spooled to a raw temporary file, then copied into the
zip member at the end. `.h5`: the DSEC `events.h5` layout: events/x, y (uint16), t (uint32 us
after `t_offset`; the first chunk must fix the offset, a span past uint32 raises), p (uint8),
`ms_to_idx` (uint64), `t_offset` (int64 us), Blosc-compressed (import hdf5plugin to read).

A write error (disk full, read-only) surfaces as the OSError of the first failing write; h5py
never sees it (its file object latches the error), so it cannot crash at exit.
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE
from emotive_core.io_utils import atomic_write

__all__ = ["EVENT_FILE_SUFFIXES", "EventFileWriter", "EventWriterError"]

EVENT_FILE_SUFFIXES = (".npz", ".h5", ".hdf5")
_NPZ_FIELDS = {"x": np.uint16, "y": np.uint16, "t": np.int64, "p": np.int8}


class EventWriterError(EmotiveError):
    """An event output with an unknown suffix, or events that the layout cannot hold."""


class _LatchingFile:
    """A binary file for h5py's `fileobj` driver that keeps the first OSError for later."""

    def __init__(self, path: Path) -> None:
        self._f = open(path, "w+b")  # noqa: SIM115 (closed in close())
        self.error: OSError | None = None
        self._pos = 0

    def _guard(self, fn: Any, *args: Any, default: Any = None) -> Any:
        if self.error is not None:
            return default
        try:
            return fn(*args)
        except OSError as err:
            self.error = err
            return default

    def write(self, data: Any) -> int:
        n = memoryview(data).nbytes
        self._guard(self._f.write, data)
        self._pos += n
        return n

    def read(self, n: int = -1) -> bytes:
        out = self._guard(self._f.read, n, default=b"") if self.error is None else b"\0" * max(n, 0)
        self._pos += len(out)
        return out

    def readinto(self, b: Any) -> int:
        data = self.read(len(memoryview(b)))
        memoryview(b)[: len(data)] = data
        return len(data)

    def seek(self, pos: int, whence: int = 0) -> int:
        # after a failed write every call is answered from a virtual position: HDF5 finishes cleanly
        got = self._guard(self._f.seek, pos, whence)
        self._pos = got if got is not None else (pos if whence == 0 else self._pos + pos)
        return self._pos

    def tell(self) -> int:
        return self._pos

    def truncate(self, size: int | None = None) -> int:
        return self._guard(self._f.truncate, size, default=size or 0)

    def flush(self) -> None:
        self._guard(self._f.flush)

    def close(self) -> None:
        self._guard(self._f.close)
        if not self._f.closed:
            self._f.close()


class EventFileWriter:
    """Append events to `.npz` / `.h5` (module docstring); nothing is left on an exception."""

    def __init__(
        self, path: str | os.PathLike[str], *, overwrite: bool = False, chunk: int = 1 << 20
    ) -> None:
        self.path = Path(path)
        self.suffix = self.path.suffix.lower()
        if self.suffix not in EVENT_FILE_SUFFIXES:
            raise EventWriterError(
                f"output {self.path}: unknown suffix {self.path.suffix!r} "
                f"(use {', '.join(EVENT_FILE_SUFFIXES)})"
            )
        self.overwrite = overwrite
        self.chunk = chunk
        self.sensor_size: tuple[int, int] | None = None
        self.count = 0
        self._atomic: Any = None

    # ------------------------------------------------------------------ context
    def __enter__(self) -> EventFileWriter:
        self._atomic = atomic_write(self.path, overwrite=self.overwrite)
        self._tmp = self._atomic.__enter__()
        try:
            self._open()
        except BaseException:
            self._atomic.__exit__(*_exc_info())
            raise
        return self

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        try:
            if et is None:
                self._finish()
            else:
                self._abort()
        except BaseException:
            self._atomic.__exit__(*_exc_info())
            raise
        self._atomic.__exit__(et, ev, tb)

    # ------------------------------------------------------------------ npz
    def _open(self) -> None:
        if self.suffix == ".npz":
            self._spool = tempfile.TemporaryDirectory(
                prefix=f".{self.path.name}.{os.getpid()}.", suffix=".spool.partial", dir=self.path.parent
            )
            self._raw = {k: open(Path(self._spool.name) / k, "wb") for k in _NPZ_FIELDS}  # noqa: SIM115
            return
        import h5py
        import hdf5plugin

        self._file = _LatchingFile(self._tmp)
        self._h5 = h5py.File(self._file, "w")
        comp = hdf5plugin.Blosc(cname="zstd", clevel=3, shuffle=hdf5plugin.Blosc.SHUFFLE)
        g = self._h5.create_group("events")
        self._ds = {
            k: g.create_dataset(
                k, shape=(0,), maxshape=(None,), dtype=dt, chunks=(min(self.chunk, 1 << 18),), **comp
            )
            for k, dt in (("x", np.uint16), ("y", np.uint16), ("t", np.uint32), ("p", np.uint8))
        }
        self._comp = comp
        self._t_offset: int | None = None
        self._ms_to_idx: list[np.ndarray] = []
        self._next_ms = 0

    def append(self, events: np.ndarray) -> None:
        """Append `EVENT_DTYPE` events [N] (time-sorted after those before)."""
        if events.dtype != EVENT_DTYPE:
            raise EventWriterError(f"append: expected EVENT_DTYPE events, got {events.dtype}")
        if not events.size:
            return
        if self.suffix == ".npz":
            for k, dt in _NPZ_FIELDS.items():
                self._raw[k].write(np.ascontiguousarray(events[k], dtype=dt).tobytes())
        else:
            self._append_h5(events)
        self.count += events.size

    def _append_h5(self, events: np.ndarray) -> None:
        t = events["t"].astype(np.int64)
        if self._t_offset is None:
            self._t_offset = int(t[0])
        rel = t - self._t_offset
        if int(rel.min()) < 0 or int(rel.max()) > np.iinfo(np.uint32).max:
            raise EventWriterError(
                f"events.h5: times {int(t.min())}..{int(t.max())} us do not fit uint32 after t_offset "
                f"{self._t_offset} us (unsorted, or longer than 71 minutes): use .npz"
            )
        n0 = self.count
        for k, dt in (("x", np.uint16), ("y", np.uint16), ("t", np.uint32), ("p", np.uint8)):
            ds = self._ds[k]
            ds.resize((n0 + events.size,))
            ds[n0:] = (rel if k == "t" else events[k]).astype(dt)
        last_ms = int(rel[-1]) // 1000
        if last_ms >= self._next_ms:
            ms = np.arange(self._next_ms, last_ms + 1, dtype=np.int64) * 1000
            self._ms_to_idx.append((np.searchsorted(rel, ms, side="left") + n0).astype(np.uint64))
            self._next_ms = last_ms + 1

    # ------------------------------------------------------------------ end
    def _finish(self) -> None:
        if self.suffix == ".npz":
            self._finish_npz()
            return
        idx = np.concatenate(self._ms_to_idx) if self._ms_to_idx else np.empty(0, np.uint64)
        self._h5.create_dataset("ms_to_idx", data=idx, **self._comp)
        self._h5.create_dataset("t_offset", data=np.int64(self._t_offset or 0))
        if self.sensor_size:
            attrs = self._h5.attrs
            attrs["height"], attrs["width"] = int(self.sensor_size[0]), int(self.sensor_size[1])
            del attrs
        self._close_h5()
        if self._file.error is not None:
            raise self._file.error

    def _close_h5(self) -> None:
        """Drop every h5py handle, close the file, then the Python file under it (h5py objects
        outliving their fileobj crash the interpreter at exit)."""
        self._ds.clear()
        try:
            self._h5.close()
        finally:
            del self._h5
            self._file.close()

    def _finish_npz(self) -> None:
        from numpy.lib import format as npformat

        for fh in self._raw.values():
            fh.close()
        try:
            with zipfile.ZipFile(self._tmp, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
                for k, dt in _NPZ_FIELDS.items():
                    with zf.open(f"{k}.npy", "w", force_zip64=True) as member:
                        hdr = {"descr": npformat.dtype_to_descr(np.dtype(dt)), "fortran_order": False}
                        npformat.write_array_header_1_0(member, {**hdr, "shape": (self.count,)})
                        with open(Path(self._spool.name) / k, "rb") as src:
                            while block := src.read(1 << 20):
                                member.write(block)
                size = np.asarray(self.sensor_size or (0, 0), dtype=np.int64)
                with zf.open("sensor_size.npy", "w") as member:
                    npformat.write_array(member, size)
        finally:
            self._spool.cleanup()

    def _abort(self) -> None:
        if self.suffix == ".npz":
            for fh in self._raw.values():
                fh.close()
            self._spool.cleanup()
            return
        self._close_h5()


def _exc_info() -> tuple[Any, Any, Any]:
    import sys

    return sys.exc_info()
