#!/usr/bin/env python3
"""What EMoTive's temporal branch has to work with in a dataset or a recording (docs/fidelity.md).

EMoTive's additions over UniForm need event density that varies within a window (density-aware
knots and weights) and motion the 1/8-res temporal volumes resolve. Per 100 ms window this prints:
- labelled data (`--data`, the CarlaEvent3D layout): the true motion |flow(1)| (px per window) and
  its non-linearity |flow(tau) - tau flow(1)| / (tau |flow(1)|) over the label taus (|flow| > 1 px);
- labelled data and recordings (`--recordings`, at the network's auto input scale): how far each
  8 x 8 px cell's share of events over the N_a = 6 sub-blocks is from uniform (total variation
  distance, 0 = uniform, 5/6 = all in one sub-block; cells with >= 30 events), beside the same cells
  with the sub-blocks drawn at random (shot noise alone).

    python scripts/temporal_stats.py --data DATA --split test --samples 120
    python scripts/temporal_stats.py --recordings rec.mat:180x240 rec.dat

Prints one markdown row per dataset / recording; every figure is median (p90).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from emotive_core.data.carla import CarlaEvent3D
from emotive_core.model.weights import longer_side_input_scale
from emotive_core.recordings.base import split_recording_spec
from emotive_core.unsupervised.windows import load_events

N_A = 6  # sub-blocks (the paper's N_a)
CELL = 8  # px: the network's 1/8 resolution
MIN_EVENTS = 30  # per cell and window
WINDOW_US = 100_000


def subblock_tv(x: np.ndarray, y: np.ndarray, t_us: np.ndarray, t0: int, rng: np.random.Generator) -> tuple[
    np.ndarray, np.ndarray
]:
    """TV distance from uniform of each cell's sub-block shares, and the same with random sub-blocks.

    x, y: cell coordinates (int); t_us: event times in [t0, t0 + WINDOW_US)."""
    nb = np.clip(((t_us - t0) * N_A) // WINDOW_US, 0, N_A - 1)
    _, cell = np.unique(y.astype(np.int64) * (1 << 20) + x, return_inverse=True)
    n = int(cell.max()) + 1 if cell.size else 0
    counts, shuffled = np.zeros((n, N_A)), np.zeros((n, N_A))
    np.add.at(counts, (cell, nb), 1)
    np.add.at(shuffled, (cell, rng.integers(0, N_A, cell.size)), 1)
    tot = counts.sum(1)
    keep = tot >= MIN_EVENTS

    def tv(c: np.ndarray) -> np.ndarray:
        return 0.5 * np.abs(c[keep] / tot[keep, None] - 1.0 / N_A).sum(1)

    return tv(counts), tv(shuffled)


def _fmt(v: np.ndarray | list[np.ndarray], digits: int = 3) -> str:
    a = np.concatenate(v) if isinstance(v, list) else v
    if a.size == 0:
        return "-"
    return f"{np.median(a):.{digits}f} ({np.percentile(a, 90):.{digits}f})"


def dataset_row(root: str, split: str, samples: int) -> str:
    ds = CarlaEvent3D(root, split)
    idx = np.linspace(0, len(ds) - 1, min(samples, len(ds))).round().astype(int)
    mag, nonlin, tv, tv0 = [], [], [], []
    for i in idx:
        s = ds[int(i)]
        m = np.hypot(*s.flow)
        mag.append(m[s.flow_valid])
        for tau, (ft, vt) in s.flow_at.items():
            ok = s.flow_valid & vt & (m > 1.0)
            nonlin.append(np.hypot(*(ft - tau * s.flow))[ok] / (tau * m[ok]))
        ev = s.events_curr
        a, b = subblock_tv(ev["x"] // CELL, ev["y"] // CELL, ev["t"].astype(np.int64), s.t_start_us,
                           np.random.default_rng(int(i)))
        tv.append(a)
        tv0.append(b)
    name = f"{root} ({split}, {len(idx)} samples)"
    return f"| {name} | {_fmt(mag, 2)} | {_fmt(nonlin)} | {_fmt(tv)} | {_fmt(tv0)} |"


def recording_row(spec: str, windows: int) -> str:
    path, given = split_recording_spec(spec)
    events, size = load_events(path, given)
    scale = longer_side_input_scale(size)
    t = events["t"].astype(np.int64)
    x = (events["x"] * scale).astype(np.int64) // CELL
    y = (events["y"] * scale).astype(np.int64) // CELL
    rng = np.random.default_rng(0)
    tv, tv0 = [], []
    for t0 in np.linspace(t[0], t[-1] - WINDOW_US, windows).astype(np.int64):
        lo, hi = np.searchsorted(t, [t0, t0 + WINDOW_US])
        a, b = subblock_tv(x[lo:hi], y[lo:hi], t[lo:hi], int(t0), rng)
        tv.append(a)
        tv0.append(b)
    return f"| {path} (scale {scale:.3f}, {windows} windows) | - | - | {_fmt(tv)} | {_fmt(tv0)} |"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", nargs="*", default=[], help="CarlaEvent3D-layout roots")
    p.add_argument("--split", default="test")
    p.add_argument("--samples", type=int, default=120, help="per dataset, evenly spread")
    p.add_argument("--recordings", nargs="*", default=[], metavar="FILE[:HxW]")
    p.add_argument("--windows", type=int, default=20, help="per recording, evenly spread")
    args = p.parse_args(argv)
    print("| data | abs(flow) px | non-linearity | sub-block TV from uniform | shot noise alone |")
    print("|---|---|---|---|---|")
    for root in args.data:
        print(dataset_row(root, args.split, args.samples), flush=True)
    for spec in args.recordings:
        print(recording_row(spec, args.windows), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
