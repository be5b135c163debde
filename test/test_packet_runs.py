"""Runs of packets decoded and windowed in one pass (the node's decode thread, issue 14): against
the per-packet path as the reference, event for event, window for window, counter for counter;
where one pass might differ (no valid time yet, a wrap, an odd payload, another encoding or
size), the run is refused and nothing changes; a bad packet in a run costs only itself."""

from __future__ import annotations

from dataclasses import asdict
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from emotive_core.events import EVENT_DTYPE
from emotive_core.recordings.evt3_words import decode_evt3, encode_evt3
from emotive_stream.live import LiveStream
from emotive_stream.pipeline import Pipeline, PipelineConfig
from emotive_stream.predictors import MeanDisplacementPredictor
from emotive_stream.windows import EventWindower
from msg_adapters.events import PacketDecoder

H, W = 48, 64
T0_NS = 1_700_000_000 * 10**9


def _events(rng: np.random.Generator, t0: int, t1: int, n: int, runs: bool) -> np.ndarray:
    """Sorted events in [t0, t1) us; `runs`: rows of neighbouring pixels at one time (vector words)."""
    ev = np.zeros(n, EVENT_DTYPE)
    ev["t"] = np.sort(rng.integers(t0, t1, n))
    ev["y"] = rng.integers(0, H, n)
    ev["p"] = rng.integers(0, 2, n)
    ev["x"] = rng.integers(0, W, n)
    if runs:  # groups of 4 events share t, y, p at x, x+1, ... inside one 12-pixel block
        g = np.arange(n) // 4
        for f in ("t", "y", "p"):
            ev[f] = ev[f][g * 4]
        ev["x"] = (rng.integers(0, W // 12, n)[g * 4] * 12 + np.arange(n) % 4).astype(np.uint16)
    return ev


def _packets(seed: int, n_packets: int = 60, *, t_first: int = 5_000, runs: bool = True) -> list[Any]:
    """Duck-typed evt3 EventPackets of 1 ms each (as `event_packet_cdr` reads them)."""
    rng = np.random.default_rng(seed)
    state = None
    out = []
    for k in range(n_packets):
        t0 = t_first + 1000 * k
        ev = _events(rng, t0, t0 + 1000, int(rng.integers(0, 400)), runs)
        data, state = encode_evt3(ev, state)
        out.append(_packet(k, t0, np.asarray(data, np.uint8)))
    return out


def _packet(
    seq: int, t_us: int, data: np.ndarray, encoding: str = "evt3", size: tuple[int, int] = (H, W)
) -> Any:
    stamp_ns = T0_NS + t_us * 1000
    stamp = SimpleNamespace(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    header = SimpleNamespace(stamp=stamp, frame_id="cam")
    return SimpleNamespace(
        header=header, height=size[0], width=size[1], seq=seq, time_base=0, encoding=encoding,
        is_bigendian=False, events=data,
    )  # fmt: skip


def _runs(n: int, seed: int) -> list[slice]:
    rng = np.random.default_rng(seed)
    cuts, i = [], 0
    while i < n:
        k = int(rng.integers(1, 9))
        cuts.append(slice(i, min(n, i + k)))
        i += k
    return cuts


def test_decode_run_equals_decoding_each_packet_in_turn() -> None:
    msgs = _packets(0)
    ref = PacketDecoder()
    want = np.concatenate([ref.decode(m) for m in msgs])
    for in_place in (False, True):
        dec = PacketDecoder()
        got, runs = [], 0
        for s in _runs(len(msgs), 1):
            space = np.empty(200_000, EVENT_DTYPE) if in_place else None
            ev = dec.decode_run(msgs[s], None if space is None else (lambda n, b=space: b))
            if ev is None:
                got += [dec.decode(m) for m in msgs[s]]
                continue
            runs += 1
            assert (ev.ctypes.data == space.ctypes.data) if space is not None and len(ev) else True
            got.append(ev.copy())
        assert runs > 10
        np.testing.assert_array_equal(np.concatenate(got), want)
        assert asdict(dec.stats) == asdict(ref.stats) and dec._evt3 == ref._evt3


def test_decode_into_a_given_buffer_only_where_it_holds_the_bound() -> None:
    msgs = _packets(3, 5)
    words = b"".join(bytes(m.events) for m in msgs)
    want = decode_evt3(words, width=W, height=H).events
    big = np.empty(6 * len(words) + 1, EVENT_DTYPE)  # 12 events per 2-byte word, + 1
    small = np.empty(3, EVENT_DTYPE)
    into_big = decode_evt3(words, width=W, height=H, out=big).events
    into_small = decode_evt3(words, width=W, height=H, out=small).events
    np.testing.assert_array_equal(into_big, want)
    np.testing.assert_array_equal(into_small, want)
    assert into_big.ctypes.data == big.ctypes.data and into_small.ctypes.data != small.ctypes.data


def _decoder_after(msgs: list[Any]) -> PacketDecoder:
    dec = PacketDecoder()
    for m in msgs:
        dec.decode(m)
    return dec


CASES = ["no valid time", "odd payload", "another encoding", "another size", "a wrap"]


@pytest.mark.parametrize("case", CASES)
def test_decode_run_refuses_what_one_pass_could_get_wrong(case: str) -> None:
    """None and nothing changed; the per-packet path then judges each packet."""
    msgs = _packets(4, 8)
    head = [] if case == "no valid time" else msgs[:2]
    run = list(msgs[len(head) : len(head) + 4])
    if case == "odd payload":
        run[1] = _packet(3, 7_000, np.concatenate([run[1].events, [0]]).astype(np.uint8))
    elif case == "another encoding":
        run[2] = _packet(4, 8_000, run[2].events, encoding="mono")
    elif case == "another size":
        run[2] = _packet(4, 8_000, run[2].events, size=(H, W + 1))
    elif case == "a wrap":  # the time passes 2^24 us inside the run
        rng = np.random.default_rng(5)
        state, run = None, []
        for k, t0 in enumerate(range(2**24 - 2500, 2**24 + 1500, 1000)):
            data, state = encode_evt3(_events(rng, t0, t0 + 1000, 50, False), state)
            run.append(_packet(k, t0, np.asarray(data, np.uint8)))
        head, run = run[:1], run[1:]
    dec = _decoder_after(head)
    before = (asdict(dec.stats), dec._evt3, dec._last_seq)
    assert dec.decode_run(run) is None
    assert (asdict(dec.stats), dec._evt3, dec._last_seq) == before


def _chunks(seed: int) -> list[np.ndarray]:
    """Chunks of events with the windower's every case: in order, small steps back (merged or
    late), a bag loop (back by more than the tolerance) and a gap (forward past max_gap_us)."""
    rng = np.random.default_rng(seed)
    out, t = [], 200_000
    for k in range(120):
        ev = _events(rng, t, t + 900, int(rng.integers(0, 300)), False)
        if k % 7 == 3 and len(ev) > 4:  # a third of them up to 25 ms back: merged, or late
            ev["t"][: len(ev) // 3] -= rng.integers(0, 25_000, len(ev) // 3)
        out.append(ev)
        t += 1000
        if k == 50:
            t -= 100_000  # a bag loop
        if k == 90:
            t += 600_000  # a gap
    return out


def test_push_reserved_equals_push() -> None:
    def make() -> EventWindower:
        return EventWindower(5_000, 2_500, max_gap_us=500_000, backward_tolerance_us=30_000)

    ref, got = make(), make()
    want = [w for c in _chunks(6) for w in ref.push(c)]
    have, copied, direct = [], [0], 0
    push = got.push

    def counted(events: np.ndarray) -> list[Any]:
        copied[0] += 1
        return push(events)

    got.push = counted  # type: ignore[method-assign]
    for c in _chunks(6):
        space = got.reserve(len(c))
        if space is None:
            direct += 1
            have += got.push(c)
            continue
        assert len(space) >= len(c)
        space[: len(c)] = c
        have += got.push_reserved(len(c))
    def key(ws: list[Any]) -> list[tuple[int, int, int]]:
        return [(w.epoch, w.index, w.t_start_us) for w in ws]

    assert key(have) == key(want)
    for a, b in zip(have, want, strict=True):
        np.testing.assert_array_equal(a.events_curr, b.events_curr)
        np.testing.assert_array_equal(a.events_prev, b.events_prev)
    assert got.stats == ref.stats and got.stats.late_dropped > 0 and got.stats.resets == 2
    assert got.stats.windows_emitted > 30
    assert 2 <= copied[0] - direct <= 20  # only the chunks with a jump or late events were copied


@pytest.mark.parametrize("sensor_size", [None, (H, W), (H - 8, W - 16)])
def test_feed_run_gives_the_jobs_of_feeding_each_packet(sensor_size: tuple[int, int] | None) -> None:
    """In place (no sensor size set, or one that holds the packets') and copied (a smaller one:
    events outside are dropped first)."""
    msgs = _packets(7, 80)

    def pipe() -> Pipeline:
        config = PipelineConfig(window_us=10_000, sensor_size=sensor_size)
        return Pipeline(MeanDisplacementPredictor(), config)

    ref, got = pipe(), pipe()
    want = [j for m in msgs for j in ref.feed(m)]
    have = []
    for s in _runs(len(msgs), 8):
        jobs = got.feed_run(msgs[s])
        have += [j for m in msgs[s] for j in got.feed(m)] if jobs is None else jobs
    assert len(want) >= 5 and [j.stamp_ns for j in have] == [j.stamp_ns for j in want]
    for a, b in zip(have, want, strict=True):
        np.testing.assert_array_equal(a.window.events_curr, b.window.events_curr)
        np.testing.assert_array_equal(a.window.events_prev, b.window.events_prev)
    assert got.windower.stats == ref.windower.stats
    assert asdict(got.stats_snapshot().decoder) == asdict(ref.stats_snapshot().decoder)


def test_a_bad_packet_in_a_run_costs_only_itself() -> None:
    msgs = _packets(9, 30)
    bad = _packet(12, 17_000, np.concatenate([msgs[12].events, [0]]).astype(np.uint8))  # odd byte count
    ref = Pipeline(MeanDisplacementPredictor(), PipelineConfig(window_us=10_000))
    for m in msgs[:12] + msgs[13:]:
        ref.feed(m)
    pipe = Pipeline(MeanDisplacementPredictor(), PipelineConfig(window_us=10_000))
    stream = LiveStream(pipe, 4, lambda out, stop: None, lambda: False, print, print, lambda k, t: None)
    stream.active = True
    stream.poll_subscribers = lambda: None  # type: ignore[method-assign]
    stream.worker.submit = lambda jobs, received: None  # type: ignore[method-assign]
    try:
        stream.on_packets(msgs[:10], 0.0)
        stream.on_packets(msgs[10:12] + [bad] + msgs[13:16], 0.0)
        stream.on_packets(msgs[16:], 0.0)
    finally:
        stream.worker.stop()
        stream.publisher.stop()
    assert pipe.windower.stats.events_in == ref.windower.stats.events_in > 0
    snap = pipe.stats_snapshot().decoder
    assert snap.bad_packets == 1 and snap.packets == len(msgs)
    assert snap.events == ref.stats_snapshot().decoder.events


def test_the_intake_hands_on_every_waiting_packet_at_once_and_a_bad_read_costs_only_itself() -> None:
    import threading

    from emotive_ros.event_intake import MAX_RUN, EventIntake
    from emotive_stream.live import IntakeCounters

    runs: list[list[Any]] = []
    errors: list[Exception] = []
    first, release = threading.Event(), threading.Event()

    def handle(msgs: list[Any], received: float) -> None:
        runs.append(msgs)
        first.set()
        release.wait(10)

    def read(raw: bytes) -> Any:
        if raw == b"bad":
            raise ValueError("unreadable")
        return raw.decode()

    intake = EventIntake(MAX_RUN * 4, handle, errors.append, IntakeCounters())
    try:
        intake.put(b"p0", read)
        assert first.wait(10)  # the decode thread is inside handle(["p0"]): the others wait
        for k in range(1, MAX_RUN + 3):
            intake.put(b"bad" if k == 5 else f"p{k}".encode(), read)
        release.set()
        deadline = threading.Event()
        while (intake.inbox or intake.decoding) and not deadline.wait(0.01):
            pass
    finally:
        intake.stop()
    want = [f"p{k}" for k in range(MAX_RUN + 3) if k != 5]
    assert [m for r in runs for m in r] == want
    assert [len(r) for r in runs] == [1, MAX_RUN - 1, 2]  # at most MAX_RUN taken at once
    assert len(errors) == 1 and "unreadable" in str(errors[0])
