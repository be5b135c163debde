#!/usr/bin/env python3
"""Pick Algorithm 1's regulariser `mid_eps` on a validation split: log-mid per eps, split by motion.

`M = (<a, b> + eps) / (<b, b> + eps)` (px^2, full res) pulls M towards 1 where `|b|`, the motion, is
below about sqrt(eps) px. The paper has no regulariser; it changes only M, never the flow, so it can be
chosen after training on held-out data. For each checkpoint and eps this prints log-mid (x 1e4, over
the Expansion mask) and each ground-truth flow-magnitude bin's share of it, beside `M = 1`'s:

    python scripts/mid_eps_sweep.py --checkpoint out/train/emotive/model.pt \\
        --data out/data/synth96x128 --split val --samples 40 --eps 1e-4 0.1 1 3 10
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np
import torch
from tqdm import tqdm

from emotive_core.data.carla import CarlaEvent3D
from emotive_core.data.loader import inputs_from_sample
from emotive_core.metrics import mid_valid_mask
from emotive_core.model.inference import load_checkpoint

BINS = ((0.0, 1.0), (1.0, 2.0), (2.0, 5.0), (5.0, 10.0), (10.0, 20.0), (20.0, float("inf")))  # px


def sweep(checkpoint: str, data: CarlaEvent3D, indices: Sequence[int], eps_values: Sequence[float],
          progress: bool = True) -> tuple[dict[float, np.ndarray], np.ndarray, np.ndarray]:
    """`({eps: |ln M - ln M_gt| per masked pixel}, |ln M_gt|, |flow_gt| px)`, pixels of every sample
    concatenated (the pixel mean weights images by their masked pixels)."""
    net, _ = load_checkpoint(checkpoint)
    errs: dict[float, list[np.ndarray]] = {e: [] for e in eps_values}
    zero, mags = [], []
    for i in tqdm(indices, desc=f"mid_eps {checkpoint}", disable=not progress):
        s = data[int(i)]
        batch = {k: v[None] for k, v in inputs_from_sample(s, net.cfg).items()}
        ok = mid_valid_mask(s.mid, s.mid_valid)
        log_gt = np.log(np.where(ok, s.mid, 1.0))[ok]
        for e in eps_values:
            net.cfg.mid_eps = float(e)
            with torch.inference_mode():
                mid = net(batch, all_outputs=False)[-1].motion_in_depth[0, 0].float().numpy()
            errs[e].append(np.abs(np.log(np.clip(mid[ok], 1e-6, None)) - log_gt))
        zero.append(np.abs(log_gt))
        mags.append(np.linalg.norm(s.flow, axis=0)[ok])
    return {e: np.concatenate(v) for e, v in errs.items()}, np.concatenate(zero), np.concatenate(mags)


def table(errs: dict[float, np.ndarray], zero: np.ndarray, mags: np.ndarray) -> str:
    """Markdown: one row per eps plus `M = 1`; columns log-mid and the share of each |flow| bin."""
    names = [f"{lo:g}-{hi:g} px" if np.isfinite(hi) else f">= {lo:g} px" for lo, hi in BINS]
    lines = ["| eps px^2 | log-mid | " + " | ".join(names) + " |", "|---" * (len(BINS) + 2) + "|"]
    masks = [(mags >= lo) & (mags < hi) for lo, hi in BINS]

    def row(label: str, err: np.ndarray) -> str:
        parts = [f"{err[m].sum() / max(err.size, 1) * 1e4:.0f}" for m in masks]
        return f"| {label} | {err.mean() * 1e4:.0f} | " + " | ".join(parts) + " |"

    lines += [row(f"{e:g}", err) for e, err in errs.items()]
    lines.append(row("M = 1", zero))
    lines.append("| pixel share | | " + " | ".join(f"{m.mean() * 100:.0f} %" for m in masks) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", action="append", required=True, help="model.pt (repeatable)")
    p.add_argument("--data", required=True, help="dataset root in the CarlaEvent3D layout")
    p.add_argument("--split", default="val", help="default val: never choose eps on the test split")
    p.add_argument("--samples", type=int, default=40, help="samples, evenly spread over the split")
    p.add_argument("--eps", type=float, nargs="+", default=[1e-4, 0.1, 1.0, 3.0, 10.0])
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    data = CarlaEvent3D(args.data, args.split)
    idx = np.unique(np.linspace(0, len(data) - 1, min(args.samples, len(data))).astype(int))
    for ck in args.checkpoint:
        errs, zero, mags = sweep(ck, data, idx, args.eps)
        print(f"\n{ck} ({args.split}, {idx.size} samples)\n")
        print(table(errs, zero, mags))
    return 0


if __name__ == "__main__":
    sys.exit(main())
