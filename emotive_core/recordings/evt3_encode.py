"""The evt3 encoder: `EVENT_DTYPE` events to EVT 3.0 words that `decode_evt3` gives back exactly.

Used to write evt3 packets and RAW files from any event source (bag conversion, benchmarks,
tests). Word types: `evt3_format`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from emotive_core.events import EVENT_DTYPE
from emotive_core.recordings.evt3_format import (
    ADDR_X,
    ADDR_Y,
    MAX_COORD,
    TIME_HIGH,
    TIME_LOW,
    VECT_8,
    VECT_12,
    VECT_BASE_X,
    Evt3FormatError,
)

__all__ = ["Evt3EncoderState", "encode_evt3"]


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
