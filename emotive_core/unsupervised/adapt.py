"""`emotive-adapt`: fine-tune a checkpoint on a user's own recordings by self-supervision.

    emotive-adapt --checkpoint C.pt --data REC [REC ...] --out C2.pt [--minutes 3]

Each recording's last `HELD_BACK_FRACTION` (30 %) of its duration is held back: never trained on,
scored (flow-warp loss, `score.py`) before and after, beside zero flow and the global-translation
baseline. Training windows (100 ms, with the 100 ms before as the model's previous window) start at
random times in the first 70 %. The loss is `loss.cmax_loss` on every refinement (RAFT's gamma
weights), the events scaled like the network input (`model.weights.longer_side_input_scale`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from emotive_core.errors import EmotiveError
from emotive_core.io_utils import atomic_write
from emotive_core.model.inference import Emotive, load_checkpoint, save_checkpoint
from emotive_core.model.weights import AUTO_INPUT_SIDE_PX
from emotive_core.recordings.base import parse_sensor_size
from emotive_core.unsupervised.score import WindowScore, score_window
from emotive_core.unsupervised.training import (
    AUGMENT_PROBABILITY,
    Recording,
    WindowSampler,
    open_recording,
    self_supervised_loss,
)
from emotive_core.unsupervised.windows import HELD_BACK_FRACTION, WINDOW_US

#: adaptation defaults (chosen on evbench seq 1 and atis_car, then kept for every recording)
LEARNING_RATE = 5e-4
MINUTES = 3.0
CLIP_GRAD_NORM = 1.0
#: a held-back median |ln M| above this after adaptation is reported as implausible (design choice:
#: M beyond 2 or 1/2 at the median event pixel within one 100 ms window; the embedded default gives
#: 0.02-0.07 on the shared recordings, adapted nets have reached 7-14)
MAX_PLAUSIBLE_ABS_LOG_MID = math.log(2.0)


class AdaptError(EmotiveError):
    """Bad adaptation arguments: no recordings, a bad sensor size."""


def score_held_back(model: Emotive | None, rec: Recording, baseline: bool) -> list[WindowScore]:
    """Scores of every held-back window (the model's warps, zero flow, the baseline when asked)."""
    return [
        score_window(model, rec.events, rec.size, t0, WINDOW_US, rec.scale, baseline) for t0 in rec.held_back
    ]


def _merge(before: list[WindowScore], after: list[WindowScore]) -> list[dict[str, Any]]:
    rows = []
    for b, a in zip(before, after, strict=True):
        row = {k: v for k, v in b.row().items()}
        for m in ("model_trajectory", "model_linear"):
            for kind in ("plain", "blurred"):
                row[f"before_{m}_{kind}"] = row.pop(f"{m}_{kind}")
                row[f"after_{m}_{kind}"] = getattr(a.fwl[m], kind)
        row["before_median_abs_log_mid"] = row.pop("median_abs_log_mid", None)
        row["after_median_abs_log_mid"] = a.median_abs_log_mid
        rows.append(row)
    return rows


def _median(rows: list[dict[str, Any]], key: str) -> float:
    vals = [r[key] for r in rows if r.get(key) is not None and math.isfinite(r[key])]
    return float(np.median(vals)) if vals else math.nan


def adapt(
    checkpoint: str | os.PathLike[str],
    data: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    minutes: float = MINUTES,
    steps: int | None = None,
    lr: float = LEARNING_RATE,
    seed: int = 0,
    sensor_size: tuple[int, int] | None = None,
    progress: bool = True,
    augment: float = AUGMENT_PROBABILITY,
    input_scale: float | None = None,
    windows_per_step: int = 1,
) -> dict[str, Any]:
    """Fine-tune `checkpoint` on `data` within `minutes` (or `steps`), write `out`; returns the report
    (held-back scores before / after per recording and window)."""
    if not data:
        raise AdaptError("no recordings: pass --data REC [REC ...]")
    if int(windows_per_step) < 1:
        raise AdaptError(f"windows_per_step {windows_per_step!r}: at least 1 is expected")
    if not 0.0 <= float(augment) <= 1.0:
        raise AdaptError(f"augment {augment!r}: a probability in [0, 1] is expected")
    recs = [open_recording(p, sensor_size, input_scale=input_scale) for p in data]
    net, ckpt = load_checkpoint(checkpoint)
    before_model = Emotive(net)
    baseline_scores = {r.name: score_held_back(before_model, r, baseline=True) for r in recs}
    sampler = WindowSampler(recs, seed, augment)
    torch.manual_seed(seed)
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    budget_s = None if minutes is None else float(minutes) * 60.0
    t_begin = time.monotonic()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, desc="emotive-adapt", unit="step", dynamic_ncols=True)
    step, losses = 0, []
    while (steps is None or step < steps) and (budget_s is None or time.monotonic() - t_begin < budget_s):
        opt.zero_grad(set_to_none=True)
        used = 0
        loss = torch.zeros(())
        for _ in range(windows_per_step):  # gradients of several windows summed, then one step
            batch, events = sampler.sample(net.cfg)
            if events[0].shape[0] < 2:
                continue
            loss_w, parts = self_supervised_loss(net, batch, events)
            (loss_w / windows_per_step).backward()
            loss = loss + loss_w.detach() / windows_per_step
            used += 1
        if used == 0:
            step += 1
            continue
        torch.nn.utils.clip_grad_norm_(net.parameters(), CLIP_GRAD_NORM)
        opt.step()
        step += 1
        losses.append(float(loss.detach()))
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{losses[-1]:.4f}", focus=f"{parts['cmax_focus']:.3f}")
    if bar is not None:
        bar.close()
    net.eval()
    after_model = Emotive(net)
    report: dict[str, Any] = {
        "checkpoint": str(checkpoint),
        "out": str(out),
        "steps": step,
        "elapsed_s": time.monotonic() - t_begin,
        "lr": lr,
        "augment": augment,
        "windows_per_step": windows_per_step,
        "window_us": WINDOW_US,
        "held_back_fraction": HELD_BACK_FRACTION,
        "recordings": {},
    }
    for r in recs:
        rows = _merge(baseline_scores[r.name], score_held_back(after_model, r, baseline=False))
        keys = [k for k in rows[0] if k.endswith(("_plain", "_blurred", "_log_mid"))]
        report["recordings"][r.name] = {
            "path": r.path,
            "size": list(r.size),
            "input_scale": r.scale,
            "held_back_windows": len(rows),
            "windows": rows,
            "median": {k: _median(rows, k) for k in keys},
        }
    extra = dict(ckpt.get("extra") or {})
    extra["adapted"] = {
        "from": str(checkpoint),
        "recordings": [str(p) for p in data],
        "steps": step,
        "minutes": minutes,
        "lr": lr,
        "augment": augment,
        "loss_first": losses[0] if losses else None,
        "loss_last": losses[-1] if losses else None,
    }
    save_checkpoint(out, net, extra)
    report["warnings"] = implausible_motion_in_depth(report)
    return report


def summary_lines(report: dict[str, Any]) -> list[str]:
    """A markdown table of the held-back medians (blurred FWL) per recording."""
    lines = [
        "| recording | windows | before (traj) | after (traj) | after (linear) | zero | global translation |"
        " median abs ln M before / after |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in report["recordings"].items():
        m = r["median"]
        lines.append(
            f"| {name} | {r['held_back_windows']} | {m['before_model_trajectory_blurred']:.3f} | "
            f"{m['after_model_trajectory_blurred']:.3f} | {m['after_model_linear_blurred']:.3f} | "
            f"{m['zero_blurred']:.3f} | {m['global_translation_blurred']:.3f} | "
            f"{m.get('before_median_abs_log_mid', math.nan):.3f} / "
            f"{m.get('after_median_abs_log_mid', math.nan):.3f} |"
        )
    return lines


def implausible_motion_in_depth(
    report: dict[str, Any], limit: float = MAX_PLAUSIBLE_ABS_LOG_MID
) -> list[str]:
    """Warnings for the recordings whose held-back median |ln M| after adaptation exceeds `limit`
    (the loss has no term on M: adaptation can bend trajectories into nonsense M)."""
    out = []
    for name, r in report["recordings"].items():
        after = r["median"].get("after_median_abs_log_mid")
        if after is not None and math.isfinite(after) and after > limit:
            out.append(
                f"{name}: median |ln M| after adaptation is {after:.2f} (M off by a factor "
                f"{math.exp(after):.3g} at the median event pixel, before: "
                f"{r['median'].get('before_median_abs_log_mid', math.nan):.2f}); do not use this "
                "checkpoint's motion in depth"
            )
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="emotive-adapt", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, help="checkpoint to start from (e.g. the default model)")
    p.add_argument(
        "--data", required=True, nargs="+", help="recordings (any readable format or exported .npz)"
    )
    p.add_argument("--out", required=True, help="adapted checkpoint to write")
    p.add_argument("--minutes", type=float, default=MINUTES, help=f"time budget (default {MINUTES:g} min)")
    p.add_argument(
        "--steps", type=int, default=None, help="stop after this many steps (default: time budget)"
    )
    p.add_argument(
        "--lr", type=float, default=LEARNING_RATE, help=f"Adam learning rate (default {LEARNING_RATE:g})"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sensor-size", default=None, metavar="HxW", help="for files without one in their header")
    p.add_argument("--report", default=None, help="also write the before / after report as JSON here")
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    p.add_argument(
        "--input-scale",
        type=float,
        default=None,
        help=f"scale of the network input (default: auto, the longer side at most {AUTO_INPUT_SIDE_PX} px)",
    )
    p.add_argument(
        "--windows-per-step",
        type=int,
        default=1,
        metavar="K",
        help="windows whose gradients are summed for each optimiser step (default 1)",
    )
    p.add_argument(
        "--augment",
        type=float,
        default=AUGMENT_PROBABILITY,
        metavar="P",
        help="probability of a random flip / transpose / time reversal of a training window "
        f"(default {AUGMENT_PROBABILITY:g}; 0: the windows as recorded)",
    )
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        report = adapt(
            args.checkpoint,
            args.data,
            args.out,
            args.minutes,
            args.steps,
            args.lr,
            args.seed,
            parse_sensor_size(args.sensor_size) if args.sensor_size else None,
            progress=not args.no_progress,
            augment=args.augment,
            input_scale=args.input_scale,
            windows_per_step=args.windows_per_step,
        )
    except EmotiveError as exc:
        print(f"emotive-adapt: error: {exc}", file=sys.stderr)
        return 2
    if args.report:
        from emotive_core.evaluate import _nan_to_none

        with atomic_write(args.report) as tmp:
            tmp.write_text(json.dumps(_nan_to_none(report), indent=2))
    print(
        f"emotive-adapt: {report['steps']} steps in {report['elapsed_s']:.0f} s; held-back windows "
        f"(last {HELD_BACK_FRACTION:.0%} of each recording), median blurred flow-warp loss:"
    )
    print("\n".join(summary_lines(report)))
    for line in report["warnings"]:
        print(f"emotive-adapt: warning: {line}", file=sys.stderr)
    print(f"emotive-adapt: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
