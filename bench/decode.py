"""Decode throughput (events/s) of the evt3 (numba and numpy backends) and mono decoders, one thread.

Events: random, time-sorted, 480x640, 2 M events/s of sensor time (so most events get their
own ADDR_Y and TIME_LOW word: ~2.4 evt3 words per event, a worst case for evt3; real
sensors emit vector words and fewer time words). Encoded with this project's encoders.
Rows: the whole stream in one call, and (`pkt`) in driver-sized packets of 3000 events with
the decoder state carried. `node`: the node's budget case (5 M events/s in 1 ms packets, as
bench/node.py sends them: uniform pixels, times sorted within each ms), 100 packets = one 100 ms
window decoded packet by packet through `decode_evt3` (Python overhead per packet included),
also as milliseconds of one thread's CPU per window. Baseline: a naive per-word Python decoder
on a 50k-word slice, measured in the same run; ratio = decoder / baseline. Median and best of
several runs after a warm-up call; the numba compile (cold, into an empty cache dir) and the
load from the on-disk cache are timed separately in fresh subprocesses.
Run: OMP_NUM_THREADS=1 .venv/bin/python bench/decode.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import struct  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

from emotive_core.events import EVENT_DTYPE  # noqa: E402
from emotive_core.recordings.evt3_words import decode_evt3, encode_evt3, evt3_backend  # noqa: E402
from msg_adapters.mono import decode_mono, encode_mono  # noqa: E402

WIDTH, HEIGHT = 640, 480
PACKET_EVENTS = 3000
REPEATS = 5
NODE_RATE = 5_000_000  # events / s
NODE_PACKET_US = 1000
NODE_WINDOW_PACKETS = 100


def naive_evt3(buf: bytes, width: int, height: int) -> int:
    """Per-word Python loop (upstream semantics, no vector words needed here); returns #events."""
    high = low = y = 0
    valid = seen_high = False
    n = 0
    for word in struct.unpack(f"<{len(buf) // 2}H", buf):
        c, v = word >> 12, word & 0xFFF
        if c == 8:
            last = high & 0xFFF
            if v < last and last - v > 10:
                high += 1 << 12
            high = (high & ~0xFFF) | v
            seen_high = True
        elif c == 6:
            low = v
            valid = valid or seen_high
        elif valid and c == 0:
            y = v & 0x7FF
        elif valid and c == 2 and (v & 0x7FF) < width and y < height:
            _t = (high << 12) | low
            n += 1
    return n


def naive_mono(buf: bytes, time_base: int, width: int, height: int) -> int:
    n = 0
    for (w,) in struct.iter_unpack("<Q", buf):
        x, yy = w >> 32 & 0xFFFF, w >> 48 & 0x7FFF
        _t = (time_base + (w & 0xFFFFFFFF)) // 1000
        if x < width and yy < height:
            n += 1
    return n


def timings(fn: Callable[[], object], repeats: int) -> tuple[float, float, float]:
    """(median wall, best wall, median CPU) seconds of `repeats` calls after one warm-up call.

    CPU time (`time.process_time`, this process, one thread) is the one-core cost even when
    other processes share the cores; wall time is what a caller waits.
    """
    fn()  # warm-up (and, for numba, the compile or cache load)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.min(wall)), float(np.median(cpu))


def random_events(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = np.empty(n, dtype=EVENT_DTYPE)
    e["t"] = np.sort(rng.integers(0, n // 2, n))  # 2 M events / s
    e["x"], e["y"], e["p"] = rng.integers(0, WIDTH, n), rng.integers(0, HEIGHT, n), rng.integers(0, 2, n)
    return e


def encode_packets(ev: np.ndarray) -> list[np.ndarray]:
    """evt3 byte packets of PACKET_EVENTS events each, encoder state carried."""
    out, state = [], None
    for i in range(0, ev.size, PACKET_EVENTS):
        buf, state = encode_evt3(ev[i : i + PACKET_EVENTS], state)
        out.append(buf)
    return out


def node_packets(seed: int = 0) -> list[np.ndarray]:
    """One 100 ms window of the node's input: 1 ms evt3 packets at NODE_RATE, encoder state carried."""
    rng = np.random.default_rng(seed)
    n = NODE_RATE * NODE_PACKET_US // 1_000_000
    out, state = [], None
    for k in range(NODE_WINDOW_PACKETS):
        e = np.empty(n, dtype=EVENT_DTYPE)
        e["x"], e["y"], e["p"] = rng.integers(0, WIDTH, n), rng.integers(0, HEIGHT, n), rng.integers(0, 2, n)
        e["t"] = 1_000_000 + k * NODE_PACKET_US + np.sort(rng.integers(0, NODE_PACKET_US, n))
        buf, state = encode_evt3(e, state)
        out.append(buf)
    return out


def decode_packets(packets: list[np.ndarray], backend: str) -> int:
    state, n = None, 0
    for buf in packets:
        res = decode_evt3(buf, state, width=WIDTH, height=HEIGHT, backend=backend)  # type: ignore[arg-type]
        state = res.state
        n += res.events.size
    return n


def first_call_seconds(cache_dir: str) -> tuple[float, float]:
    """(numba import, first `evt3_backend()` call) seconds in a fresh process using `cache_dir`."""
    code = (
        "import time; t0 = time.perf_counter(); import numba; t1 = time.perf_counter()\n"
        "from emotive_core.recordings.evt3_words import evt3_backend; t2 = time.perf_counter()\n"
        "assert evt3_backend() == 'numba'; print(t1 - t0, time.perf_counter() - t2)"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    env.pop("EMOTIVE_NO_NUMBA", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True)
    imp, first = (float(v) for v in out.stdout.split())
    return imp, first


def main() -> None:
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    print("threads: 1 (numba kernels are serial; OMP/NUMBA_NUM_THREADS=1; torch.set_num_threads(1))")
    backend = evt3_backend()
    print(f"evt3 auto backend: {backend}")
    if backend == "numba":
        with tempfile.TemporaryDirectory() as d:
            imp, cold = first_call_seconds(d)
            _, warm = first_call_seconds(d)
        print(
            f"numba: import {imp:.2f} s; first decode call: cold compile {cold:.2f} s, "
            f"from the on-disk cache {warm:.2f} s (excluded from the table)"
        )
    rows = []
    for n in (1_000_000, 5_000_000):
        ev = random_events(n)
        buf, _ = encode_evt3(ev)
        words_per_event = buf.size / 2 / n
        layout = f"{words_per_event:.2f} w/ev"
        sl = buf[: 2 * 50_000].tobytes()
        n_sl = naive_evt3(sl, WIDTH, HEIGHT)
        ref_med, _, _ = timings(lambda s=sl: naive_evt3(s, WIDTH, HEIGHT), 3)
        ref_rate = n_sl / ref_med
        backends = ["numba", "numpy"] if backend == "numba" else ["numpy"]
        for b in backends:
            res = decode_evt3(buf, width=WIDTH, height=HEIGHT, backend=b)  # type: ignore[arg-type]
            assert np.array_equal(res.events, ev), b
            med, best, cpu = timings(
                lambda buf=buf, b=b: decode_evt3(buf, width=WIDTH, height=HEIGHT, backend=b), REPEATS
            )
            rows.append((f"evt3 {b}", n, layout, n / med, n / best, n / cpu, ref_rate))
        packets = encode_packets(ev[:1_000_000])
        for b in backends:
            assert decode_packets(packets, b) == min(n, 1_000_000)
            med, best, cpu = timings(lambda p=packets, b=b: decode_packets(p, b), REPEATS)
            m = min(n, 1_000_000)
            rows.append((f"evt3 {b} pkt", m, f"{PACKET_EVENTS} ev/pkt", m / med, m / best, m / cpu, ref_rate))
        mono, tb = encode_mono(ev)
        med, best, cpu = timings(
            lambda b=mono, tb=tb: decode_mono(b, tb, width=WIDTH, height=HEIGHT), REPEATS
        )
        sl = mono[: 8 * 50_000].tobytes()
        ref_med, _, _ = timings(lambda s=sl, tb=tb: naive_mono(s, tb, WIDTH, HEIGHT), 3)
        rows.append(("mono numpy", n, "8 B/ev", n / med, n / best, n / cpu, 50_000 / ref_med))
    packets = node_packets()
    n_node = NODE_RATE * NODE_PACKET_US // 1_000_000 * NODE_WINDOW_PACKETS
    node_ms = {}
    for b in backends:
        assert decode_packets(packets, b) == n_node
        med, best, cpu = timings(lambda p=packets, b=b: decode_packets(p, b), REPEATS)
        node_ms[b] = 1e3 * cpu
        rate = n_node / med, n_node / best, n_node / cpu
        rows.append((f"evt3 {b} node", n_node, "1 ms pkt", *rate, ref_rate))
    print(
        f"{'decoder':<16} {'events':>9} {'layout':>13} {'median ev/s':>12} {'best ev/s':>11}"
        f" {'cpu ev/s':>10} {'naive ev/s':>11} {'ratio':>6}"
    )
    for name, n, layout, med_rate, best_rate, cpu_rate, slow in rows:
        print(
            f"{name:<16} {n:>9} {layout:>13} {med_rate / 1e6:>10.1f} M {best_rate / 1e6:>9.1f} M"
            f" {cpu_rate / 1e6:>8.1f} M {slow / 1e6:>9.2f} M {med_rate / slow:>5.0f}x"
        )
    print("median / best: wall clock; cpu: events per CPU second of this (single-threaded) process")
    print(
        "node: one 100 ms window at 5 M ev/s in 1 ms packets costs "
        + ", ".join(f"{b} {ms:.2f} ms" for b, ms in node_ms.items())
        + " of CPU (median; per-packet Python overhead included)"
    )
    print("ratio: median wall rate / naive per-word Python wall rate (same run, 50k-word slice)")
    print(f"load average (1 min): {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (timings scale with it)")


if __name__ == "__main__":
    main()
