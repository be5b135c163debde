"""Benchmark: the real-time profile (config/emotive_node_realtime.yaml) against the full-size default.

On one generated 480 x 640 sequence (emotive_core.data.synthetic), window after window through the
streaming predictor the node uses (`load_predictor`): per-window seconds (median, after the first
window), EPE (px) and log-mid against the exact labels, for the full-size default (torch fp32, the
model's 6 iterations, input_scale 1), the profile's settings on the torch backend and the profile itself
(its backend); then the profile's per-window time alone, with 1 and 2 threads, and with one competing
busy process (`python -c "while True: pass"`).
Ratios are against the full-size row of the same run (timings on a shared machine are noisy).

    .venv/bin/python bench/realtime.py [--samples 4] [--height 480 --width 640]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from emotive_core.data.synthetic import SceneConfig, generate_sequence
from emotive_core.metrics import epe, log_mid, mid_valid_mask
from emotive_stream import settings
from emotive_stream.predictors import load_predictor

REALTIME = Path(__file__).resolve().parents[1] / "config" / "emotive_node_realtime.yaml"


def realtime_settings() -> dict:
    """The node parameters of config/emotive_node_realtime.yaml (its `/**:` section: any node name),
    checked by the settings schema (`SettingError` naming a bad one)."""
    values = yaml.safe_load(REALTIME.read_text())["/**"]["ros__parameters"]
    settings.validate(values)
    return values


def run(
    seq, precision: str, iters: int | None, scale: float, backend: str = "torch", score: bool = True
) -> dict[str, float]:
    """Median s per window (after the first), mean EPE and log-mid (windows after the first)."""
    pred = load_predictor("", "cpu", precision, streaming=True, backend=backend).predictor
    secs, epes, mids = [], [], []
    for i in range(len(seq)):
        s = seq.sample(i)
        t0 = time.perf_counter()
        m = pred.predict(s.events_prev, s.events_curr, s.sensor_size, s.t_start_us, s.window_us, iters, scale)
        dt = time.perf_counter() - t0
        if i == 0:
            continue
        secs.append(dt)
        if score:
            epes.append(float(epe(m.flow, s.flow, s.flow_valid)))
            valid = mid_valid_mask(s.mid, s.mid_valid)
            mids.append(float(log_mid(m.motion_in_depth, s.mid, valid, clamp_pred=1e-3)))
    return {
        "s": statistics.median(secs),
        "epe": float(np.mean(epes)) if epes else float("nan"),
        "logmid": float(np.mean(mids)) if mids else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--seed", type=int, default=2000)
    ap.add_argument("--condition", default="day")
    args = ap.parse_args()
    rt = realtime_settings()
    t_gen = time.perf_counter()
    cfg = SceneConfig(height=args.height, width=args.width)
    seq = generate_sequence(cfg, args.condition, args.samples, args.seed)
    print(
        f"real-time profile vs full-size default: one generated {args.height}x{args.width} "
        f"'{args.condition}' sequence, {args.samples} windows (seed {args.seed}, generated in "
        f"{time.perf_counter() - t_gen:.0f} s); "
        f"profile {REALTIME.name}: precision {rt['precision']}, backend {rt.get('backend', 'torch')}, "
        f"iterations {rt['iterations']}, input_scale {rt['input_scale']}, num_threads {rt['num_threads']}"
    )
    iters = settings.pipeline_config(rt).predictor_iters  # iterations 0 = the model's default: None
    backend = rt.get("backend", "torch")
    rows = [
        ("full size (torch fp32, 6 it, scale 1)", "fp32", None, 1.0, "torch"),
        ("profile on torch", rt["precision"], iters, rt["input_scale"], "torch"),
        (f"profile ({backend})", rt["precision"], iters, rt["input_scale"], backend),
    ]
    torch.set_num_threads(1)
    print(
        f"{'setting':38} {'threads':>7} {'busy':>4} {'ms/window':>9} {'x full':>6} {'EPE px':>7} "
        f"{'log-mid':>7}"
    )
    base = None
    for name, prec, iters, scale, be in rows:
        r = run(seq, prec, iters, scale, be)
        base = base or r["s"]
        print(
            f"{name:38} {1:7d} {'no':>4} {r['s'] * 1e3:9.1f} {r['s'] / base:6.2f} {r['epe']:7.3f} "
            f"{r['logmid']:7.0f}",
            flush=True,
        )
    _, prec, iters, scale, be = rows[-1]
    for busy in (False, True):
        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
        try:
            for threads in (1, 2):
                torch.set_num_threads(threads)
                r = run(seq, prec, iters, scale, be, score=False)
                print(
                    f"{'profile':38} {threads:7d} {'yes' if busy else 'no':>4} {r['s'] * 1e3:9.1f} "
                    f"{r['s'] / base:6.2f}",
                    flush=True,
                )
        finally:
            if hog is not None:
                hog.kill()
                hog.wait()


if __name__ == "__main__":
    main()
