"""The numba evt3 decoder: one compiled call per buffer, the default path of `decode_evt3`.

One call sizes the outputs (a vectorised count of the ADDR_X, vector and trigger words: at
most 1, 12 and 0 events each), allocates them (or takes the caller's buffer where it holds
them: the windower's free space, written in place) and runs the evt3 state machine (word
semantics: `evt3_format`; the same results as the numpy decoder `evt3_numpy`, field for
field). Once the time is valid, an inner loop takes the word types of most of a stream
(ADDR_X, ADDR_Y, TIME_LOW) without a data-dependent branch (a random mix of them mispredicts
about every other word): each word writes a candidate event at the next free slot, only an
ADDR_X inside the sensor advances it, and the row and low time are updated through masks.
The other types (vectors, TIME_HIGH, triggers, unknown words) leave the inner loop for one
step of the outer one. The state goes in and out as scalars, so a call costs a few
microseconds of Python. Where far fewer events came out than the bound (vectors with few bits,
events outside the sensor), they are copied out of the oversized buffer.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from emotive_core.events import EVENT_DTYPE
from emotive_core.numba_kernels import KernelInt, LazyKernels, jit, readonly
from emotive_core.recordings.evt3_format import (
    ADDR_X,
    ADDR_Y,
    EXT_TRIGGER,
    POPCOUNT_U8,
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

__all__ = ["KERNELS", "decode_numba"]

#: Per word type: bit 0 ADDR_X (emits), bit 1 ADDR_Y (sets the row), bit 2 TIME_LOW (sets the
#: low time), bit 3 a type the inner loop leaves to the outer one (vectors, TIME_HIGH, triggers,
#: unknown types). Types 7, 14, 15 (CONTINUED_4, OTHERS, CONTINUED_12) carry nothing here: 0.
_FLAGS = np.zeros(16, np.uint8)
_FLAGS[ADDR_X], _FLAGS[ADDR_Y], _FLAGS[TIME_LOW] = 1, 2, 4
for _c in range(16):
    if _c in (VECT_BASE_X, VECT_12, VECT_8, TIME_HIGH, EXT_TRIGGER) or (UNKNOWN_BITS >> _c) & 1:
        _FLAGS[_c] = 8
#: `out` when the caller gives none (too small: the kernel allocates).
_NO_OUT = np.empty(0, EVENT_DTYPE)
#: Words a block of the sizing pass counts in 32-bit lanes (no overflow).
_BLOCK = 1 << 30


def _decode_py(
    words: np.ndarray,
    width: int,
    height: int,
    valid: bool,
    high: KernelInt,
    low: KernelInt,
    y: KernelInt,
    base: KernelInt,
    pol: KernelInt,
    popcount: np.ndarray,
    flags: np.ndarray,
    out: np.ndarray,
) -> tuple[Any, ...]:
    """Decode words [N] uint16 from the state (valid, high, low, y, base, pol) (as `Evt3State`).

    popcount: [4096] uint8 set bits of a 12-bit payload; flags: [16]
    uint8 `_FLAGS` (an argument, so that the compiler cannot turn its masks back into branches);
    out: EVENT_DTYPE [M], where the events are written (then the returned events are its head)
    when M exceeds the sizing bound, else a new array is.
    Returns (events EVENT_DTYPE [k], triggers TRIGGER_DTYPE [m], valid, high, low, y, base, pol,
    out_of_range, unknown_words, before_valid_time, wraps, first valid time in us or -1).
    """
    n = words.size
    # output sizes, bounded: a vector word may emit 12 events (its set bits would cost a table
    # look-up a word, which vectorises worse than these comparisons in 32-bit lanes)
    n_x: KernelInt = 0  # ADDR_X words
    n_vec: KernelInt = 0
    n_tr: KernelInt = 0
    for start in range(0, n, _BLOCK):
        bx = np.uint32(0)
        bv = np.uint32(0)
        bt = np.uint32(0)
        for j in range(start, min(n, start + _BLOCK)):
            c: KernelInt = np.uint32(words[j]) >> np.uint32(12)
            bx += np.uint32(c == np.uint32(ADDR_X))
            bv += np.uint32((c == np.uint32(VECT_12)) | (c == np.uint32(VECT_8)))
            bt += np.uint32(c == np.uint32(EXT_TRIGGER))
        n_x += np.int64(bx)
        n_vec += np.int64(bv)
        n_tr += np.int64(bt)
    n_ev = n_x + 12 * n_vec
    in_out = out.shape[0] > n_ev  # + 1: the slot the branch-free writes land on
    events = out if in_out else np.empty(n_ev + 1, dtype=EVENT_DTYPE)
    triggers = np.empty(n_tr, dtype=TRIGGER_DTYPE)
    nt = 0
    unknown = 0
    before: KernelInt = 0
    before_x = 0  # ADDR_X words before the valid time
    wraps = 0
    first: KernelInt = np.int64(-1)
    # unsigned word and event indices: no negative-index wrap-around code in the loops
    un = np.uint64(n)
    one = np.uint64(1)
    i = np.uint64(0)
    k = np.uint64(0)
    k_vec = np.uint64(0)  # events from vector words
    oor: KernelInt = 0  # from vector words; those of ADDR_X words follow from n_x at the end
    seen_high = False
    t: KernelInt = (high << 12) | low  # the time of the next event; its low 12 bits are the last TIME_LOW
    while i < un:
        if valid:
            hi = high << 12
            t = hi | (t & 0xFFF)
            while i < un:  # ADDR_X, ADDR_Y, TIME_LOW (and words without effect), without a branch
                w = np.int64(words[i])
                f = np.int64(flags[w >> 12])
                if f & 8:
                    break
                i += one
                v = w & 0xFFF
                x = v & 0x7FF
                e = events[k]  # a candidate event; only an ADDR_X inside the sensor keeps it
                e.x = x
                e.y = y
                e.t = t
                e.p = v >> 11
                k += np.uint64(f & np.int64((x < width) & (y < height)))  # f & 1: ADDR_X
                y ^= (x ^ y) & -((f >> 1) & 1)  # ADDR_Y
                t ^= ((hi | v) ^ t) & -((f >> 2) & 1)  # TIME_LOW
            if i >= un:
                break
        w = np.int64(words[i])
        i += one
        c = w >> 12
        v = w & 0xFFF
        if c == TIME_HIGH:
            last = high & 0xFFF
            if v < last and last - v > WRAP_TOLERANCE:
                high += 1 << 12
                wraps += 1
            high = (high & ~0xFFF) | v
            seen_high = True
        elif not valid:
            # upstream findValidTime: only time words count until a TIME_HIGH then a TIME_LOW
            if c == TIME_LOW:
                t = (high << 12) | v
                if seen_high:
                    valid = True
                    first = t
            elif c == ADDR_X:
                before += 1
                before_x += 1
            elif c == VECT_12:
                before += np.int64(popcount[v])
            elif c == VECT_8:
                before += np.int64(popcount[v & 0xFF])
            elif (UNKNOWN_BITS >> c) & 1:
                unknown += 1
        elif c == VECT_12 or c == VECT_8:
            nbits = 12 if c == VECT_12 else 8
            bits = v & ((1 << nbits) - 1)
            if y < height:
                while bits:
                    xb = base + np.int64(popcount[(bits & -bits) - 1])  # base + lowest set bit
                    bits &= bits - 1
                    e = events[k]
                    e.x = xb
                    e.y = y
                    e.t = t
                    e.p = pol
                    ok = xb < width
                    k += np.uint64(ok)
                    k_vec += np.uint64(ok)
                    oor += np.int64(not ok)
            else:
                oor += np.int64(popcount[bits])
            base = (base + nbits) & 0xFFFF
        elif c == VECT_BASE_X:
            base = v & 0x7FF
            pol = v >> 11
        elif c == EXT_TRIGGER:
            triggers[nt].t = t
            triggers[nt].edge = v & 1
            triggers[nt].id = (v >> 8) & 0xF
            nt += 1
        else:
            unknown += 1
    low = t & 0xFFF
    m = np.int64(k)
    oor += n_x - before_x - (m - np.int64(k_vec))
    # dropped events: a view of the head, copied where it would pin much spare memory
    head = events[:m].copy() if 2 * m < n_ev and not in_out else events[:m]
    return head, triggers[:nt], valid, high, low, y, base, pol, oor, unknown, before, wraps, first


def _build() -> Callable[..., tuple[Any, ...]]:
    """Compile (or load) the one signature used: read-only uint16 words, int64 state, a writable
    event array."""
    kernel = jit(_decode_py)
    probe = readonly(np.array([TIME_HIGH << 12, TIME_LOW << 12, ADDR_X << 12], dtype=np.uint16))
    decode_numba(probe, Evt3State(), 1, 1, kernel)
    return kernel


#: The compiled decoder (`KERNELS.compile_s`: seconds the first use took).
KERNELS: LazyKernels[Callable[..., tuple[Any, ...]]] = LazyKernels("the evt3 decoder", _build)


def decode_numba(
    words: np.ndarray,
    st: Evt3State,
    width: int,
    height: int,
    kernel: Callable[..., tuple[Any, ...]],
    out: np.ndarray | None = None,
) -> Evt3DecodeResult:
    """Decode C-contiguous words [N] uint16 from state `st` (not modified) with the compiled
    `kernel`; `width` and `height` are Python ints (one compiled signature). `out`: a writable
    C-contiguous EVENT_DTYPE array the events are written to (the result's events are then its
    head) where it holds the decoder's bound (every ADDR_X word and 12 per vector word, + 1)."""
    if words.flags.writeable:
        words = readonly(words)  # one compiled signature whatever the payload
    events, triggers, valid, high, low, y, base, pol, oor, unknown, before, wraps, first = kernel(
        words,
        width,
        height,
        bool(st.has_valid_time),
        int(st.high),
        int(st.low),
        int(st.y),
        int(st.base_x),
        int(st.polarity),
        POPCOUNT_U8,
        _FLAGS,
        _NO_OUT if out is None else out,
    )
    state = Evt3State(valid, high, low, y, base, pol, first if first >= 0 else st.first_time_us)
    return Evt3DecodeResult(events, triggers, oor, unknown, before, wraps, state)
