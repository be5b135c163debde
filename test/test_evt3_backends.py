"""The numba evt3 decoder against the numpy one on large random word streams (every word type,
events inside and outside the sensor, wraps, triggers) and on node-shaped 1 ms packets, field
for field with the state carried; the split into one-concern modules keeps the public names."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from emotive_core.events import EVENT_DTYPE
from emotive_core.recordings.evt3_words import (
    ADDR_X,
    ADDR_Y,
    CONTINUED_4,
    CONTINUED_12,
    EXT_TRIGGER,
    OTHERS,
    TIME_HIGH,
    TIME_LOW,
    VECT_8,
    VECT_12,
    VECT_BASE_X,
    Evt3State,
    decode_evt3,
    encode_evt3,
)

needs_numba = pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba is not installed")


def random_valid_words(rng: np.random.Generator, n: int, width: int, height: int) -> np.ndarray:
    """A stream of `n` words of every type with sensor-like payloads: rows and columns mostly inside
    (`width`, `height`) and some outside, TIME_LOW / TIME_HIGH moving forward (with 24-bit wraps and
    jitter), vector bursts, triggers, continued / other words and a few undefined types."""
    kinds = np.array([ADDR_Y, ADDR_X, ADDR_X, TIME_LOW, VECT_BASE_X, VECT_12, VECT_8, TIME_HIGH, EXT_TRIGGER,
                      CONTINUED_4, CONTINUED_12, OTHERS, 1, 9, 13])
    prob = np.array([18, 30, 10, 12, 5, 6, 3, 3, 0.5, 1, 1, 1, 0.3, 0.3, 0.3])
    c = rng.choice(kinds, size=n, p=prob / prob.sum())
    pay = rng.integers(0, 1 << 12, n)
    y = np.where(rng.random(n) < 0.9, rng.integers(0, height, n), rng.integers(0, 2048, n))
    x = np.where(rng.random(n) < 0.9, rng.integers(0, width, n), rng.integers(0, 2048, n))
    pol = rng.integers(0, 2, n) << 11
    pay = np.where(c == ADDR_Y, y, pay)
    pay = np.where((c == ADDR_X) | (c == VECT_BASE_X), x | pol, pay)
    pay = np.where(c == TIME_LOW, np.cumsum(rng.integers(0, 40, n)) & 0xFFF, pay)
    th = np.flatnonzero(c == TIME_HIGH)
    steps = rng.choice([1, 1, 2, 0, -3], size=th.size)  # forward, repeated, jitter back
    pay[th] = np.cumsum(steps) * 97 & 0xFFF  # wraps past 4095 (a 24-bit wrap of the time)
    words = (c.astype(np.uint16) << 12) | pay.astype(np.uint16)
    return np.concatenate([np.array([TIME_HIGH << 12, TIME_LOW << 12], np.uint16), words])


def decode_packets(words: np.ndarray, cuts: np.ndarray, width: int, height: int, backend: str):
    state, out = Evt3State(), []
    for part in np.split(words, cuts):
        res = decode_evt3(part.view(np.uint8), state, width=width, height=height, backend=backend)
        state = res.state
        out.append(res)
    return out


@needs_numba
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_backends_agree_on_large_random_streams(seed: int) -> None:
    rng = np.random.default_rng(seed)
    width, height = [(640, 480), (1280, 720), (33, 7)][seed]
    words = random_valid_words(rng, 400_000, width, height)
    cuts = np.sort(rng.integers(0, words.size, 150))  # packets of any size, empty ones too
    nb = decode_packets(words, cuts, width, height, "numba")
    ref = decode_packets(words, cuts, width, height, "numpy")
    for a, b in zip(nb, ref, strict=True):
        assert a.events.dtype == EVENT_DTYPE and np.array_equal(a.events, b.events)
        assert np.array_equal(a.triggers, b.triggers)
        assert (a.out_of_range, a.unknown_words, a.before_valid_time, a.wraps) == (
            b.out_of_range, b.unknown_words, b.before_valid_time, b.wraps)
        assert a.state == b.state
    # the whole stream in one call (400 k words), the same results
    one, ref_one = (decode_packets(words, np.array([], int), width, height, b)[0] for b in ("numba", "numpy"))
    assert np.array_equal(one.events, ref_one.events) and one.state == ref_one.state
    assert one.out_of_range == ref_one.out_of_range and np.array_equal(one.triggers, ref_one.triggers)
    # the streams exercise what they claim to
    total = {k: sum(getattr(r, k) for r in nb) for k in ("out_of_range", "unknown_words", "wraps")}
    assert all(v > 0 for v in total.values()), total
    assert sum(r.events.size for r in nb) > 100_000 and sum(r.triggers.size for r in nb) > 100


@needs_numba
def test_node_shaped_packets_give_back_the_encoded_events() -> None:
    # 5 M ev/s in 1 ms packets at 640x480 (the node's budget case): random pixels, sorted times
    rng = np.random.default_rng(5)
    state_enc, packets, sent = None, [], []
    for k in range(20):
        ev = np.zeros(5000, EVENT_DTYPE)
        ev["x"], ev["y"] = rng.integers(0, 640, 5000), rng.integers(0, 480, 5000)
        ev["p"] = rng.integers(0, 2, 5000)
        ev["t"] = np.sort(rng.integers(0, 1000, 5000)) + 4_000_000 + 1000 * k
        buf, state_enc = encode_evt3(ev, state_enc)
        packets.append(buf)
        sent.append(ev)
    for backend in ("numba", "numpy"):
        state, got = None, []
        for buf in packets:
            res = decode_evt3(buf, state, width=640, height=480, backend=backend)
            state = res.state
            got.append(res.events)
        assert np.array_equal(np.concatenate(got), np.concatenate(sent)), backend


@needs_numba
def test_dropped_events_are_not_a_view_of_a_much_larger_buffer() -> None:
    # vector words size the buffer for 12 events each; two bits set keep a copy, not the buffer
    w = [TIME_HIGH << 12, TIME_LOW << 12, ADDR_Y << 12 | 3, VECT_BASE_X << 12]
    w += [VECT_12 << 12 | 0b1000_0001] * 1000
    res = decode_evt3(np.array(w, np.uint16).view(np.uint8), width=20_000, height=10, backend="numba")
    assert res.events.size == 2000 and res.events["x"][:4].tolist() == [0, 7, 12, 19]
    held = res.events.nbytes if res.events.base is None else memoryview(res.events.base).nbytes
    assert held < 2 * res.events.nbytes  # 12 x 1000 slots were reserved
