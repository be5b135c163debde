"""The windower's packet scan: numba against numpy and a plain loop, scan by scan and on random
packet streams through the whole windower (windows, resets, counters)."""

from __future__ import annotations

import contextlib
from dataclasses import asdict
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba_paths import numpy_path
from test_windows import ev

from emotive_stream.window_scan import KERNELS, Scan, scan_packet
from emotive_stream.windows import EventWindower, Window


@pytest.fixture(scope="module")
def numba_scan() -> Any:
    """The compiled scan kernel; skips where numba is unusable or off."""
    kernel = KERNELS.select("auto")
    if kernel is None:
        pytest.skip("numba scan off (EMOTIVE_NO_NUMBA) or numba unavailable")
    return kernel


def loop_scan(t: list[int], last: int, tol: int, max_gap: int, keep_from: int) -> Scan:
    """The scan's rule, event by event in plain Python."""
    before, in_order, late = last, True, 0
    for i, v in enumerate(t):
        if v < before - tol or v > before + max_gap:
            return Scan(i, "backwards" if v < before - tol else "gap", in_order, before, late)
        in_order = in_order and v >= before
        before = max(before, v)
        late += v < keep_from
    return Scan(len(t), None, in_order, before, late)


@settings(max_examples=300, deadline=None)
@given(
    steps=st.lists(st.sampled_from([0, 1, 2, 7, -1, -3, -10, -11, 50, 51, 400]), min_size=1, max_size=40),
    last_off=st.integers(-15, 15),
    keep_off=st.integers(-30, 60),
)
def test_scans_match_a_plain_loop(numba_scan: Any, steps: list[int], last_off: int, keep_off: int) -> None:
    """Steps straddle the tolerance (10: -10 stays, -11 resets) and the gap (50: +50 stays, +51 resets)."""
    t = 1_000 + np.cumsum(steps)
    last = int(t[0]) + last_off
    args = (last, 10, 50, int(t[0]) + keep_off)
    want = loop_scan([int(v) for v in t], *args)
    assert scan_packet(ev(t)["t"], *args, numba_scan) == want
    assert scan_packet(ev(t)["t"], *args, None) == want


def random_stream(rng: np.random.Generator, window: int) -> list[np.ndarray]:
    """Packets of 0..400 events at a random rate: in order, shuffled inside a packet, late events (up
    to 3 windows back), duplicates, bag loops (backwards), long gaps and a one-event packet."""
    packets = []
    now = int(rng.integers(0, 10**9))
    for _ in range(int(rng.integers(20, 120))):
        n = int(rng.integers(0, 401))
        span = int(rng.integers(1, 3 * window))
        t = now + np.sort(rng.integers(0, span, n))
        kind = rng.random()
        if kind < 0.15 and n:
            t = rng.permutation(t)
        elif kind < 0.3 and n:
            late = rng.random(n) < 0.05
            t[late] -= rng.integers(0, 3 * window, int(late.sum()))
        elif kind < 0.36 and n:
            t[int(rng.integers(0, n)) :] -= int(rng.integers(window, 50 * window))  # backwards
        elif kind < 0.42 and n:
            t[int(rng.integers(0, n)) :] += int(rng.integers(20 * window, 100 * window))  # gap
        elif kind < 0.45:
            t = t[:1]
        if len(t):
            now = int(t.max())
        packets.append(ev(t, x=int(rng.integers(0, 640))))
    return packets


def window_record(w: Window) -> tuple[Any, ...]:
    return (
        w.index,
        w.epoch,
        w.t_start_us,
        w.t_end_us,
        w.partial,
        w.events_prev.tobytes(),
        w.events_curr.tobytes(),
    )


@pytest.mark.parametrize("seed", range(40))
def test_numba_and_numpy_scans_window_random_streams_alike(numba_scan: Any, seed: int) -> None:
    rng = np.random.default_rng(seed)
    window = int(rng.integers(10, 2_000))
    config: dict[str, Any] = dict(
        window_us=window,
        hop_us=int(window * rng.choice([0.3, 1.0, 1.7])),
        emit_empty=bool(rng.random() < 0.5),
        require_previous=bool(rng.random() < 0.5),
        backward_tolerance_us=int(rng.integers(0, 3 * window)),
        max_gap_us=int(rng.integers(3, 15) * window),
        max_buffer_events=int(rng.choice([200, 1_000, 20_000_000])),
    )
    packets = random_stream(rng, window)
    runs = []
    for numpy_scan in (False, True):
        with numpy_path() if numpy_scan else contextlib.nullcontext():
            w = EventWindower(**config)
        assert (w._scan_kernel is None) == numpy_scan
        wins = [[window_record(x) for x in w.push(p)] for p in packets]
        wins.append([window_record(x) for x in w.flush()])
        runs.append((wins, list(w.resets), asdict(w.stats)))
    assert runs[0] == runs[1]
    TOTALS.update({k: TOTALS.get(k, 0) + v for k, v in runs[0][2].items()})
    TOTALS["backwards"] = TOTALS.get("backwards", 0) + sum(r.reason == "backwards" for r in runs[0][1])
    TOTALS["gap"] = TOTALS.get("gap", 0) + sum(r.reason == "gap" for r in runs[0][1])


TOTALS: dict[str, int] = {}


def test_the_random_streams_hit_every_case(numba_scan: Any) -> None:
    """The streams above reach each decision (runs after them: pytest keeps file order)."""
    if not TOTALS:
        pytest.skip("the random-stream comparison did not run")
    for key in ("windows_emitted", "empty_skipped", "late_dropped", "overflow_dropped", "backwards", "gap"):
        assert TOTALS[key] > 0, key
