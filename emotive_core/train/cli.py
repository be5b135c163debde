"""The `emotive-train` command line (`python -m emotive_core.train`, `torchrun ... -m emotive_core.train`)."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections.abc import Sequence

from emotive_core.errors import EmotiveError
from emotive_core.train.checkpoints import CHECKPOINT
from emotive_core.train.config import TrainConfig, apply_overrides
from emotive_core.train.loop import train
from emotive_core.unsupervised.loss import WARPS

DESCRIPTION = '`emotive-train`: config-driven training of `EmotiveNet` (paper section 4.1, "Implementation").'


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="emotive-train", description=DESCRIPTION)
    p.add_argument("--config", required=True, help="training YAML (sections model/optim/loss/data/run) or a "
                                                   "bundled name such as train_cpu_small")
    p.add_argument("--data", default=None,
                   help="dataset root in the CarlaEvent3D layout (overrides data.root)")
    p.add_argument("--out", default="out/train", help="output folder (checkpoints, logs, curves)")
    p.add_argument("--resume", action="store_true", help=f"continue from OUT/{CHECKPOINT}")
    p.add_argument("--init", default=None, metavar="CKPT",
                   help="fine-tune this model checkpoint (its model config and weights; a fresh optimiser; "
                        "resume with the same --init)")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="wall-clock budget of this call; stop cleanly and save")
    p.add_argument("--steps", type=int, default=None, help="total optimiser steps (OneCycle length)")
    p.add_argument("--stop-at", type=int, default=None, help="stop at this global step (resume later)")
    p.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: CUDA if available)")
    p.add_argument("--seed", type=int, default=None, help="overrides run.seed")
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (overrides run.threads)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config value (YAML), e.g. --set model.variant=uniform (repeatable)")
    p.add_argument("--unlabelled", nargs="+", default=None, metavar="REC[:HxW]",
                   help="recordings without labels: add their self-supervised contrast-maximisation loss "
                        "(`:HxW` gives the sensor size of a file that holds none, e.g. seq.mat:180x240)")
    p.add_argument("--unlabelled-share", type=float, default=1.0,
                   help="that loss's gradient, rescaled to SHARE x the supervised gradient's norm each step, "
                        "is added to it (gradient balancing; default 1)")
    p.add_argument("--unlabelled-warp", nargs="+", default=None, choices=WARPS,
                   help="the warps that loss sharpens: along each pixel's trajectory and / or linearly by "
                        "the flow (default both; `linear` leaves the curve's shape, hence M, to the labels)")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = apply_overrides(TrainConfig.from_yaml(args.config), args.set)
        run = cfg.run
        if args.seed is not None:
            run = dataclasses.replace(run, seed=args.seed)
        if args.threads is not None:
            run = dataclasses.replace(run, threads=args.threads)
        cfg = dataclasses.replace(cfg, run=run)
        res = train(cfg, args.out, data_root=args.data, resume=args.resume, max_minutes=args.max_minutes,
                    steps=args.steps, stop_at=args.stop_at, device=args.device, progress=not args.no_progress,
                    unlabelled=args.unlabelled, unlabelled_share=args.unlabelled_share, init=args.init,
                    unlabelled_warps=args.unlabelled_warp)
    except EmotiveError as exc:
        print(f"emotive-train: error: {exc}", file=sys.stderr)
        return 2
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"emotive-train: stopped at step {res.step} ({res.stop_reason}), "
              f"last loss {res.last_loss:.4g}, "
              f"{res.elapsed_s:.0f} s; checkpoint {res.checkpoint}")
    return 0

