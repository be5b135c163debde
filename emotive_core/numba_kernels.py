"""Lazy numba kernels with a numpy fallback: the one place that imports numba.

A module with a numba fast path builds one `LazyKernels(what, build)`: `build()` jits the
plain-Python kernels with `jit` and calls each once with the signature the module uses (so the
compile, or the load from numba's on-disk cache, happens there). `LazyKernels` runs it once per
process, on first use and under a lock, and remembers why it failed. `select(backend)` is the
fast-path / fallback choice of every caller: the kernels, or None for the numpy path.

`EMOTIVE_NO_NUMBA` set to anything but "" or "0" forces the numpy path ("auto"). Where no
cache dir is writable (a read-only install without `NUMBA_CACHE_DIR`), kernels are compiled
without the on-disk cache and a warning says so.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from typing import Any, Generic, Literal, ParamSpec, TypeAlias, TypeVar

import numpy as np

from emotive_core.errors import EmotiveError

__all__ = [
    "BACKENDS",
    "Backend",
    "KernelBackendError",
    "KernelInt",
    "LazyKernels",
    "jit",
    "numba_disabled",
    "numpy_path",
    "readonly",
]

_log = logging.getLogger(__name__)
Backend = Literal["auto", "numba", "numpy"]
BACKENDS: tuple[Backend, ...] = ("auto", "numba", "numpy")
K = TypeVar("K")
P = ParamSpec("P")
R = TypeVar("R")
#: An integer scalar in a kernel body: a Python int or a numpy integer (both int64 to numba,
#: which infers the types itself; mypy tells them apart).
KernelInt: TypeAlias = int | np.integer[Any]


class KernelBackendError(EmotiveError):
    """An unknown backend name, or `backend="numba"` where numba cannot be used."""


def numba_disabled() -> bool:
    """`EMOTIVE_NO_NUMBA` set to anything but "" or "0" forces the numpy path."""
    return os.environ.get("EMOTIVE_NO_NUMBA", "") not in ("", "0")


@contextlib.contextmanager
def numpy_path() -> Iterator[None]:
    """Force the numpy path (`EMOTIVE_NO_NUMBA=1`) inside the block (tests and benches cross-check
    the two paths)."""
    old = os.environ.get("EMOTIVE_NO_NUMBA")
    os.environ["EMOTIVE_NO_NUMBA"] = "1"
    try:
        yield
    finally:
        if old is None:
            del os.environ["EMOTIVE_NO_NUMBA"]
        else:
            os.environ["EMOTIVE_NO_NUMBA"] = old


def jit(fn: Callable[P, R], *, fastmath: bool | set[str] = False) -> Callable[P, R]:
    """`njit(cache=True, nogil=True, fastmath=fastmath)(fn)`; without the on-disk cache where no
    cache dir is writable. Raises ImportError where numba does not import."""
    from numba import njit

    try:
        return njit(cache=True, nogil=True, fastmath=fastmath)(fn)
    except RuntimeError as err:  # numba: "cannot cache function ...: no locator available"
        _log.warning("%s: numba cannot cache (%s); set NUMBA_CACHE_DIR to a writable dir", fn.__module__, err)
        return njit(cache=False, nogil=True, fastmath=fastmath)(fn)


def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view: one compiled signature whatever the caller's array flags."""
    v = a.view()
    v.flags.writeable = False
    return v


class LazyKernels(Generic[K]):
    """Kernels built by `build()` once per process, on first use; None where numba is unusable.

    what: what the kernels are for, in messages ("the evt3 decoder").
    """

    def __init__(self, what: str, build: Callable[[], K]) -> None:
        self.what = what
        self._build = build
        self._lock = threading.Lock()
        self._kernels: K | None = None
        #: why numba is unusable (None: not tried yet, or fine)
        self.error: str | None = None
        #: seconds the first use took to compile (or load from the on-disk cache) the kernels
        self.compile_s: float | None = None

    def get(self) -> K | None:
        """The compiled kernels (built now if not yet tried), or None where numba is unusable."""
        if self._kernels is not None or self.error is not None:
            return self._kernels
        with self._lock:
            if self._kernels is not None or self.error is not None:
                return self._kernels
            t0 = time.perf_counter()
            try:
                kernels = self._build()
            except ImportError as err:
                self.error = f"numba does not import: {err}"
                return None
            except Exception as err:  # noqa: BLE001 - a broken numba install must not break the numpy path
                self.error = f"numba failed to compile {self.what}: {type(err).__name__}: {err}"
                warnings.warn(f"{self.error}; using numpy", RuntimeWarning, stacklevel=3)
                return None
            self.compile_s = time.perf_counter() - t0
            self._kernels = kernels
            return kernels

    def select(self, backend: str = "auto", error: type[KernelBackendError] = KernelBackendError) -> K | None:
        """The kernels `backend` asks for, or None for the numpy path.

        "auto": numba unless `EMOTIVE_NO_NUMBA` is set or numba is unusable; "numba": the
        kernels, or `error` where numba is unusable; "numpy": None. `error` for another name.
        """
        if backend == "auto":
            return None if numba_disabled() else self.get()
        if backend == "numpy":
            return None
        if backend != "numba":
            raise error(f"{self.what}: backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        kernels = self.get()
        if kernels is None:
            raise error(f"{self.what}: backend='numba' requested but numba is unusable ({self.error})")
        return kernels

    def backend(self) -> Literal["numba", "numpy"]:
        """The path "auto" takes now (compiles the kernels if needed)."""
        return "numpy" if self.select("auto") is None else "numba"
