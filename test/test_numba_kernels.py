"""The one lazy-kernel helper: built once per process, the backend choice, the disabled flag and
the error texts, for kernels that build, that lack numba and that fail to compile."""

from __future__ import annotations

import threading

import pytest

from emotive_core.numba_kernels import KernelBackendError, LazyKernels, numba_disabled
from emotive_core.recordings import evt3_numba
from emotive_core.recordings.evt3_words import Evt3BackendError
from emotive_core.representations import jit


class _Counting:
    def __init__(self, outcome: object) -> None:
        self.calls = 0
        self.outcome = outcome

    def __call__(self) -> object:
        self.calls += 1
        if isinstance(self.outcome, BaseException):
            raise self.outcome
        return self.outcome


def test_built_once_and_selected_by_backend(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("EMOTIVE_NO_NUMBA", raising=False)
    build = _Counting("kernels")
    lk = LazyKernels("the test kernels", build)
    threads = [threading.Thread(target=lk.get) for _ in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert build.calls == 1 and lk.compile_s is not None and lk.error is None
    assert lk.select("auto") == lk.select("numba") == "kernels" and lk.select("numpy") is None
    assert lk.backend() == "numba"
    with pytest.raises(KernelBackendError, match="the test kernels: backend must be .*got 'cuda'"):
        lk.select("cuda")
    monkeypatch.setenv("EMOTIVE_NO_NUMBA", "1")
    assert numba_disabled() and lk.select("auto") is None and lk.backend() == "numpy"
    assert lk.select("numba") == "kernels"  # asked for by name, numba still runs
    monkeypatch.setenv("EMOTIVE_NO_NUMBA", "0")
    assert not numba_disabled() and lk.select("auto") == "kernels"
    assert build.calls == 1


def test_without_numba_the_numpy_path_and_a_clear_error() -> None:
    build = _Counting(ImportError("No module named 'numba'"))
    lk = LazyKernels("the test kernels", build)
    assert lk.get() is None and lk.get() is None and build.calls == 1
    assert lk.error == "numba does not import: No module named 'numba'"
    assert lk.select("auto") is None and lk.backend() == "numpy"
    with pytest.raises(Evt3BackendError, match=r"'numba' requested but numba is unusable \(numba does"):
        lk.select("numba", Evt3BackendError)


def test_a_failing_compile_warns_once_and_falls_back() -> None:
    lk = LazyKernels("the test kernels", _Counting(TypeError("cannot unify int64 and float64")))
    with pytest.warns(RuntimeWarning, match="failed to compile the test kernels: TypeError: cannot unify"):
        assert lk.get() is None
    assert lk.get() is None and lk.select("auto") is None  # no second warning, no second build
    with pytest.raises(KernelBackendError, match="TypeError: cannot unify"):
        lk.select("numba")


def test_the_two_numba_users_share_the_helper() -> None:
    assert isinstance(evt3_numba.KERNELS, LazyKernels) and isinstance(jit.KERNELS, LazyKernels)
    assert issubclass(Evt3BackendError, KernelBackendError)
