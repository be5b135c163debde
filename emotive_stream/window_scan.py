"""One pass over a packet's times: what `EventWindower.push` decides a packet's fate by.

`scan_packet` walks the event times in order, with `before` = the latest time seen (the grid's
last time, then the running maximum). It stops at the first event that jumps back by more than
the tolerance (`t < before - tol`) or forward by more than the gap (`t > before + max_gap`),
and returns a :class:`Scan` of the events before it: whether they are in order (each at or
after `before`), their running maximum with the last time, and how many fall before the oldest
time the windower keeps.

Backend: numba (the default), one compiled call per packet on the strided `t` field (unaligned
int64 loads: here faster than assembling each time from the record's bytes, which keeps the
sortedness pass from vectorising); with `EMOTIVE_NO_NUMBA` set, or numba unusable, numpy (the
fallback and the reference: the same `Scan`, field for field).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from emotive_core.events import EVENT_DTYPE
from emotive_core.numba_kernels import KernelInt, LazyKernels, jit, readonly

BACKWARDS = "backwards"
GAP = "gap"
_JUMPS = (None, BACKWARDS, GAP)  # the kernel's jump codes 0, 1, 2


class Scan(NamedTuple):
    """What one pass over a packet's times found (times in microseconds).

    cut: events `[:cut]` come before the first jump (all of them where `jump` is None).
    jump: None, BACKWARDS (a bag loop) or GAP (forward by more than the gap).
    in_order: `[:cut]` is non-decreasing and not before the last time seen.
    t_max: the latest of the last time seen and the times of `[:cut]`.
    late: how many of `[:cut]` lie before `keep_from`.
    """

    cut: int
    jump: str | None
    in_order: bool
    t_max: int
    late: int


def _scan_py(
    t: np.ndarray, last: int, tol: int, max_gap: int, keep_from: int
) -> tuple[int, int, bool, KernelInt, KernelInt]:
    """t: int64 [N >= 1], the strided `t` field of the packet. Returns (cut, jump code, in_order,
    t_max, late) as `Scan`."""
    n = t.size
    down = 0  # the usual packet first: sorted, after the last, within max_gap of it (no jump):
    for i in range(1, n):  # a pass without a loop-carried dependency but the count (~1 ns an event)
        down += t[i] < t[i - 1]
    if down == 0 and t[0] >= last and t[n - 1] <= last + max_gap:
        late = np.searchsorted(t, keep_from) if t[0] < keep_from else 0
        return n, 0, True, t[n - 1], late
    before = np.int64(last)  # the latest time before event i
    in_order = True
    late = 0
    for i in range(n):
        ti = t[i]
        if ti < before - tol:
            return i, 1, in_order, before, late
        if ti > before + max_gap:
            return i, 2, in_order, before, late
        if ti < before:
            in_order = False
        else:
            before = ti
        if ti < keep_from:
            late += 1
    return n, 0, in_order, before, late


def _build() -> Callable[..., tuple[Any, ...]]:
    """Compile (or load) the two signatures used: a read-only strided int64 field of a packet
    of N >= 2 events, and of one event (numpy calls a single element contiguous)."""
    kernel = jit(_scan_py)
    for n in (2, 1):
        kernel(readonly(np.zeros(n, EVENT_DTYPE)["t"]), 0, 1, 1, 0)
    return kernel


#: The compiled scan (`KERNELS.compile_s`: seconds the first use took).
KERNELS: LazyKernels[Callable[..., tuple[Any, ...]]] = LazyKernels("the windower's packet scan", _build)


def scan_packet(
    t: np.ndarray,
    last: int,
    tol: int,
    max_gap: int,
    keep_from: int,
    kernel: Callable[..., tuple[Any, ...]] | None,
) -> Scan:
    """Scan the times `t` (int64 [N >= 1], the `t` field of a packet) after the last time seen
    `last`, with the backward tolerance `tol`, the largest forward step `max_gap` and the oldest
    time kept `keep_from` (us, Python ints); with the compiled `kernel` (`KERNELS.select`), or
    numpy where it is None."""
    if kernel is None:
        return _scan_numpy(t, last, tol, max_gap, keep_from)
    cut, jump, in_order, t_max, late = kernel(readonly(t), last, tol, max_gap, keep_from)
    return Scan(cut, _JUMPS[jump], bool(in_order), int(t_max), int(late))


def _scan_numpy(t: np.ndarray, last: int, tol: int, max_gap: int, keep_from: int) -> Scan:
    """`scan_packet` in numpy: t int64 [N >= 1] (a strided field is fine)."""
    first = int(t[0])
    if last <= first and int(t[-1]) <= last + max_gap:  # the usual packet: after the last, within
        c = np.ascontiguousarray(t)  # max_gap of it; sorted -> no jump (else the full test)
        if bool((c[1:] >= c[:-1]).all()):
            late = int(np.count_nonzero(c < keep_from)) if first < keep_from else 0
            return Scan(len(t), None, True, int(c[-1]), late)
    running = np.maximum.accumulate(t)
    before = np.empty_like(running)
    before[0] = last
    np.maximum(running[:-1], last, out=before[1:])
    back = t < before - tol
    gap = t > before + max_gap
    bad = np.flatnonzero(back | gap)
    cut = len(t) if len(bad) == 0 else int(bad[0])
    jump = None if len(bad) == 0 else BACKWARDS if back[cut] else GAP
    head = t[:cut]
    in_order = bool(np.all(head >= before[:cut]))
    if cut == 0:
        return Scan(0, jump, in_order, last, 0)
    late = int(np.count_nonzero(head < keep_from)) if first < keep_from or not in_order else 0
    return Scan(cut, jump, in_order, max(last, int(running[cut - 1])), late)
