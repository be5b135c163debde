"""Event windowing: fixed-length windows on a hop grid, with the previous window kept.

Window `k` (since the last reset) covers `[t0 + k * hop, t0 + k * hop + window)` in
microseconds, where `t0` is the first event time after the reset. Each emitted
:class:`Window` carries the current events and the events of the window before it,
`[t_start - window, t_start)`, for the spatial branch. A window is complete (and emitted)
as soon as an event at or after its end arrives. Memory is bounded: events older than the
next window's previous window are dropped, and a hard cap on buffered events drops the
oldest beyond it (counted).

Buffer: one append-only array per segment (`_Buffer`). Each event is copied once into it; windows
are views into it; a full segment moves its kept tail into a new one (3x the kept events), so the
copy per event stays about 1.3 (the old re-concatenation per window copied each event about twice,
~17 ms per window at 5 M ev/s, bench/node_cost.py). A segment is never written below its end, so
the views of emitted windows stay valid while the windower goes on. A decoder may also write a
chunk straight into the free space behind the buffered events (`reserve`, then `push_reserved`):
the usual chunk (no time jump, no late event) is then buffered without that copy.

Each packet is first scanned once (`window_scan.scan_packet`: numba, or the numpy fallback) for
the first time jump, whether it is in order, its latest time and its late events; the windower
decides from that scan alone.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE
from emotive_stream.window_scan import KERNELS as SCAN_KERNELS
from emotive_stream.window_scan import Scan, scan_packet


class WindowConfigError(EmotiveError):
    """A windowing parameter is out of range."""


class WindowInputError(EmotiveError):
    """Events handed to the windower are not EVENT_DTYPE arrays."""


@dataclass(frozen=True)
class Window:
    """One complete window of events.

    `events_prev` holds `[t_start_us - window_us, t_start_us)`, `events_curr` holds
    `[t_start_us, t_end_us)`; both `EVENT_DTYPE`, sorted by `t` (microseconds).
    `index` counts windows since the last reset (`epoch` counts resets). `partial` is
    true only for the open window returned by :meth:`EventWindower.flush`.
    """

    index: int
    epoch: int
    t_start_us: int
    t_end_us: int
    events_prev: np.ndarray
    events_curr: np.ndarray
    partial: bool = False

    @property
    def empty(self) -> bool:
        """True when the current window holds no events."""
        return len(self.events_curr) == 0

    @property
    def window_us(self) -> int:
        """Window length in microseconds."""
        return self.t_end_us - self.t_start_us


@dataclass(frozen=True)
class Reset:
    """A discontinuity in event time that restarted the window grid."""

    epoch: int  # the epoch that starts with this reset
    reason: str  # "backwards" (time jumped back, e.g. a bag loop) or "gap" (jump forward > max_gap_us)
    last_t_us: int  # latest event time before the jump
    new_t_us: int  # first event time after the jump


@dataclass
class WindowerStats:
    """Counters since construction (never reset by a time jump)."""

    events_in: int = 0
    windows_emitted: int = 0
    empty_skipped: int = 0
    resets: int = 0
    late_dropped: int = 0  # out-of-order events whose window was already emitted
    overflow_dropped: int = 0  # oldest events dropped by the `max_buffer_events` cap
    buffered_events: int = 0


class _Buffer:
    """Buffered events `[start, end)` of an append-only segment, kept sorted by `t` on demand."""

    MIN_CAPACITY = 1 << 16  # events
    GROWTH = 3  # a new segment holds 3x the kept events

    def __init__(self) -> None:
        self._use(np.empty(0, EVENT_DTYPE), 0)
        self.in_order = True  # data[start:end] is sorted by t

    def _use(self, data: np.ndarray, end: int) -> None:
        """Make `data` (a new segment holding `end` events) the buffer."""
        self.data, self.start, self.end = data, 0, end
        self.raw = _bytes(data)  # its bytes (writable), kept: a byte view costs ~1 us

    def __len__(self) -> int:
        return self.end - self.start

    def view(self) -> np.ndarray:
        """The buffered events (a view; sorted by t after `sort`)."""
        return self.data[self.start : self.end]

    def append(self, events: np.ndarray, in_order: bool, limit: int) -> None:
        """Copy `events` (EVENT_DTYPE) behind the buffered ones; when the segment is full, a new one
        of GROWTH x the kept events (at most `limit`, at least what must fit)."""
        n = len(events)
        size = EVENT_DTYPE.itemsize
        self.free(n, limit)
        # byte copies: numpy's field-by-field copy of a structured array is ~30x slower than memcpy
        self.raw[self.end * size : (self.end + n) * size] = _bytes(events)
        self.commit(n, in_order)

    def free(self, n: int, limit: int) -> np.ndarray:
        """The free space behind the buffered events (a writable view of at least `n` events),
        moving the kept ones to a new segment (as `append`) where fewer than `n` are free."""
        if self.end + n > len(self.data):
            size = EVENT_DTYPE.itemsize
            kept = self.raw[self.start * size : self.end * size]
            need = len(self) + n
            fresh = np.empty(max(min(self.GROWTH * need, limit), need, self.MIN_CAPACITY), EVENT_DTYPE)
            _bytes(fresh)[: kept.size] = kept
            self._use(fresh, len(self))
        return self.data[self.end :]

    def commit(self, n: int, in_order: bool) -> None:
        """Buffer the `n` events written at the start of the free space (`in_order`: sorted, and
        not before the buffered ones)."""
        self.end += n
        self.in_order = self.in_order and in_order

    def sort(self) -> np.ndarray:
        """Sort the buffered events by t (stable), into a new segment: emitted views stay as they were."""
        if not self.in_order:
            kept = self.view()
            fresh = np.empty(len(self.data), EVENT_DTYPE)
            fresh[: len(kept)] = kept[np.argsort(kept["t"], kind="stable")]
            self._use(fresh, len(kept))
            self.in_order = True
        return self.view()

    def drop_before(self, index: int) -> None:
        """Forget the first `index` buffered events."""
        self.start += min(max(index, 0), len(self))


@dataclass
class _Grid:
    """Per-epoch state: origin of the hop grid and the next window to emit."""

    origin_us: int
    next_index: int
    last_t_us: int
    buffer: _Buffer = field(default_factory=_Buffer)


class EventWindower:
    """Cut a stream of event chunks into windows of `window_us` every `hop_us` (microseconds).

    - `hop_us` defaults to `window_us`; smaller values overlap windows, larger ones skip time.
    - `emit_empty`: emit windows with no current events (else skip and count them).
    - `require_previous`: emit only windows whose previous window lies wholly after the first
      event (the spatial branch then always sees a full `V_p`); else start at window 0.
    - Time going back by more than `backward_tolerance_us` (a bag loop) resets the grid;
      smaller steps back are merged in order (or counted late if their window is gone).
    - Time going forward by more than `max_gap_us` resets the grid too (no run of empty
      windows across a long pause, a driver restart or an evt3 wrap mistaken on a loop).
    - At most `max_buffer_events` events are buffered; the oldest beyond that are dropped.
    """

    def __init__(
        self,
        window_us: int = 100_000,
        hop_us: int | None = None,
        *,
        emit_empty: bool = True,
        require_previous: bool = True,
        backward_tolerance_us: int = 1_000,
        max_gap_us: int = 5_000_000,
        max_buffer_events: int = 20_000_000,
        max_resets_kept: int = 16,
    ) -> None:
        hop = window_us if hop_us is None else hop_us
        for name, value, low in (
            ("window_us", window_us, 1),
            ("hop_us", hop, 1),
            ("backward_tolerance_us", backward_tolerance_us, 0),
            ("max_buffer_events", max_buffer_events, 1),
        ):
            if int(value) != value or value < low:
                raise WindowConfigError(f"{name} must be an integer >= {low}, got {value!r}")
        if max_gap_us < window_us + hop:
            raise WindowConfigError(
                f"max_gap_us must be >= window_us + hop_us = {window_us + hop}, got {max_gap_us}"
            )
        self.window_us = int(window_us)
        self.hop_us = int(hop)
        self.emit_empty = emit_empty
        self.require_previous = require_previous
        self.backward_tolerance_us = int(backward_tolerance_us)
        self.max_gap_us = int(max_gap_us)
        self.max_buffer_events = int(max_buffer_events)
        self.stats = WindowerStats()
        self.resets: deque[Reset] = deque(maxlen=max_resets_kept)
        self.epoch = 0
        self._grid: _Grid | None = None
        self._scan_kernel = SCAN_KERNELS.select("auto")  # None: the numpy scan

    # ------------------------------------------------------------------ public
    @property
    def first_index(self) -> int:
        """Index of the first window emitted after a reset."""
        if not self.require_previous:
            return 0
        return -(-self.window_us // self.hop_us)  # ceil(window / hop)

    def window_bounds(self, index: int) -> tuple[int, int]:
        """`(t_start_us, t_end_us)` of window `index` in the current epoch."""
        if self._grid is None:
            raise WindowInputError("no events seen since the last reset: the window grid has no origin")
        start = self._grid.origin_us + index * self.hop_us
        return start, start + self.window_us

    def push(self, events: np.ndarray) -> list[Window]:
        """Add a chunk of events (`EVENT_DTYPE`, any length); return the windows it completed."""
        if not isinstance(events, np.ndarray) or events.dtype.names is None or "t" not in events.dtype.names:
            got = getattr(events, "dtype", type(events).__name__)
            raise WindowInputError(f"events must be a structured array with EVENT_DTYPE, got {got}")
        if events.ndim != 1:
            raise WindowInputError(f"events must be 1-D, got shape {events.shape}")
        if len(events) == 0:
            return []
        if events.dtype != EVENT_DTYPE:
            events = events.astype(EVENT_DTYPE)
        self.stats.events_in += len(events)
        out: list[Window] = []
        while len(events):
            t = events["t"]
            if self._grid is None:
                self._grid = _Grid(origin_us=int(t[0]), next_index=self.first_index, last_t_us=int(t[0]))
            grid = self._grid
            scan, keep_from = self._scan(t, grid)
            if scan.cut > 0:
                self._append(events[: scan.cut], scan, keep_from)
                out.extend(self._emit_ready())
            if scan.jump is None:
                break
            self._reset(scan.jump, grid.last_t_us, int(t[scan.cut]))
            events = events[scan.cut :]
        return out

    def reserve(self, n: int) -> np.ndarray | None:
        """Free buffer space for the next chunk: a writable EVENT_DTYPE view of at least `n` events
        that a decoder may write the chunk into, then `push_reserved`; None before the first event
        of an epoch (no buffer yet: `push` then). Valid until the next call that changes the
        windower."""
        grid = self._grid
        return None if grid is None else grid.buffer.free(n, 2 * self.max_buffer_events)

    def push_reserved(self, n: int) -> list[Window]:
        """`push` of the `n` events written at the start of the last `reserve` view: they are
        buffered where they lie when the chunk has no time jump and no late event (the usual
        chunk: no copy), else copied out and pushed."""
        grid = self._grid
        if n == 0:
            return []
        assert grid is not None, "push_reserved without a reserve"
        buf = grid.buffer
        events = buf.data[buf.end : buf.end + n]
        scan, keep_from = self._scan(events["t"], grid)
        if scan.jump is not None or scan.late:
            return self.push(events.copy())
        self.stats.events_in += n
        self._append(events, scan, keep_from, written=True)
        return self._emit_ready()

    def flush(self) -> list[Window]:
        """End of stream: return the open window (marked `partial`) if it holds events, then reset.

        The live node never calls this; an offline tool may, to keep the tail of a recording.
        """
        out: list[Window] = []
        grid = self._grid
        if grid is not None:
            start, _ = self.window_bounds(grid.next_index)
            if grid.last_t_us >= start:
                win = self._cut(grid.next_index, partial=True)
                if not win.empty:
                    self.stats.windows_emitted += 1
                    out.append(win)
        self._grid = None
        self.stats.buffered_events = 0
        return out

    def reset(self) -> None:
        """Forget buffered events and the grid (a new origin is taken from the next event)."""
        self._grid = None
        self.stats.buffered_events = 0

    # ----------------------------------------------------------------- private
    def _reset(self, reason: str, last_t: int, new_t: int) -> None:
        self.epoch += 1
        self.stats.resets += 1
        self.resets.append(Reset(epoch=self.epoch, reason=reason, last_t_us=last_t, new_t_us=new_t))
        self._grid = None
        self.stats.buffered_events = 0

    def _scan(self, t: np.ndarray, grid: _Grid) -> tuple[Scan, int]:
        """The scan of a chunk's times `t` against `grid`, and the oldest time kept (us)."""
        keep_from = self.window_bounds(grid.next_index)[0] - self.window_us
        tol, gap = self.backward_tolerance_us, self.max_gap_us
        return scan_packet(t, grid.last_t_us, tol, gap, keep_from, self._scan_kernel), keep_from

    def _append(self, events: np.ndarray, scan: Scan, keep_from: int, *, written: bool = False) -> None:
        """Buffer `events` (the packet before its cut, `scan` of it); those before `keep_from` (us)
        are late: counted and dropped. `written`: they already lie in the buffer's free space
        (`push_reserved`, no late ones)."""
        grid = self._grid
        assert grid is not None
        if scan.late:
            self.stats.late_dropped += scan.late
            if scan.late == len(events):
                return
            events = events[events["t"] >= keep_from]
        buf = grid.buffer
        if written:
            buf.commit(len(events), scan.in_order)
        else:
            buf.append(events, scan.in_order, limit=2 * self.max_buffer_events)
        excess = len(buf) - self.max_buffer_events
        if excess > 0:  # the cap: drop the oldest by time
            self.stats.overflow_dropped += excess
            buf.sort()
            buf.drop_before(excess)
        grid.last_t_us = scan.t_max  # the late events are before the latest: it stays
        self.stats.buffered_events = len(buf)

    def _cut(self, index: int, *, partial: bool = False) -> Window:
        assert self._grid is not None
        buf = self._grid.buffer.sort()
        start, end = self.window_bounds(index)
        i0, i1, i2 = (_first_at_or_after(buf["t"], v) for v in (start - self.window_us, start, end))
        return Window(
            index=index,
            epoch=self.epoch,
            t_start_us=start,
            t_end_us=end,
            events_prev=buf[i0:i1],  # views: a queued window keeps its segment alive
            events_curr=buf[i1:i2],
            partial=partial,
        )

    def _emit_ready(self) -> list[Window]:
        grid = self._grid
        assert grid is not None
        out: list[Window] = []
        first = grid.next_index
        while grid.last_t_us >= self.window_bounds(grid.next_index)[1]:
            win = self._cut(grid.next_index)
            grid.next_index += 1
            if win.empty and not self.emit_empty:
                self.stats.empty_skipped += 1
            else:
                self.stats.windows_emitted += 1
                out.append(win)
        if grid.next_index != first:
            self._trim()
        return out

    def _trim(self) -> None:
        """Drop events older than the previous window of the next window to emit."""
        grid = self._grid
        assert grid is not None
        keep_from = self.window_bounds(grid.next_index)[0] - self.window_us
        grid.buffer.drop_before(_first_at_or_after(grid.buffer.sort()["t"], keep_from))
        self.stats.buffered_events = len(grid.buffer)


def _bytes(events: np.ndarray) -> np.ndarray:
    """The bytes of a structured event array (contiguous: a copy where `events` is not; writable
    where `events` is). `frombuffer`: `.view(np.uint8)` of a structured array costs ~2x more."""
    return np.frombuffer(np.ascontiguousarray(events), np.uint8)


def _first_at_or_after(t: np.ndarray, value: int) -> int:
    """`np.searchsorted(t, value, side="left")` for sorted `t` without copying it: `t` is a strided
    field of the structured buffer, which numpy's searchsorted would first copy whole (~1 M events)."""
    return bisect.bisect_left(t, value)
