"""EventWindower against hand-computed windows and a brute-force reference, with either packet scan
(numba where usable, and the numpy fallback)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba_paths import numpy_path

from emotive_core.events import EVENT_DTYPE
from emotive_stream.windows import EventWindower, WindowConfigError, WindowInputError


@pytest.fixture(scope="module", autouse=True, params=["auto", "numpy"])
def scan_backend(request: pytest.FixtureRequest) -> Iterator[str]:
    """Every test of this module once with the default scan (numba where usable), once with numpy."""
    with numpy_path() if request.param == "numpy" else contextlib.nullcontext():
        yield request.param


def ev(times: Sequence[int] | np.ndarray, x: int = 1) -> np.ndarray:
    t = np.asarray(times, dtype=np.int64)
    out = np.zeros(len(t), EVENT_DTYPE)
    out["t"] = t
    out["x"] = x
    out["p"] = 1
    return out


def ts(arr: np.ndarray) -> list[int]:
    return [int(v) for v in arr["t"]]


def test_back_to_back_windows_by_hand() -> None:
    w = EventWindower(100, require_previous=False)
    wins = w.push(ev(range(0, 360, 10)))
    # complete once an event at or after the end arrived: [0,100), [100,200), [200,300)
    assert [(x.index, x.t_start_us, x.t_end_us) for x in wins] == [(0, 0, 100), (1, 100, 200), (2, 200, 300)]
    assert ts(wins[0].events_curr) == list(range(0, 100, 10))
    assert ts(wins[0].events_prev) == []
    assert ts(wins[1].events_prev) == list(range(0, 100, 10))
    assert ts(wins[2].events_curr) == list(range(200, 300, 10))
    assert w.push(ev([399])) == []  # 399 < 400: window [300, 400) still open
    (last,) = w.push(ev([400]))
    assert ts(last.events_curr) == list(range(300, 360, 10)) + [399]


def test_origin_is_first_event_and_previous_required() -> None:
    w = EventWindower(100)  # require_previous: first window [t0 + 100, t0 + 200)
    wins = w.push(ev([1_000_007, 1_000_050, 1_000_150, 1_000_299, 1_000_300]))
    assert [(x.t_start_us, x.t_end_us) for x in wins] == [(1_000_107, 1_000_207)]
    assert ts(wins[0].events_prev) == [1_000_007, 1_000_050]
    assert ts(wins[0].events_curr) == [1_000_150]


def test_overlapping_hop_by_hand() -> None:
    w = EventWindower(100, 50)  # first window index ceil(100/50) = 2: [100, 200), prev [0, 100)
    wins = w.push(ev(range(0, 310, 25)))
    got = [(x.index, x.t_start_us, x.t_end_us, ts(x.events_prev), ts(x.events_curr)) for x in wins]
    assert got == [
        (2, 100, 200, [0, 25, 50, 75], [100, 125, 150, 175]),
        (3, 150, 250, [50, 75, 100, 125], [150, 175, 200, 225]),
        (4, 200, 300, [100, 125, 150, 175], [200, 225, 250, 275]),
    ]
    # memory: only what the next window [250, 350) and its previous [150, 250) need is kept
    assert w.stats.buffered_events == len(range(150, 310, 25))


def test_hop_longer_than_window_skips_time() -> None:
    w = EventWindower(100, 250, require_previous=False)
    wins = w.push(ev(range(0, 800, 10)))
    assert [(x.t_start_us, x.t_end_us) for x in wins] == [(0, 100), (250, 350), (500, 600)]
    assert ts(wins[1].events_prev) == list(range(150, 250, 10))


@pytest.mark.parametrize("emit_empty", [True, False])
def test_gap_gives_empty_windows_or_skips_them(emit_empty: bool) -> None:
    w = EventWindower(100, emit_empty=emit_empty, require_previous=False)
    wins = w.push(ev([0, 50, 420]))
    spans = [(x.t_start_us, x.empty) for x in wins]
    if emit_empty:
        assert spans == [(0, False), (100, True), (200, True), (300, True)]
        assert w.stats.empty_skipped == 0
    else:
        assert spans == [(0, False)]
        assert w.stats.empty_skipped == 3
    assert w.stats.resets == 0


def test_long_gap_resets_the_grid() -> None:
    w = EventWindower(100, require_previous=False, max_gap_us=1_000)
    w.push(ev([0, 50, 99]))
    wins = w.push(ev([5_000, 5_050, 5_100]))
    assert w.stats.resets == 1 and w.resets[-1].reason == "gap"
    assert (w.resets[-1].last_t_us, w.resets[-1].new_t_us) == (99, 5_000)
    # the open window [0, 100) is abandoned; the new grid starts at 5_000
    got = [(x.epoch, x.index, x.t_start_us, ts(x.events_curr)) for x in wins]
    assert got == [(1, 0, 5_000, [5_000, 5_050])]


def test_backwards_jump_resets_and_keeps_working() -> None:
    w = EventWindower(100, backward_tolerance_us=10)
    first = w.push(ev(range(0, 310, 10)))
    assert [x.t_start_us for x in first] == [100, 200]
    # bag loop, in the middle of one chunk: 300 -> 5
    wins = w.push(ev([305, 5, 15, 120, 230, 330]))
    assert w.stats.resets == 1 and w.epoch == 1
    reset = w.resets[-1]
    assert (reset.reason, reset.epoch, reset.last_t_us, reset.new_t_us) == ("backwards", 1, 305, 5)
    # new origin 5: first window [105, 205) with prev [5, 105), complete at 230
    assert [(x.epoch, x.t_start_us, ts(x.events_prev), ts(x.events_curr)) for x in wins] == [
        (1, 105, [5, 15], [120]),
        (1, 205, [120], [230]),
    ]


def test_small_disorder_is_merged_not_reset() -> None:
    w = EventWindower(100, require_previous=False, backward_tolerance_us=40)
    wins = w.push(ev([0, 40, 60, 45, 30, 90, 101]))
    assert w.stats.resets == 0
    assert ts(wins[0].events_curr) == [0, 30, 40, 45, 60, 90]
    # 95 arrives after window [0, 100) went out: late, but still inside the next window's V_p
    w.push(ev([95, 150]))
    (nxt,) = w.push(ev([200]))
    assert ts(nxt.events_prev) == [0, 30, 40, 45, 60, 90, 95]


def test_buffer_cap_drops_oldest_and_counts() -> None:
    w = EventWindower(1_000, require_previous=False, max_buffer_events=50)
    w.push(ev(np.arange(200)))  # 200 events inside the first window
    assert w.stats.buffered_events == 50
    assert w.stats.overflow_dropped == 150
    (win,) = w.push(ev([1_000]))  # the cap holds with this event too: 150 goes
    assert w.stats.overflow_dropped == 151
    assert ts(win.events_curr) == list(range(151, 200))


def test_memory_stays_bounded_at_a_high_rate() -> None:
    w = EventWindower(10_000)  # 10 ms windows, 1 event/us in 1 ms chunks
    peak = 0
    for k in range(60):
        w.push(ev(np.arange(k * 1_000, (k + 1) * 1_000)))
        peak = max(peak, w.stats.buffered_events)
    assert peak <= 2 * 10_000 + 1_000  # previous + current window + one chunk
    assert w.stats.windows_emitted == 4  # ends 20..50 ms; [50, 60) needs t >= 60 ms


def test_flush_returns_the_open_window() -> None:
    w = EventWindower(100, require_previous=False)
    w.push(ev([0, 50, 120, 130]))
    (tail,) = w.flush()
    assert tail.partial
    assert (tail.t_start_us, ts(tail.events_curr), ts(tail.events_prev)) == (100, [120, 130], [0, 50])
    assert w.flush() == []


def test_bad_config_and_input_raise_typed_errors() -> None:
    with pytest.raises(WindowConfigError, match="window_us"):
        EventWindower(0)
    with pytest.raises(WindowConfigError, match="hop_us"):
        EventWindower(100, -5)
    with pytest.raises(WindowConfigError, match="max_gap_us"):
        EventWindower(100, max_gap_us=150)
    with pytest.raises(WindowInputError, match="EVENT_DTYPE"):
        EventWindower().push(np.zeros(3))


def reference_windows(
    times: np.ndarray, window: int, hop: int, first: int
) -> list[tuple[int, list[int], list[int]]]:
    """Brute force: every window k >= first whose end is <= the latest time, by masking."""
    t0, tmax = int(times[0]), int(times.max())
    out = []
    k = first
    while t0 + k * hop + window <= tmax:
        s = t0 + k * hop
        prev = sorted(int(v) for v in times if s - window <= v < s)
        curr = sorted(int(v) for v in times if s <= v < s + window)
        out.append((s, prev, curr))
        k += 1
    return out


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(st.integers(0, 40), min_size=1, max_size=80),
    window=st.integers(5, 60),
    hop=st.integers(3, 70),
    cuts=st.lists(st.integers(0, 80), max_size=10),
)
def test_any_chunking_matches_brute_force(steps: list[int], window: int, hop: int, cuts: list[int]) -> None:
    times = 1_000 + np.cumsum(steps)
    w = EventWindower(window, hop, max_gap_us=10_000)
    bounds = sorted({0, len(times), *[c for c in cuts if c < len(times)]})
    got = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        got += w.push(ev(times[a:b]))
    assert [(x.t_start_us, ts(x.events_prev), ts(x.events_curr)) for x in got] == reference_windows(
        times, window, hop, w.first_index
    )


def test_emitted_windows_do_not_change_while_the_stream_goes_on() -> None:
    """Windows are views of the buffer: later packets (in order, out of order, past a segment's end)
    must not change an emitted window's events."""
    w = EventWindower(100, backward_tolerance_us=100)
    rng = np.random.default_rng(0)
    kept: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for k in range(2_000):  # 200 k events (past a 65 k-event segment) in 100 us chunks; every 7th shuffled
        t = np.arange(k * 100, (k + 1) * 100)
        if k % 7 == 3:
            t = rng.permutation(t)
        chunk = ev(t, x=k % 50)
        for win in w.push(chunk):
            kept.append((win.events_prev, win.events_prev.copy(), win.events_curr, win.events_curr.copy()))
    assert len(kept) == 1_998  # windows 1 .. 1998 (window 0 has no previous; 1999 is still open)
    for prev, prev0, curr, curr0 in kept:
        assert np.array_equal(prev, prev0)
        assert np.array_equal(curr, curr0)
        assert len(curr) == 100 and np.all(np.diff(curr["t"]) == 1)
