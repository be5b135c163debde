"""Throughput of the Event Voxel and Event Kymograph at 480x640 against E-RAFT's voxel grid.

Baseline, measured in the same run: a voxel grid built the way E-RAFT's DSEC loader does it
(utils/dsec_utils.py VoxelGrid.convert: torch, 8 trilinear (x, y, t) neighbours, masked
`index_put_(..., accumulate=True)`, then its normalisation), from the same structured array.
Threads: one. torch.set_num_threads(1); the numba kernels are serial (no parallel=True); numpy's
kernels used on the fallback path (bincount, ufuncs) are single-threaded, and BLAS/OpenMP pools
are capped at 1 by the environment below. Median of --repeats runs after one warm-up; JIT
compile time (or on-disk cache load) is reported separately, cold compile with --cold-jit.
100 ms window, uniformly random events. Both wall and process-CPU time are printed (the
machine may be shared: CPU time is far less disturbed by other load), with the load average.

Issue 2 targets ("target met?", judged on CPU time, i.e. per core): voxel on integer
coordinates >= 20 M events/s; voxel + kymograph together >= 10x the baseline's throughput.

    .venv/bin/python bench/representations.py [--sizes 1000000 5000000] [--repeats 5] [--cold-jit]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from emotive_core.events import EVENT_DTYPE  # noqa: E402
from emotive_core.numba_kernels import numpy_path  # noqa: E402
from emotive_core.representations import (  # noqa: E402
    backend,
    event_kymograph,
    event_voxel,
    event_voxel_and_kymograph,
)

HEIGHT, WIDTH, BINS = 480, 640, 7
T0, T1 = 0, 100_000  # one 100 ms window, microseconds


def eraft_voxel_grid(
    events: np.ndarray, bins: int = BINS, height: int = HEIGHT, width: int = WIDTH
) -> torch.Tensor:
    """E-RAFT's VoxelGrid.convert (with its loader's float conversion), torch, CPU."""
    t = events["t"].astype(np.float64)
    t = ((t - t[0]) / (t[-1] - t[0])).astype(np.float32)
    x = torch.from_numpy(events["x"].astype(np.float32))
    y = torch.from_numpy(events["y"].astype(np.float32))
    p = torch.from_numpy(events["p"].astype(np.float32))
    t_norm = (bins - 1) * torch.from_numpy(t)
    grid = torch.zeros(bins, height, width)
    flat = grid.view(-1)
    x0, y0, t0 = x.int(), y.int(), t_norm.int()
    value = 2 * p - 1
    for xlim in (x0, x0 + 1):
        for ylim in (y0, y0 + 1):
            for tlim in (t0, t0 + 1):
                mask = (
                    (xlim < width) & (xlim >= 0) & (ylim < height) & (ylim >= 0) & (tlim >= 0) & (tlim < bins)
                )
                weights = (
                    value * (1 - (xlim - x).abs()) * (1 - (ylim - y).abs()) * (1 - (tlim - t_norm).abs())
                )
                index = height * width * tlim.long() + width * ylim.long() + xlim.long()
                flat.index_put_((index[mask],), weights[mask], accumulate=True)
    nz = torch.nonzero(grid, as_tuple=True)
    if nz[0].numel() > 0:
        mean, std = grid[nz].mean(), grid[nz].std()
        grid[nz] = (grid[nz] - mean) / std if std > 0 else grid[nz] - mean
    return grid


def random_window(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n sorted random events over the sensor and window, and rectified-like float xy [n, 2]."""
    rng = np.random.default_rng(seed)
    ev = np.empty(n, dtype=EVENT_DTYPE)
    ev["x"] = rng.integers(0, WIDTH, n)
    ev["y"] = rng.integers(0, HEIGHT, n)
    ev["t"] = np.sort(rng.integers(T0, T1, n))
    ev["p"] = rng.integers(0, 2, n)
    xy = np.stack([ev["x"] + rng.uniform(-0.5, 0.5, n), ev["y"] + rng.uniform(-0.5, 0.5, n)], axis=1)
    return ev, xy


def median_ms(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall-clock and process-CPU milliseconds of `fn` over `repeats` runs after a warm-up.

    CPU time is printed too: on a shared machine it is far less disturbed by other load.
    """
    fn()  # warm-up
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu))


VOXEL_TARGET_MEV_S = 20.0  # issue 2: voxel alone, integer coordinates, per core
FUSED_TARGET_RATIO = 10.0  # issue 2: voxel + kymograph together vs the E-RAFT baseline


def on_numpy(fn: Callable[[], object]) -> Callable[[], object]:
    def run() -> object:
        with numpy_path():
            return fn()

    return run


@dataclass
class Row:
    name: str
    fn: Callable[[], object]
    repeats: int
    target: str = ""  # "voxel": M events/s target; "fused": ratio target


def cold_compile_s() -> float:
    """Seconds to compile the kernels in a fresh process with an empty numba cache."""
    code = "from emotive_core.representations import jit; jit.KERNELS.get(); print(jit.KERNELS.compile_s)"
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        env.pop("EMOTIVE_NO_NUMBA", None)
        cmd = [sys.executable, "-c", code]
        out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    return float(out.stdout.split()[-1])


def target_cell(row: Row, n: int, cpu_ms: float, cpu_ratio: float) -> str:
    if row.target == "voxel":
        mev_s = n / cpu_ms / 1e3
        return f"{'yes' if mev_s >= VOXEL_TARGET_MEV_S else 'NO'} (>= {VOXEL_TARGET_MEV_S:.0f} M/s)"
    if row.target == "fused":
        return f"{'yes' if cpu_ratio >= FUSED_TARGET_RATIO else 'NO'} (>= {FUSED_TARGET_RATIO:.0f}x)"
    return "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000_000, 5_000_000])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline-repeats", type=int, default=5)
    parser.add_argument("--cold-jit", action="store_true", help="also time a compile with an empty cache")
    parser.add_argument("--no-numpy", action="store_true", help="skip the numpy-fallback rows")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load0 = os.getloadavg()
    start = time.perf_counter()
    path = backend()  # compiles (or loads) the numba kernels: not part of any timed row
    first = time.perf_counter() - start
    threads = torch.get_num_threads()
    print(f"480x640, 100 ms window, 7 voxel bins, T_k = 120, N_a = 6; threads: 1 (torch {threads})")
    cold = ""
    if args.cold_jit and path == "numba":
        cold = f"; cold compile (empty cache) {cold_compile_s():.2f} s"
    print(f"path: {path}; first use (compile or cache load) {first:.2f} s{cold}")
    loads = " ".join(f"{v:.2f}" for v in load0)
    print(f"load average (1, 5, 15 min) at start: {loads} on {os.cpu_count()} CPUs")
    print(
        f"{'method':34s} {'N events':>9s} {'wall ms':>8s} {'cpu ms':>8s} {'M ev/s':>7s} {'ratio':>6s}"
        f" {'cpu M ev/s':>10s} {'cpu ratio':>9s}  target met? (cpu)"
    )
    size = (HEIGHT, WIDTH)
    for n in args.sizes:
        ev, xy = random_window(n)
        rows = [
            Row("E-RAFT voxel (baseline)", lambda ev=ev: eraft_voxel_grid(ev), args.baseline_repeats),
            Row("voxel (integer xy)", lambda ev=ev: event_voxel(ev, size, T0, T1), args.repeats, "voxel"),
            Row("voxel (float xy)", lambda ev=ev, xy=xy: event_voxel(ev, size, T0, T1, xy=xy), args.repeats),
            Row("kymograph (integer xy)", lambda ev=ev: event_kymograph(ev, size, T0, T1), args.repeats),
            Row(
                "kymograph (float xy)",
                lambda ev=ev, xy=xy: event_kymograph(ev, size, T0, T1, xy=xy),
                args.repeats,
            ),
            Row(
                "voxel + kymograph (fused, int)",
                lambda ev=ev: event_voxel_and_kymograph(ev, size, T0, T1),
                args.repeats,
                "fused",
            ),
            Row(
                "voxel + kymo + counts (fused, int)",
                lambda ev=ev: event_voxel_and_kymograph(ev, size, T0, T1, num_subblocks=6),
                args.repeats,
                "fused",
            ),
            Row(
                "voxel + kymograph (fused, float)",
                lambda ev=ev, xy=xy: event_voxel_and_kymograph(ev, size, T0, T1, xy=xy),
                args.repeats,
            ),
        ]
        if not args.no_numpy:
            rows += [
                Row("numpy path: voxel (integer)", on_numpy(lambda ev=ev: event_voxel(ev, size, T0, T1)), 5),
                Row(
                    "numpy path: voxel + kymograph",
                    on_numpy(lambda ev=ev: event_voxel_and_kymograph(ev, size, T0, T1)),
                    5,
                ),
            ]
        base: tuple[float, float] | None = None
        for row in rows:
            ms, cpu = median_ms(row.fn, row.repeats)
            base = (ms, cpu) if base is None else base
            cpu_ratio = base[1] / cpu
            print(
                f"{row.name:34s} {n:>9d} {ms:>8.1f} {cpu:>8.1f} {n / ms / 1e3:>7.1f} {base[0] / ms:>5.1f}x"
                f" {n / cpu / 1e3:>10.1f} {cpu_ratio:>8.1f}x  {target_cell(row, n, cpu, cpu_ratio)}"
            )
    print("load average (1, 5, 15 min) at end: " + " ".join(f"{v:.2f}" for v in os.getloadavg()))


if __name__ == "__main__":
    main()
