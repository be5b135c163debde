"""Publish a trained checkpoint as the embedded default (`emotive_core/weights/default.pt`).

    python scripts/publish_default.py CHECKPOINT --input-size 96x128

Reads and verifies CHECKPOINT (weights' SHA-256, finite tensors), stamps `extra["input_size"]`
(the (H, W) pixel count `input_scale: auto` brings a sensor to; a model trained on crops would
otherwise run at scale 1) and `extra["published_from"]` (the source file's SHA-256), and writes
default.pt and its `sha256sum` line atomically. The weights are unchanged.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from emotive_core.io_utils import atomic_write, file_sha256
from emotive_core.model.inference import read_checkpoint
from emotive_core.model.weights import DEFAULT_SHA256, DEFAULT_WEIGHTS, INPUT_SIZE_KEY
from emotive_core.recordings.base import parse_sensor_size

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "emotive_core" / "weights"


def publish(source: Path, input_size: tuple[int, int], out_dir: Path = WEIGHTS_DIR) -> Path:
    """Write `out_dir/default.pt` (+ `.sha256`) from `source`; returns the written checkpoint."""
    data = read_checkpoint(source)
    extra = dict(data.get("extra") or {})
    extra[INPUT_SIZE_KEY] = [int(input_size[0]), int(input_size[1])]
    extra["published_from"] = file_sha256(source)
    data["extra"] = extra
    out = out_dir / DEFAULT_WEIGHTS
    with atomic_write(out) as tmp:
        torch.save(data, tmp)
    with atomic_write(out_dir / DEFAULT_SHA256) as tmp:
        tmp.write_text(f"{file_sha256(out)}  {DEFAULT_WEIGHTS}\n")
    read_checkpoint(out)  # the written file reads back, against its new sha256 line
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--input-size", required=True, metavar="HxW", help="e.g. 96x128: the training crops")
    ap.add_argument("--out-dir", type=Path, default=WEIGHTS_DIR)
    args = ap.parse_args(argv)
    out = publish(args.checkpoint, parse_sensor_size(args.input_size), args.out_dir)
    print(f"publish_default: wrote {out} (input_size {args.input_size}, from {args.checkpoint})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
