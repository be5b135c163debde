"""Prophesee EVT 3.0 (`evt3`) word decoder and encoder, numba + vectorised numpy.

The one evt3 decoder of the project: Prophesee RAW files (`emotive_core.recordings`) and ROS
`EventPacket`s (`msg_adapters.events`) both decode through it. No ROS and no message logic here.

The stream is 16-bit little-endian words, type in bits 15..12. Decoding follows
ros-event-camera/event_camera_codecs
(`evt3_decoder.h`): nothing is emitted until a TIME_HIGH followed by a TIME_LOW has been
seen; TIME_LOW and TIME_HIGH update the time of the events that follow them; the event
time is `(time_high << 12) | time_low` microseconds, plus `2^24` us for each wrap of the
24-bit counter (a wrap is a TIME_HIGH that drops by more than `WRAP_TOLERANCE`); the
ADDR_Y system-type bit 11 (master / slave camera) is ignored. Events outside the sensor,
words of unknown type and events before the first valid time are counted, not emitted.
The decoder state (`Evt3State`) carries across packets.

Two independent implementations give identical results: a numba-compiled one-pass state
machine (the default when numba imports; compiled on first use, cached on disk) and a
vectorised numpy one (the fallback; `EMOTIVE_NO_NUMBA=1` or `backend="numpy"` forces it).
"""

from __future__ import annotations

import logging
import os
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE

__all__ = [
    "ADDR_X",
    "ADDR_Y",
    "CONTINUED_4",
    "CONTINUED_12",
    "EXT_TRIGGER",
    "OTHERS",
    "TIME_HIGH",
    "TIME_LOW",
    "TRIGGER_DTYPE",
    "VECT_8",
    "VECT_12",
    "VECT_BASE_X",
    "WRAP_TOLERANCE",
    "Evt3BackendError",
    "Evt3DecodeResult",
    "Evt3EncoderState",
    "Evt3FormatError",
    "Evt3State",
    "decode_evt3",
    "encode_evt3",
    "evt3_backend",
]

_log = logging.getLogger(__name__)
Backend = Literal["auto", "numba", "numpy"]

ADDR_Y, ADDR_X, VECT_BASE_X, VECT_12, VECT_8 = 0, 2, 3, 4, 5
TIME_LOW, CONTINUED_4, TIME_HIGH, EXT_TRIGGER, OTHERS, CONTINUED_12 = 6, 7, 8, 10, 14, 15
#: Bit k set: word type k is not defined by EVT 3.0 (1, 9, 11, 12, 13); such words are counted.
_UNKNOWN_BITS = sum(1 << k for k in (1, 9, 11, 12, 13))
#: A TIME_HIGH that goes back by at most this many steps is jitter, not a wrap (upstream value).
WRAP_TOLERANCE = 10
#: Largest coordinate evt3 can carry (11 bits).
MAX_COORD = 2047
#: External trigger records: time (us), edge (0 falling / 1 rising), channel id.
TRIGGER_DTYPE = np.dtype([("t", "<i8"), ("edge", "u1"), ("id", "u1")])
_POPCOUNT = np.array([bin(i).count("1") for i in range(1 << 12)], dtype=np.int64)
_POPCOUNT_U8 = _POPCOUNT.astype(np.uint8)


def _emits_table() -> np.ndarray:
    """[65536] uint8: how many events each 16-bit word can emit (ADDR_X 1, VECT_12 / VECT_8 set bits)."""
    w = np.arange(1 << 16)
    code = w >> 12
    out = np.where(code == ADDR_X, 1, 0)
    out = np.where(code == VECT_12, _POPCOUNT[w & 0xFFF], out)
    out = np.where(code == VECT_8, _POPCOUNT[w & 0xFF], out)
    return out.astype(np.uint8)


_EMITS = _emits_table()


class Evt3FormatError(EmotiveError):
    """An evt3 buffer that cannot be decoded (odd byte count, wrong dtype) or events evt3 cannot encode."""


class Evt3BackendError(EmotiveError):
    """An unknown decoder backend name, or `backend="numba"` where numba cannot be used."""


@dataclass
class Evt3State:
    """Decoder state carried from one packet to the next.

    `high` is the full high time `t >> 12` including the wrap count (so `high >> 12` wraps);
    `low` the last TIME_LOW (12 bits); `y` the last ADDR_Y; `base_x`/`polarity` the vector state.
    `first_time_us` is the sensor time at which the time first became valid (None before).
    """

    has_valid_time: bool = False
    high: int = 0
    low: int = 0
    y: int = 0
    base_x: int = 0
    polarity: int = 0
    first_time_us: int | None = None

    @property
    def time_us(self) -> int:
        """Current decoder time in microseconds."""
        return (self.high << 12) | self.low


@dataclass
class Evt3DecodeResult:
    """What one buffer decoded to: events [N] `EVENT_DTYPE`, triggers [M] `TRIGGER_DTYPE`, counts."""

    events: np.ndarray
    triggers: np.ndarray
    out_of_range: int = 0
    unknown_words: int = 0
    before_valid_time: int = 0
    wraps: int = 0
    state: Evt3State = field(default_factory=Evt3State)


def _as_words(buf: object) -> np.ndarray:
    """uint16 little-endian view [N] of a byte buffer (numpy uint8/uint16, bytes, array('B'), list)."""
    if isinstance(buf, np.ndarray):
        if buf.dtype == np.uint16 and buf.ndim == 1:
            return buf.astype("<u2", copy=False)
        if buf.dtype != np.uint8 or buf.ndim != 1:
            raise Evt3FormatError(f"evt3 buffer: expected 1-D uint8 bytes, got {buf.dtype} shape {buf.shape}")
        raw = buf
    elif isinstance(buf, list):
        raw = np.asarray(buf)
        if raw.size and (raw.dtype.kind not in "iu" or raw.min() < 0 or raw.max() > 255):
            raise Evt3FormatError("evt3 buffer: a list payload must hold integers 0..255")
        raw = raw.astype(np.uint8)
    else:
        try:
            raw = np.frombuffer(buf, dtype=np.uint8)  # type: ignore[call-overload]
        except TypeError:
            raise Evt3FormatError(f"evt3 buffer: unsupported payload type {type(buf).__name__}") from None
    if raw.size % 2:
        raise Evt3FormatError(f"evt3 buffer: {raw.size} bytes is not a whole number of 16-bit words")
    return np.ascontiguousarray(raw).view("<u2")


def _ffill(pos: np.ndarray, vals: np.ndarray, initial: int, n: int) -> np.ndarray:
    """Forward fill over all `n` words: word i gets `vals[k]` of the last marker `pos[k] <= i`,
    or `initial` before the first marker. `pos` sorted [K], `vals` [K]; one np.repeat."""
    ext = np.empty(vals.size + 1, dtype=vals.dtype)
    ext[0] = initial
    ext[1:] = vals
    bounds = np.empty(pos.size + 2, dtype=np.intp)
    bounds[0] = 0
    bounds[1:-1] = pos
    bounds[-1] = n
    return np.repeat(ext, np.diff(bounds))


def _high_words(words: np.ndarray, pos_th: np.ndarray, high0: int) -> tuple[np.ndarray, int]:
    """Full high time (`t >> 12`, wraps included) set by each TIME_HIGH word, and the wrap count.

    A TIME_HIGH below the previous one by more than WRAP_TOLERANCE is a 24-bit wrap.
    """
    th = (words[pos_th] & 0xFFF).astype(np.int64)
    if not th.size:
        return th, 0
    prev = np.empty_like(th)
    prev[0] = high0 & 0xFFF
    prev[1:] = th[:-1]
    wrap = (th < prev) & (prev - th > WRAP_TOLERANCE)
    return (((high0 >> 12) + np.cumsum(wrap)) << 12) | th, int(np.count_nonzero(wrap))


def _time_at(
    pos_th: np.ndarray,
    th_full: np.ndarray,
    pos_tl: np.ndarray,
    tl: np.ndarray,
    high0: int,
    low0: int,
    n: int,
    at: np.ndarray,
) -> np.ndarray:
    """Event time (us) at word indices `at`: last TIME_HIGH (full) << 12 | last TIME_LOW."""
    if at.size > n // 16:  # many queries: fill over the words, then gather
        high = _ffill(pos_th, th_full, high0, n)[at]
        low = _ffill(pos_tl, tl, low0, n)[at]
    else:  # few queries (triggers, sparse packets): binary search
        high = np.concatenate(([high0], th_full))[np.searchsorted(pos_th, at, side="right")]
        low = np.concatenate(([low0], tl))[np.searchsorted(pos_tl, at, side="right")].astype(np.int64)
    return (high << 12) | low


def decode_evt3(
    buf: object,
    state: Evt3State | None = None,
    *,
    width: int,
    height: int,
    backend: Backend = "auto",
) -> Evt3DecodeResult:
    """Decode one evt3 buffer; returns events (x < width, y < height, t in us) and the new state.

    `state` is not modified; pass `result.state` to the next call. `backend`: "auto" (numba
    when it imports and `EMOTIVE_NO_NUMBA` is unset, else numpy), "numba" or "numpy"; both
    give identical results. Raises Evt3FormatError for an odd byte count or a payload that is
    not bytes, Evt3BackendError for an unknown backend or "numba" without numba.
    """
    if width <= 0 or height <= 0:
        raise Evt3FormatError(f"evt3: sensor size must be positive, got width={width} height={height}")
    if backend not in ("auto", "numba", "numpy"):
        raise Evt3BackendError(f"evt3: backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
    st = replace(state) if state is not None else Evt3State()
    words = _as_words(buf)
    kernels = None
    if backend != "numpy" and (backend == "numba" or not _numba_disabled()):
        kernels = _numba_kernels()
        if kernels is None and backend == "numba":
            raise Evt3BackendError(f"evt3: backend='numba' requested but numba is unusable ({_NUMBA_ERROR})")
    if kernels is not None:
        return _decode_numba(words, st, width, height, kernels)
    return _decode_numpy(words, st, width, height)


def _decode_numpy(words: np.ndarray, st: Evt3State, width: int, height: int) -> Evt3DecodeResult:
    """Vectorised numpy decoder of words [N] uint16; updates and returns `st` (a copy) in the result."""
    n = words.size
    code = (words >> 12).astype(np.uint8)
    unknown = int(np.count_nonzero((np.uint16(_UNKNOWN_BITS) >> code) & 1))
    skip = 0
    before_valid = 0
    became_valid = False
    if not st.has_valid_time:
        # Upstream findValidTime: only time words count until a TIME_HIGH then a TIME_LOW.
        th_pos = np.flatnonzero(code == TIME_HIGH)
        tl_pos = np.flatnonzero(code == TIME_LOW)
        tl_pos = tl_pos[tl_pos > th_pos[0]] if th_pos.size else tl_pos[:0]
        skip = int(tl_pos[0]) + 1 if tl_pos.size else n
        pre = code[:skip]
        pre_pay = (words[:skip] & 0xFFF).astype(np.int64)
        vec = (pre == VECT_12) | (pre == VECT_8)
        before_valid = int(np.count_nonzero(pre == ADDR_X))
        before_valid += int(_POPCOUNT[np.where(pre == VECT_8, pre_pay & 0xFF, pre_pay)[vec]].sum())
        code = code.copy()
        pre = code[:skip]
        pre[(pre != TIME_HIGH) & (pre != TIME_LOW)] = OTHERS
        became_valid = bool(tl_pos.size)
        st.has_valid_time = became_valid

    high0, low0 = st.high, st.low
    pos_th = np.flatnonzero(code == TIME_HIGH)
    th_full, wraps = _high_words(words, pos_th, high0)
    pos_tl = np.flatnonzero(code == TIME_LOW)
    tl = words[pos_tl] & 0xFFF
    pos_y = np.flatnonzero(code == ADDR_Y)
    yv = words[pos_y] & 0x7FF
    has_vec = bool(np.count_nonzero((code - np.uint8(VECT_BASE_X)) <= VECT_8 - VECT_BASE_X))
    if has_vec:
        pos_e = np.flatnonzero((code == ADDR_X) | (code == VECT_12) | (code == VECT_8))
    else:
        pos_e = np.flatnonzero(code == ADDR_X)
    t_e = _time_at(pos_th, th_full, pos_tl, tl, high0, low0, n, pos_e)
    if pos_e.size > n // 16:
        y_e = _ffill(pos_y, yv, st.y, n)[pos_e]
    else:
        y_e = np.concatenate(([st.y], yv)).astype(np.uint16)[np.searchsorted(pos_y, pos_e, side="right")]
    pay_e = words[pos_e]
    x_e = pay_e & 0x7FF
    p_e = ((pay_e >> 11) & 1).astype(np.int8)
    if has_vec:
        x, y, t, p = _expand_vectors(code, words, pos_e, x_e, y_e, t_e, p_e, st)
    else:
        x, y, t, p = x_e, y_e, t_e, p_e

    inside = (x < width) & (y < height)
    n_in = int(np.count_nonzero(inside))
    out_of_range = x.size - n_in
    if out_of_range:
        x, y, t, p = x[inside], y[inside], t[inside], p[inside]
    events = np.empty(n_in, dtype=EVENT_DTYPE)
    events["x"] = x
    events["y"] = y
    events["t"] = t
    events["p"] = p

    pos_tr = np.flatnonzero(code == EXT_TRIGGER)
    triggers = np.empty(pos_tr.size, dtype=TRIGGER_DTYPE)
    if pos_tr.size:
        triggers["t"] = _time_at(pos_th, th_full, pos_tl, tl, high0, low0, n, pos_tr)
        pay_tr = words[pos_tr]
        triggers["edge"] = pay_tr & 1
        triggers["id"] = (pay_tr >> 8) & 0xF
    if became_valid:
        # sensor time at the TIME_LOW that made the time valid (upstream findFirstSensorTime)
        st.first_time_us = int(_time_at(pos_th, th_full, pos_tl, tl, high0, low0, n, np.array([skip - 1]))[0])
    if pos_th.size:
        st.high = int(th_full[-1])
    if pos_tl.size:
        st.low = int(tl[-1])
    if pos_y.size:
        st.y = int(yv[-1])
    return Evt3DecodeResult(
        events=events,
        triggers=triggers,
        out_of_range=int(out_of_range),
        unknown_words=unknown,
        before_valid_time=before_valid,
        wraps=wraps,
        state=st,
    )


def _expand_vectors(
    code: np.ndarray,
    words: np.ndarray,
    pos_e: np.ndarray,
    x_e: np.ndarray,
    y_e: np.ndarray,
    t_e: np.ndarray,
    p_e: np.ndarray,
    st: Evt3State,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Expand VECT_12 / VECT_8 words (and track VECT_BASE_X) among the emitting words `pos_e`.

    Base x of a vector word = the last VECT_BASE_X x + 12 / 8 per vector word since it;
    bit i emits x = base + i with the base word's polarity. Updates `st.base_x`, `st.polarity`.
    """
    c_e = code[pos_e]
    is_vec_e = c_e != ADDR_X
    is_b = code == VECT_BASE_X
    pos_b = np.flatnonzero(is_b)
    pay_b = words[pos_b]
    # merged sequence of base and emitting words: running increments and the last base
    sel = np.flatnonzero(is_b | (code == VECT_12) | (code == VECT_8))
    c_s = code[sel]
    inc = np.where(c_s == VECT_12, 12, np.where(c_s == VECT_8, 8, 0))
    c_inc = np.cumsum(inc) - inc  # increments strictly before each word
    is_b_s = c_s == VECT_BASE_X
    k_b = np.cumsum(is_b_s)  # bases up to each word
    base_ext = np.concatenate(([st.base_x], pay_b & 0x7FF)).astype(np.int64)
    pol_ext = np.concatenate(([st.polarity], (pay_b >> 11) & 1)).astype(np.int8)
    cinc_ext = np.concatenate(([0], c_inc[is_b_s]))
    v_s = ~is_b_s
    v_base = (base_ext[k_b[v_s]] + c_inc[v_s] - cinc_ext[k_b[v_s]]) & 0xFFFF
    v_pol = pol_ext[k_b[v_s]]
    if sel.size:
        st.base_x = int((base_ext[k_b[-1]] + c_inc[-1] + inc[-1] - cinc_ext[k_b[-1]]) & 0xFFFF)
        st.polarity = int(pol_ext[k_b[-1]])
    v_pay = words[sel[v_s]].astype(np.int64)
    v_mask = np.where(c_s[v_s] == VECT_8, v_pay & 0xFF, v_pay & 0xFFF)
    counts = np.ones(pos_e.size, dtype=np.int64)
    v_cnt = _POPCOUNT[v_mask]
    counts[is_vec_e] = v_cnt
    starts = np.cumsum(counts) - counts
    total = int(counts.sum())
    x = np.empty(total, dtype=np.int64)
    single = ~is_vec_e
    x[starts[single]] = x_e[single]
    bits = np.unpackbits(v_mask.astype("<u2").view(np.uint8).reshape(-1, 2), axis=1, bitorder="little")
    vi, bit = np.nonzero(bits[:, :12])  # row-major: word order, then increasing bit
    rank = np.arange(vi.size) - (np.cumsum(v_cnt) - v_cnt)[vi]
    x[starts[is_vec_e][vi] + rank] = v_base[vi] + bit
    word_ev = np.repeat(np.arange(pos_e.size), counts)
    p = p_e[word_ev]
    p[starts[is_vec_e][vi] + rank] = v_pol[vi]
    return x, y_e[word_ev], t_e[word_ev], p


# ------------------------------------------------------------------ numba backend
# Plain Python kernels, compiled by `_numba_kernels` on first use (numba is imported lazily so
# importing this module stays cheap). Word semantics are those of the numpy path above.
def _evt3_bound_py(words: np.ndarray, emits: np.ndarray) -> tuple[int, int]:
    """Upper bound on the events of words [N] uint16 and their number of trigger words.

    `emits` [65536] uint8: events a word can emit (1 for ADDR_X, the set bits of a vector word).
    Branch-free, so it costs ~1 ns a word.
    """
    n_ev = 0
    n_tr = 0
    for i in range(words.size):
        w = words[i]
        n_ev += np.int64(emits[w])
        n_tr += np.int64((w >> 12) == EXT_TRIGGER)
    return n_ev, n_tr


def _evt3_kernel_py(
    words: np.ndarray,
    width: int,
    height: int,
    state: np.ndarray,
    popcount: np.ndarray,
    events: np.ndarray,
    triggers: np.ndarray,
    counts: np.ndarray,
) -> None:
    """One pass of the evt3 state machine over words [N] uint16.

    `state` int64 [6] in/out: has_valid_time, high (t >> 12, wraps included), low, y, base_x,
    polarity. Writes events into `events` (EVENT_DTYPE, sized by `_evt3_bound_py`) and
    triggers into `triggers`; `counts` int64 [7] out: events, triggers, out_of_range,
    unknown_words, before_valid_time, wraps, first valid time in us (-1: not this packet).
    """
    valid = state[0] != 0
    high = state[1]
    low = state[2]
    y = state[3]
    base = state[4]
    pol = state[5]
    seen_high = False
    k = 0
    nt = 0
    oor = 0
    unknown = 0
    before = 0
    wraps = 0
    first = np.int64(-1)
    for i in range(words.size):
        w = np.int64(words[i])
        c = w >> 12
        v = w & 0xFFF
        if valid:
            if c == ADDR_X:
                x = v & 0x7FF
                if x < width and y < height:
                    events[k].x = x
                    events[k].y = y
                    events[k].t = (high << 12) | low
                    events[k].p = v >> 11
                    k += 1
                else:
                    oor += 1
            elif c == ADDR_Y:
                y = v & 0x7FF
            elif c == TIME_LOW:
                low = v
            elif c == VECT_12 or c == VECT_8:
                nbits = 12 if c == VECT_12 else 8
                if y < height:
                    t = (high << 12) | low
                    for b in range(nbits):
                        if (v >> b) & 1:
                            x = base + b
                            if x < width:
                                events[k].x = x
                                events[k].y = y
                                events[k].t = t
                                events[k].p = pol
                                k += 1
                            else:
                                oor += 1
                else:
                    oor += np.int64(popcount[v & ((1 << nbits) - 1)])
                base = (base + nbits) & 0xFFFF
            elif c == VECT_BASE_X:
                base = v & 0x7FF
                pol = v >> 11
            elif c == TIME_HIGH:
                last = high & 0xFFF
                if v < last and last - v > WRAP_TOLERANCE:
                    high += 1 << 12
                    wraps += 1
                high = (high & ~0xFFF) | v
            elif c == EXT_TRIGGER:
                triggers[nt].t = (high << 12) | low
                triggers[nt].edge = v & 1
                triggers[nt].id = (v >> 8) & 0xF
                nt += 1
            elif (_UNKNOWN_BITS >> c) & 1:
                unknown += 1
        else:
            # upstream findValidTime: only time words count until a TIME_HIGH then a TIME_LOW
            if c == TIME_HIGH:
                last = high & 0xFFF
                if v < last and last - v > WRAP_TOLERANCE:
                    high += 1 << 12
                    wraps += 1
                high = (high & ~0xFFF) | v
                seen_high = True
            elif c == TIME_LOW:
                low = v
                if seen_high:
                    valid = True
                    first = (high << 12) | low
            elif c == ADDR_X:
                before += 1
            elif c == VECT_12:
                before += np.int64(popcount[v])
            elif c == VECT_8:
                before += np.int64(popcount[v & 0xFF])
            elif (_UNKNOWN_BITS >> c) & 1:
                unknown += 1
    state[0] = 1 if valid else 0
    state[1] = high
    state[2] = low
    state[3] = y
    state[4] = base
    state[5] = pol
    counts[0] = k
    counts[1] = nt
    counts[2] = oor
    counts[3] = unknown
    counts[4] = before
    counts[5] = wraps
    counts[6] = first


_Kernels = tuple[Callable[..., tuple[int, int]], Callable[..., None]]
_NUMBA_LOCK = threading.Lock()
_NUMBA_KERNELS: _Kernels | None = None
_NUMBA_ERROR: str | None = None  # why numba is unusable (None: not tried yet, or fine)
#: Seconds the first use took to compile (or load from the on-disk cache) the kernels.
NUMBA_COMPILE_S: float | None = None


def _numba_disabled() -> bool:
    """`EMOTIVE_NO_NUMBA` set to anything but "" or "0" forces the numpy backend."""
    return os.environ.get("EMOTIVE_NO_NUMBA", "") not in ("", "0")


def _jit(fn: Callable[..., object]) -> Callable[..., object]:
    """`njit(cache=True, nogil=True)`; without an on-disk cache where no cache dir is writable."""
    from numba import njit

    try:
        return njit(cache=True, nogil=True)(fn)
    except RuntimeError as err:  # numba: "cannot cache function ...: no locator available"
        _log.warning("evt3: numba cannot cache (%s); set NUMBA_CACHE_DIR to a writable dir", err)
        return njit(cache=False, nogil=True)(fn)


def _numba_kernels() -> _Kernels | None:
    """The compiled (bound, kernel) pair, built once per process; None where numba is unusable."""
    global _NUMBA_KERNELS, _NUMBA_ERROR, NUMBA_COMPILE_S
    if _NUMBA_KERNELS is not None or _NUMBA_ERROR is not None:
        return _NUMBA_KERNELS
    with _NUMBA_LOCK:
        if _NUMBA_KERNELS is not None or _NUMBA_ERROR is not None:
            return _NUMBA_KERNELS
        t0 = time.perf_counter()
        try:
            bound, kernel = _jit(_evt3_bound_py), _jit(_evt3_kernel_py)
            # compile (or load) the one signature used: read-only uint16 words, int64 sizes
            probe = np.array([TIME_HIGH << 12, TIME_LOW << 12, ADDR_X << 12], dtype=np.uint16)
            st = Evt3State()
            _decode_numba(probe, st, 1, 1, (bound, kernel))  # type: ignore[arg-type]
        except ImportError as err:
            _NUMBA_ERROR = f"numba does not import: {err}"
            return None
        except Exception as err:  # noqa: BLE001 - a broken numba install must not break decoding
            _NUMBA_ERROR = f"numba failed to compile the evt3 kernel: {type(err).__name__}: {err}"
            warnings.warn(f"evt3: {_NUMBA_ERROR}; using the numpy decoder", RuntimeWarning, stacklevel=3)
            return None
        NUMBA_COMPILE_S = time.perf_counter() - t0
        _NUMBA_KERNELS = (bound, kernel)  # type: ignore[assignment]
        return _NUMBA_KERNELS


def evt3_backend() -> Literal["numba", "numpy"]:
    """The backend `decode_evt3(backend="auto")` uses now (compiles the numba kernels if needed)."""
    if _numba_disabled():
        return "numpy"
    return "numba" if _numba_kernels() is not None else "numpy"


def _decode_numba(
    words: np.ndarray, st: Evt3State, width: int, height: int, kernels: _Kernels
) -> Evt3DecodeResult:
    """Numba decoder of words [N] uint16: a counting pass sizes the outputs, one pass fills them."""
    bound, kernel = kernels
    w = np.ascontiguousarray(words, dtype=np.uint16).view()
    w.flags.writeable = False  # one compiled signature whatever the payload's writeability
    n_ev, n_tr = bound(w, _EMITS)
    events = np.empty(n_ev, dtype=EVENT_DTYPE)
    triggers = np.empty(n_tr, dtype=TRIGGER_DTYPE)
    s = np.array([st.has_valid_time, st.high, st.low, st.y, st.base_x, st.polarity], dtype=np.int64)
    counts = np.zeros(7, dtype=np.int64)
    kernel(w, np.int64(width), np.int64(height), s, _POPCOUNT_U8, events, triggers, counts)
    k, nt, oor, unknown, before, wraps, first = (int(c) for c in counts)
    if k < n_ev:  # dropped events: a view of the head, copied where it would pin much spare memory
        events = events[:k].copy() if 2 * k < n_ev else events[:k]
    st.has_valid_time, st.high, st.low, st.y, st.base_x, st.polarity = (
        bool(s[0]),
        int(s[1]),
        int(s[2]),
        int(s[3]),
        int(s[4]),
        int(s[5]),
    )
    if first >= 0:
        st.first_time_us = first
    return Evt3DecodeResult(
        events=events,
        triggers=triggers[:nt],
        out_of_range=oor,
        unknown_words=unknown,
        before_valid_time=before,
        wraps=wraps,
        state=st,
    )


@dataclass
class Evt3EncoderState:
    """Encoder state carried from one packet to the next (mirrors what the decoder knows)."""

    time_valid: bool = False
    high: int = 0  # full t >> 12 last sent
    t: int = -1  # last time sent (us)
    y: int = -1  # last ADDR_Y sent


def encode_evt3(
    events: np.ndarray, state: Evt3EncoderState | None = None
) -> tuple[np.ndarray, Evt3EncoderState]:
    """Encode `EVENT_DTYPE` events [N] (t non-decreasing, us >= 0; x, y <= 2047) to evt3 bytes.

    Emits TIME_HIGH / TIME_LOW when the time changes (with intermediate TIME_HIGH words so
    that every 24-bit wrap is detectable), ADDR_Y when the row changes, and VECT_BASE_X +
    VECT_12 (or VECT_8) for runs of >= 2 consecutive events with equal t, y, p and
    increasing x inside one 12-pixel block, ADDR_X otherwise. Returns (uint8 bytes, new state);
    `decode_evt3` gives back exactly `events`. `state` is not modified.
    """
    st = replace(state) if state is not None else Evt3EncoderState()
    if events.dtype != EVENT_DTYPE or events.ndim != 1:
        raise Evt3FormatError(
            f"encode_evt3: expected a 1-D EVENT_DTYPE array, got {events.dtype} {events.shape}"
        )
    n = events.size
    if n == 0:
        return np.empty(0, dtype=np.uint8), st
    x = events["x"].astype(np.int64)
    y = events["y"].astype(np.int64)
    t = events["t"]
    p = events["p"].astype(np.int64)
    for name, arr in (("x", x), ("y", y)):
        if int(arr.max()) > MAX_COORD:
            bad = int(np.count_nonzero(arr > MAX_COORD))
            raise Evt3FormatError(
                f"encode_evt3: {bad} events have {name} > {MAX_COORD} (evt3 has 11-bit coordinates)"
            )
    if int(t.min()) < 0:
        raise Evt3FormatError(f"encode_evt3: {int(np.count_nonzero(t < 0))} events have t < 0 us")
    if (n > 1 and (t[1:] < t[:-1]).any()) or int(t[0]) < st.t:
        raise Evt3FormatError("encode_evt3: event times must be non-decreasing (also across packets)")
    if ((p != 0) & (p != 1)).any():
        raise Evt3FormatError("encode_evt3: polarity must be 0 or 1")

    # groups: consecutive events sharing t, y, p and the 12-pixel block, x strictly increasing
    blk = x // 12
    new = np.ones(n, dtype=bool)
    new[1:] = (
        (t[1:] != t[:-1]) | (y[1:] != y[:-1]) | (p[1:] != p[:-1]) | (blk[1:] != blk[:-1]) | (x[1:] <= x[:-1])
    )
    g_first = np.flatnonzero(new)
    g_size = np.diff(np.append(g_first, n))
    g_t, g_y, g_p = t[g_first], y[g_first], p[g_first]
    is_vec = g_size >= 2
    # x is strictly increasing inside a group, so the sum of the bits is their OR
    mask = np.add.reduceat(np.left_shift(1, x - blk * 12), g_first)
    g_high = g_t >> 12
    prev_t = np.concatenate(([st.t], g_t[:-1]))
    prev_high = np.concatenate(([st.high], g_high[:-1]))
    prev_y = np.concatenate(([st.y], g_y[:-1]))
    t_changed = g_t != prev_t
    if not st.time_valid:
        t_changed[0] = True
    h_changed = t_changed & (g_high != prev_high)
    if not st.time_valid:
        h_changed[0] = True
    # intermediate TIME_HIGH words so consecutive full highs differ by <= 2048 (wrap detectable)
    gap = np.where(h_changed, g_high - prev_high, 0)
    n_fill = np.where(gap > 2048, (gap - 1) // 2048, 0)
    y_changed = g_y != prev_y
    n_pay = np.where(is_vec, 2, 1)
    n_words = n_fill + h_changed + t_changed + y_changed + n_pay
    off = np.cumsum(n_words) - n_words
    out = np.empty(int(n_words.sum()), dtype="<u2")
    pos = off.copy()
    if n_fill.any():
        fg = np.repeat(np.arange(g_first.size), n_fill)
        k = np.arange(fg.size) - np.repeat(np.cumsum(n_fill) - n_fill, n_fill) + 1
        out[pos[fg] + k - 1] = (TIME_HIGH << 12) | ((prev_high[fg] + 2048 * k) & 0xFFF)
        pos += n_fill
    out[pos[h_changed]] = (TIME_HIGH << 12) | (g_high[h_changed] & 0xFFF)
    pos += h_changed
    out[pos[t_changed]] = (TIME_LOW << 12) | (g_t[t_changed] & 0xFFF)
    pos += t_changed
    out[pos[y_changed]] = (ADDR_Y << 12) | g_y[y_changed]
    pos += y_changed
    single = ~is_vec
    out[pos[single]] = (ADDR_X << 12) | (g_p[single] << 11) | x[g_first[single]]
    vb = pos[is_vec]
    out[vb] = (VECT_BASE_X << 12) | (g_p[is_vec] << 11) | (blk[g_first[is_vec]] * 12)
    m = mask[is_vec]
    out[vb + 1] = np.where(m < 256, (VECT_8 << 12) | m, (VECT_12 << 12) | m)
    st.time_valid = True
    st.t = int(g_t[-1])
    st.high = int(g_high[-1])
    st.y = int(g_y[-1])
    return out.view(np.uint8), st
