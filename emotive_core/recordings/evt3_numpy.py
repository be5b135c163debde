"""The vectorised numpy evt3 decoder: the fallback of the numba one, and its independent reference.

Word semantics: `evt3_format`. Each word type is found with one comparison over the buffer;
event times, rows and the vector state are forward-filled from the words that set them
(`np.repeat` or a binary search, whichever is cheaper for the number of queries).
"""

from __future__ import annotations

import numpy as np

from emotive_core.events import EVENT_DTYPE
from emotive_core.recordings.evt3_format import (
    ADDR_X,
    ADDR_Y,
    EXT_TRIGGER,
    OTHERS,
    POPCOUNT,
    TIME_HIGH,
    TIME_LOW,
    TRIGGER_DTYPE,
    UNKNOWN_BITS,
    VECT_8,
    VECT_12,
    VECT_BASE_X,
    WRAP_TOLERANCE,
    Evt3DecodeResult,
    Evt3State,
)

__all__ = ["decode_numpy"]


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


def decode_numpy(words: np.ndarray, st: Evt3State, width: int, height: int) -> Evt3DecodeResult:
    """Vectorised numpy decoder of words [N] uint16; updates and returns `st` (a copy) in the result."""
    n = words.size
    code = (words >> 12).astype(np.uint8)
    unknown = int(np.count_nonzero((np.uint16(UNKNOWN_BITS) >> code) & 1))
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
        before_valid += int(POPCOUNT[np.where(pre == VECT_8, pre_pay & 0xFF, pre_pay)[vec]].sum())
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
    v_cnt = POPCOUNT[v_mask]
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
