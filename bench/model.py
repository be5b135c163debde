"""Forward time and peak memory of the EMoTive variants next to an E-RAFT-sized reference.

One fresh subprocess per (config, size) (clean allocator and oneDNN primitive cache; round-robin in one
process thrashed the primitive cache and timed its rebuilds). Time: median of `--repeats` forwards
(batch 1, `inference_mode`, final iteration only) after `--warmup` forwards; network only (event
representations excluded). Ratio = time / reference time at the same size and precision; `x fp32` = time /
the same config's fp32 time (bf16: `EmotiveNet.set_precision("bf16")`, convolutions in bfloat16).
Memory: `ru_maxrss` after the forwards minus `ru_maxrss` before the first one (model and inputs built);
on CUDA `max_memory_allocated`.
Streaming rows (`NAME+stream`): the per-window cost of `StreamingEmotive` (emotive_core.model.streaming):
the previous window's feature map given (one feature-encoder pass), `--stream-iters` iterations (default:
the config's). `default` is the embedded default model's config (emotive_core/weights/default.pt).
On a shared machine run it when it is quiet: other processes' load inflates every row.

    .venv/bin/python bench/model.py [--device cuda] [--threads 2] [--repeats 5] [--precisions fp32 bf16]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

CONFIGS = ("emotive", "emotive+stream", "uniform", "spatial", "eraft_reference")
REFERENCE = "eraft_reference"
SIZES = ((480, 640), (320, 960))
PAPER = "paper (A6000, 320x960): EMoTive 40 ms, E-RAFT 49 ms (0.82x)"


def _setup(name: str, h: int, w: int, device: str, precision: str = "fp32"):
    import torch

    from emotive_core.model import EmotiveNet, load_config

    torch.manual_seed(0)
    if name == "default":
        from emotive_core.model.config import ModelConfig
        from emotive_core.model.inference import default_checkpoint, read_checkpoint

        cfg = ModelConfig.from_dict(read_checkpoint(default_checkpoint())["config"])
    else:
        cfg = load_config(name)
    net = EmotiveNet(cfg).eval().to(device).set_precision(precision)
    g = torch.Generator().manual_seed(0)
    batch = {
        "voxel_prev": torch.randn(1, cfg.num_bins, h, w, generator=g),
        "voxel_curr": torch.randn(1, cfg.num_bins, h, w, generator=g),
        "kymo_x": torch.randn(1, cfg.kymo_bins, w, generator=g),
        "kymo_y": torch.randn(1, cfg.kymo_bins, h, generator=g),
        "density": torch.rand(1, cfg.num_anchors, -(-h // 8), -(-w // 8), generator=g) * 100,
    }
    return cfg, net, {k: v.to(device) for k, v in batch.items()}


def _sync(device: str) -> None:
    import torch

    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _worker(
    name: str,
    h: int,
    w: int,
    device: str,
    warmup: int,
    repeats: int,
    precision: str,
    stream_iters: int | None,
) -> dict:
    import resource
    import statistics
    import time

    import torch

    from emotive_core.model import count_parameters

    base, _, mode = name.partition("+")
    cfg, net, batch = _setup(base, h, w, device, precision)
    stream = mode == "stream"
    iters = (stream_iters or cfg.iters) if stream else cfg.iters
    fmap = None
    if stream:  # the previous window's features, as StreamingEmotive keeps them
        with torch.inference_mode():
            fmap = net.refine(batch, 1, all_outputs=False)[1].fmap
    rss0 = resource.getrusage(
        resource.RUSAGE_SELF
    ).ru_maxrss  # KiB on Linux = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    times = []
    with torch.inference_mode():
        for i in range(warmup + repeats):
            if device.startswith("cuda") and i == warmup:
                torch.cuda.reset_peak_memory_stats()
            _sync(device)
            t0 = time.perf_counter()
            net.refine(batch, iters, all_outputs=False, fmap_prev=fmap)
            _sync(device)
            if i >= warmup:
                times.append(time.perf_counter() - t0)
    if device.startswith("cuda"):
        peak = torch.cuda.max_memory_allocated() / 2**20
    else:
        peak = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024
    return {
        "config": name,
        "variant": cfg.variant,
        "size": f"{h}x{w}",
        "precision": precision,
        "params": count_parameters(net),
        "iters": iters,
        "levels": cfg.corr_levels,
        "bins": cfg.num_bins,
        "median_s": statistics.median(times),
        "min_s": min(times),
        "peak_mib": peak,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default 2)")
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS))
    ap.add_argument("--sizes", nargs="+", default=[f"{h}x{w}" for h, w in SIZES])
    ap.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    ap.add_argument("--stream-iters", type=int, default=None, help="iterations of the +stream rows")
    ap.add_argument("--worker", nargs=4, metavar=("CONFIG", "H", "W", "PRECISION"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    if args.worker:
        name, h, w, prec = args.worker
        row = _worker(name, int(h), int(w), args.device, args.warmup, args.repeats, prec, args.stream_iters)
        print(json.dumps(row))
        return 0
    configs = list(dict.fromkeys([*args.configs, REFERENCE]))
    rows = []
    jobs = [(size, prec, name) for size in args.sizes for prec in args.precisions for name in configs]
    for size, prec, name in jobs:
        h, w = (int(v) for v in size.split("x"))
        cmd = [
            sys.executable,
            str(Path(__file__).resolve()),
            "--worker",
            name,
            str(h),
            str(w),
            prec,
            "--device",
            args.device,
            "--threads",
            str(args.threads),
            "--warmup",
            str(args.warmup),
            "--repeats",
            str(args.repeats),
            *(["--stream-iters", str(args.stream_iters)] if args.stream_iters else []),
        ]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
    mem = "cuda max_memory_allocated" if args.device.startswith("cuda") else "ru_maxrss delta (subprocess)"
    print(
        f"device {args.device}; torch.set_num_threads({args.threads}); batch 1; median of {args.repeats} "
        f"forwards after {args.warmup} warm-up; memory: {mem}"
    )
    print(
        f"{'config':<16}{'size':<9}{'prec':<6}{'params':>10}{'it':>4}{'lvl':>4}{'bins':>5}{'median s':>10}"
        f"{'min s':>8}{'peak MiB':>10}{'x ref':>7}{'x fp32':>8}"
    )
    index = {(r["config"], r["size"], r["precision"]): r for r in rows}
    for row in rows:
        ref = index[(REFERENCE, row["size"], row["precision"])]
        fp32 = index.get((row["config"], row["size"], "fp32"))
        vs32 = f"{row['median_s'] / fp32['median_s']:>8.2f}" if fp32 else f"{'-':>8}"
        print(
            f"{row['config']:<16}{row['size']:<9}{row['precision']:<6}{row['params']:>10,}{row['iters']:>4}"
            f"{row['levels']:>4}{row['bins']:>5}{row['median_s']:>10.3f}{row['min_s']:>8.3f}{row['peak_mib']:>10.0f}"
            f"{row['median_s'] / ref['median_s']:>7.2f}{vs32}"
        )
    print(PAPER)
    return 0


if __name__ == "__main__":
    sys.exit(main())
