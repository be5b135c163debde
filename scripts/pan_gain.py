#!/usr/bin/env python3
"""Does a checkpoint read motion from the events, or from where things are? (docs/unlabelled.md)

Adds a known global pan `v` (px per window) to windows (`emotive_core.data.loader.pan_sample`: each
event moves by `v * tau`) and measures how much of it the predicted flow follows:
- generated windows (fresh driving sequences, three conditions): the change of the mean flow over the
  labelled pixels along the pan's axis, divided by the pan (1 = all of it, 0 = a scene prior);
- `--recordings`: real windows with the pan added; the change of the median flow at the event pixels
  beside that of the best global translation (contrast maximisation), which follows the pan.

    python scripts/pan_gain.py --checkpoint C [--pan 8] [--recordings rec.mat:180x240 rec.dat]

Prints one markdown row per checkpoint (generated windows: mean gain per axis) and per recording
and axis.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from emotive_core.data.loader import pan_events, pan_sample
from emotive_core.data.sample import Sample
from emotive_core.data.synthetic import SceneConfig, generate_sequence
from emotive_core.model.inference import Emotive
from emotive_core.model.weights import longer_side_input_scale
from emotive_core.recordings.base import split_recording_spec
from emotive_core.unsupervised.baseline import global_translation
from emotive_core.unsupervised.warp import event_coordinates
from emotive_core.unsupervised.windows import WINDOW_US, load_events, window_events, window_starts

SEED = 990  # fresh sequences: not a training seed
WINDOWS_PER_RECORDING = 4


def _mean_flow(model: Emotive, s: Sample) -> np.ndarray:
    """Mean predicted flow (px) over the labelled pixels, [2]."""
    m = model.predict(s.events_prev, s.events_curr, s.sensor_size, s.t_start_us, s.window_us)
    return np.asarray(m.flow)[:, s.flow_valid].mean(axis=1)


def window_gains(model: Emotive, samples: list[Sample], pan: float) -> np.ndarray:
    """Pan gains `[windows, 2 axes, 2 signs]`: each sample panned by `+-pan` px per window along x,
    then y; the change of the mean flow along the pan's axis over the pan."""
    gains = []
    for s in samples:
        f0 = _mean_flow(model, s)
        for axis in (0, 1):
            for sign in (1.0, -1.0):
                v = np.zeros(2)
                v[axis] = sign * pan
                f = _mean_flow(model, pan_sample(s, float(v[0]), float(v[1])))
                gains.append((f[axis] - f0[axis]) / v[axis])
    return np.asarray(gains).reshape(-1, 2, 2)


def generated_gains(model: Emotive, pan: float, sequences: int = 3) -> np.ndarray:
    """`window_gains` on two windows of one fresh 96 x 128 sequence per condition."""
    samples = []
    for k, cond in enumerate(("day", "night", "fog")[:sequences]):
        seq = generate_sequence(SceneConfig(height=96, width=128), cond, 2, seed=SEED + k, name=f"pan_{cond}")
        samples += [seq.sample(i) for i in range(len(seq))]
    return window_gains(model, samples, pan)


def recording_row(model: Emotive, spec: str, pan: float, axis: int) -> str:
    """Median flow change at the event pixels and the global translation's, for a pan along +x
    (axis 0) or +y (axis 1)."""
    path, given = split_recording_spec(spec)
    events, size = load_events(path, given)
    scale = longer_side_input_scale(size)
    t = events["t"]
    v = (pan, 0.0) if axis == 0 else (0.0, pan)
    model_d, base_d = [], []
    for t0 in window_starts(int(t[0]) + WINDOW_US, int(t[-1]), WINDOW_US)[:WINDOWS_PER_RECORDING]:
        prev, curr = window_events(events, t0, WINDOW_US)
        row = []
        panned = [pan_events(e, t0, WINDOW_US, v, size)[0] for e in (prev, curr)]
        for p, c in ((prev, curr), panned):
            m = model.predict(p, c, size, t_start_us=t0, window_us=WINDOW_US, input_scale=scale)
            f = np.asarray(m.flow)[:, c["y"], c["x"]]
            xy, tau = event_coordinates(c, t0, WINDOW_US)
            row.append((np.median(f, axis=1), global_translation(xy, tau, size).numpy()))
        model_d.append(row[1][0] - row[0][0])
        base_d.append(row[1][1] - row[0][1])
    md, bd = np.median(model_d, axis=0), np.median(base_d, axis=0)
    name = path.split("/")[-1]
    change = f"({md[0]:+.2f}, {md[1]:+.2f}) | ({bd[0]:+.2f}, {bd[1]:+.2f})"
    return f"| {name} | {'xy'[axis]} {pan:.0f} | {change} |"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", action="append", required=True, help="[NAME=]PATH (repeatable)")
    p.add_argument("--pan", type=float, default=8.0, help="px per window (default 8)")
    p.add_argument("--recordings", nargs="*", default=[], metavar="REC[:HxW]")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    print("| checkpoint | pan px | gain x | gain y | min |\n|---|---|---|---|---|")
    models = []
    for spec in args.checkpoint:
        name, _, path = spec.rpartition("=")
        model = Emotive.from_checkpoint(path)
        models.append((name or path, model))
        g = generated_gains(model, args.pan)
        gx, gy = g[:, 0].mean(), g[:, 1].mean()
        print(f"| {name or path} | {args.pan:.0f} | {gx:.3f} | {gy:.3f} | {g.min():.3f} |")
    for name, model in models if args.recordings else []:
        print(f"\n{name}: pan added to real windows (median of {WINDOWS_PER_RECORDING})\n")
        print("| recording | pan (axis, px) | model's flow change | global translation's change |")
        print("|---|---|---|---|")
        for rec in args.recordings:
            for axis in (0, 1):
                print(recording_row(model, rec, args.pan, axis))
    return 0


if __name__ == "__main__":
    sys.exit(main())
