"""Benchmark: accuracy of streaming inference against GRU iterations, cold and warm-started.

Generated sequences (emotive_core.data.synthetic, the default model's 96 x 128 domain) are run
window after window; each window's EPE (px) and log-mid against its exact labels are averaged over
every window but the first of each sequence (the first has no previous window to warm-start from).
Rows: `cold` = `Emotive.predict` (P = 0, both windows encoded), `warm` = `StreamingEmotive`
(feature reuse + warm start) with the same iteration count on every window after the first.
Also prints each variant's mean seconds per window (same run, same thread count: compare ratios).

    .venv/bin/python bench/streaming.py [--sequences 4] [--samples 8] [--iters 1 2 3 4 6 8]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from emotive_core.data.synthetic import CONDITION_NAMES, SceneConfig, generate_sequence
from emotive_core.metrics import epe, log_mid, mid_valid_mask
from emotive_core.model.inference import Emotive, default_checkpoint
from emotive_core.model.streaming import StreamingEmotive


def run(model, seqs, iters: int, streaming: bool) -> tuple[float, float, float]:
    """(mean EPE px, mean log-mid, mean s per window) over every window after each sequence's first."""
    epes, mids, secs = [], [], []
    for seq in seqs:
        pred = StreamingEmotive(model) if streaming else model
        for i in range(len(seq)):
            s = seq.sample(i)
            t0 = time.perf_counter()
            m = pred.predict(s.events_prev, s.events_curr, s.sensor_size, s.t_start_us, s.window_us, iters)
            dt = time.perf_counter() - t0
            if i == 0:
                continue
            secs.append(dt)
            epes.append(float(epe(m.flow, s.flow, s.flow_valid)))
            valid = mid_valid_mask(s.mid, s.mid_valid)
            mids.append(float(log_mid(m.motion_in_depth, s.mid, valid, clamp_pred=1e-3)))
    return float(np.mean(epes)), float(np.mean(mids)), float(np.mean(secs))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=4)
    ap.add_argument("--samples", type=int, default=8, help="consecutive windows per sequence")
    ap.add_argument("--height", type=int, default=96)
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--iters", type=int, nargs="+", default=[1, 2, 3, 4, 6, 8])
    ap.add_argument("--seed", type=int, default=1000, help="not the training seeds (0..59)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = SceneConfig(height=args.height, width=args.width)
    seqs = [
        generate_sequence(
            cfg, CONDITION_NAMES[k % len(CONDITION_NAMES)], args.samples, args.seed + k, f"s{k}"
        )
        for k in range(args.sequences)
    ]
    model = Emotive.from_checkpoint(default_checkpoint())
    n = args.sequences * (args.samples - 1)
    print(
        f"streaming accuracy: default model, {args.sequences} generated sequences x {args.samples} windows "
        f"at {args.height}x{args.width} (seed {args.seed}), {n} windows scored, {args.threads} thread(s)"
    )
    head = (
        f"{'iters':>5} | {'cold EPE':>8} {'cold logmid':>11} {'cold ms':>7} | "
        f"{'warm EPE':>8} {'warm logmid':>11} {'warm ms':>7}"
    )
    print(head)
    print("-" * len(head))
    for it in args.iters:
        ce, cm, cs = run(model, seqs, it, False)
        we, wm, ws = run(model, seqs, it, True)
        print(
            f"{it:5d} | {ce:8.3f} {cm:11.0f} {cs * 1e3:7.1f} | {we:8.3f} {wm:11.0f} {ws * 1e3:7.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
