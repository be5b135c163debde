#!/usr/bin/env python3
"""How well can a NURBS with density-derived knots and weights carry motion in depth at all?

For generated scenes with exact ground truth, fit each pixel's true displacement curve (sampled at
many taus) by least squares with the knots, weights and key times the `emotive` variant would use
(from that sample's own events), then run Algorithm 1 on the fitted curve. The log-mid of that fit is
a floor for any network that predicts control points: no prediction on that basis does better at
fitting the curve. Rows: unit weights (the `uniform` variant's basis with emotive's knots) and
`softmax(D_s / T)` for several temperatures T; columns: the two view fusions.

    python scripts/mid_floor.py --scenes 6 --plot out/mid_floor.png

Prints a markdown table (log-mid x 1e4 as in the paper; the `zero` row is M = 1).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from emotive_core.data.loader import inputs_from_sample
from emotive_core.data.synthetic import SceneConfig, generate_sequence
from emotive_core.model.config import ModelConfig
from emotive_core.model.emotive import fused_mid_at_keys
from emotive_core.model.upsample import nearest_upsample
from emotive_core.motion_in_depth import FUSIONS
from emotive_core.nurbs import density_knots_and_weights, fit_trajectory

CONDITIONS = ("day", "night", "sunset", "cloudy", "fog", "rain")
FIT_TAUS = tuple(float(t) for t in np.linspace(0.02, 0.98, 49))  # plus tau = 1 (the window's flow)


def _near(x: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """[H8, W8, C] -> [H, W, C] by nearest upsampling (the model's choice for knots and weights)."""
    return nearest_upsample(x.permute(2, 0, 1).unsqueeze(0))[0, :, :h, :w].permute(1, 2, 0)


def floor_for_scene(
    seed: int, condition: str, temps: list[float], height: int, width: int
) -> dict[str, float]:
    """log-mid x 1e4 of the fitted curves for every (weights, fusion), plus `zero`, for one sample."""
    cfg = SceneConfig(height=height, width=width, taus=FIT_TAUS)
    seq = generate_sequence(cfg, condition, 1, np.random.SeedSequence([seed]))
    sample = seq.sample(0)
    dens = inputs_from_sample(sample, ModelConfig())["density"].double()  # [N_a, H8, W8]
    dens = dens.permute(1, 2, 0)
    dens = dens / dens.amax(-1, keepdim=True).clamp_min(1e-12)  # density_norm "max"
    ok = torch.from_numpy(sample.mid_valid & sample.flow_valid)
    for t in FIT_TAUS:
        ok &= torch.from_numpy(sample.flow_at[t][1])
    curves = [torch.from_numpy(sample.flow_at[t][0]) for t in FIT_TAUS] + [torch.from_numpy(sample.flow)]
    pts = torch.stack(curves).double().permute(2, 3, 0, 1)[ok]  # [N, T, 2]
    taus = torch.tensor([*FIT_TAUS, 1.0], dtype=torch.float64)
    log_gt = torch.log(torch.from_numpy(sample.mid).double()[ok])
    out = {"zero": float(log_gt.abs().mean() * 1e4)}
    h, w = sample.mid.shape
    for temp in [None, *temps]:  # None: unit weights
        knots, weights, keys = density_knots_and_weights(dens / (1.0 if temp is None else temp))
        knots, weights, keys = (_near(x, h, w)[ok] for x in (knots, weights, keys))
        if temp is None:
            weights = torch.ones_like(weights)
        traj = fit_trajectory(pts, taus, weights, knots, 3)
        for fusion in FUSIONS:
            mid = fused_mid_at_keys(traj, keys, 1e-4, fusion)
            err = (torch.log(mid.clamp_min(1e-6)) - log_gt).abs().mean() * 1e4
            out[f"{'unit' if temp is None else f'T={temp:g}'}/{fusion}"] = float(err)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", type=int, default=6, help="scenes (one sample each), conditions in turn")
    p.add_argument("--seed", type=int, default=1000, help="first scene seed (not the training data's)")
    p.add_argument("--temperatures", type=float, nargs="+", default=[1, 2, 4, 8, 16, 32])
    p.add_argument("--height", type=int, default=96)
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--plot", type=Path, default=None, help="write a PNG of the floor against T")
    args = p.parse_args(argv)
    rows: dict[str, list[float]] = {}
    for i in tqdm(range(args.scenes), desc="scenes", unit="scene"):
        res = floor_for_scene(args.seed + i, CONDITIONS[i % len(CONDITIONS)], args.temperatures,
                              args.height, args.width)
        for k, v in res.items():
            rows.setdefault(k, []).append(v)
    mean = {k: float(np.mean(v)) for k, v in rows.items()}
    zero = mean["zero"]
    print(f"log-mid floor of least-squares NURBS fits, {args.scenes} scenes at {args.height}x{args.width}\n")
    print("| weights | " + " | ".join(f"{f} | x zero" for f in FUSIONS) + " |")
    print("|---|" + "---|---|" * len(FUSIONS))
    names = ["unit"] + [f"T={t:g}" for t in args.temperatures]
    for name in names:
        cells = " | ".join(f"{mean[f'{name}/{f}']:.0f} | {mean[f'{name}/{f}'] / zero:.2f}" for f in FUSIONS)
        print(f"| {name} | {cells} |")
    print(f"| zero (M = 1) | {zero:.0f} | 1.00 | {zero:.0f} | 1.00 |")
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from emotive_core.io_utils import atomic_write

        fig, ax = plt.subplots(figsize=(5, 3.5))
        for f in FUSIONS:
            ys = [mean[f"T={t:g}/{f}"] for t in args.temperatures]
            ax.plot(args.temperatures, ys, "o-", label=f"softmax(D/T), {f}")
            colour = "C2" if f == "mean" else "C3"
            ax.axhline(mean[f"unit/{f}"], ls=":", color=colour, label=f"unit weights, {f}")
        ax.axhline(zero, color="k", ls="--", label="zero (M = 1)")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("softmax temperature T")
        ax.set_ylabel("log-mid floor (x 1e4)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        with atomic_write(args.plot) as tmp:
            fig.savefig(tmp, format="png", dpi=120)
        print(f"\nplot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
