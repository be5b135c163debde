"""Benchmark: where the node's own work per window goes (no DDS), stage by stage, and a cProfile.

The node's per-window work without the transport: 100 evt3 packets of 1 ms at `--rate` decoded and
windowed (`Pipeline.feed`), the stand-in predictor (`Pipeline.process`), and every output message
built (flow, motion in depth, both visualisations, the scene-flow cloud; `msg_adapters`, rclpy
classes). CPU time (`time.thread_time`, robust to other processes' load) per window, per stage,
median over the windows after a warm-up; then the top functions by cumulative time (cProfile).

    .venv/bin/python bench/node_cost.py [--seconds 1.0] [--rate 5e6] [--top 25] [--run 3]

Packets are decoded and windowed in runs of `--run` (`Pipeline.feed_run`), as the node's decode
thread hands on the packets that wait (event_intake.py); `--run 1` feeds them one by one.

`--trajectory SCALE` instead times the `~/trajectory` message of the embedded default model run at
input_scale SCALE (1 iteration, the real-time profile's) on one window of these packets: the message at
the model's grid (the node's path) against the sensor-size layout it replaced (the trajectory upsampled
to the sensor, then packed; rebuilt here for the comparison), CPU ms (median of `--repeats`) and bytes,
and what a reader then pays for the flow at the sensor size (decode, upsample, evaluate one tau).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from node import H, W, packet_msgs, synth_packets  # noqa: E402  (bench/node.py)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--rate", type=float, default=5e6)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--trajectory", type=float, default=0.0, metavar="SCALE")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument(
        "--run", type=int, default=3, help="packets decoded together (the node's mean: ~3; 1 = one by one)"
    )
    args = ap.parse_args()
    if args.trajectory:
        trajectory_cost(args.rate, args.trajectory, args.repeats)
        return

    from emotive_stream.outputs import OUTPUTS, OutputOptions
    from emotive_stream.pipeline import Pipeline, PipelineConfig
    from emotive_stream.predictors import MeanDisplacementPredictor

    packets = synth_packets(args.rate, args.seconds)
    msgs = packet_msgs(packets)
    stages = ("decode+window", "predict", "flow", "motion_in_depth", "flow_vis", "mid_vis", "scene_flow")

    options = OutputOptions()

    def one_pass(times: dict[str, list[float]] | None) -> None:
        pipe = Pipeline(MeanDisplacementPredictor(), PipelineConfig(window_us=100_000))
        acc = 0.0
        for i in range(0, len(msgs), args.run):
            run = msgs[i : i + args.run]
            t = time.thread_time()
            jobs = pipe.feed_run(run) if len(run) > 1 else None  # the node's decode thread: runs
            if jobs is None:
                jobs = [j for m in run for j in pipe.feed(m)]
            acc += time.thread_time() - t
            for job in jobs:
                marks = [("decode+window", acc)]
                acc = 0.0
                t = time.thread_time()
                out = pipe.process(job)
                marks.append(("predict", time.thread_time() - t))
                for name in stages[2:]:  # the node's output table, as the node builds them
                    t = time.thread_time()
                    OUTPUTS[name].build(out, options, "rclpy")
                    marks.append((name, time.thread_time() - t))
                if times is not None:
                    for name, v in marks:
                        times[name].append(v)

    one_pass(None)  # warm-up: numba, imports, look-up tables
    times: dict[str, list[float]] = {k: [] for k in stages}
    one_pass(times)
    n = len(times["predict"])
    print(
        f"node work per window without DDS: {W}x{H}, {args.rate / 1e6:g} M ev/s, {n} windows, CPU ms (median)"
    )
    total = 0.0
    for k in stages:
        v = statistics.median(times[k][1:] or times[k]) * 1e3
        total += v
        print(f"  {k:16} {v:7.1f}")
    print(f"  {'total':16} {total:7.1f}")
    prof = cProfile.Profile()
    prof.enable()
    one_pass(None)
    prof.disable()
    print(f"\ncProfile, one pass ({n} windows), top {args.top} by cumulative time:")
    pstats.Stats(prof).sort_stats("cumulative").print_stats(args.top)


def trajectory_cost(rate: float, scale: float, repeats: int) -> None:
    """`~/trajectory` at the model's grid (now) against the sensor-size layout (before), same run."""
    import dataclasses

    import numpy as np
    import torch

    from emotive_stream.outputs import OUTPUTS, OutputOptions
    from emotive_stream.pipeline import Pipeline, PipelineConfig
    from emotive_stream.predictors import load_predictor
    from msg_adapters.images import image_msg
    from msg_adapters.trajectory import image_to_trajectory

    torch.set_num_threads(1)
    packets = synth_packets(rate, 0.25)  # windows [1.0, 1.1) and [1.1, 1.2) s: the second has a previous one
    pred = load_predictor("", "cpu", "fp32", streaming=False).predictor
    pipe = Pipeline(pred, PipelineConfig(window_us=100_000, iterations=1, input_scale=scale))
    jobs = []
    for msg in packet_msgs(packets):
        jobs += pipe.feed(msg)
    out = pipe.process(jobs[-1])
    motion = out.motion
    native = motion.native_trajectory  # type: ignore[union-attr]
    opts = OutputOptions()

    def fresh() -> None:  # a new motion: nothing upsampled or cached yet, as for every window
        out.motion = dataclasses.replace(motion, native_trajectory=dataclasses.replace(native))

    def old_path() -> int:  # the layout before: [H, W, 4 N + p + 3] at the sensor size
        m = out.motion
        ctrl, kn, w = m.control_points, m.knots, m.weights  # the upsampling (cached per motion)
        n, p = ctrl.shape[0], m.degree
        c = 4 * n + p + 3
        arr = np.empty((H, W, c), np.float32)
        arr[..., 0], arr[..., 1] = p, 0.1
        arr[..., 2 : 2 + 2 * n] = ctrl.reshape(2 * n, H, W).transpose(1, 2, 0)
        arr[..., 2 + 2 * n : 2 + 3 * n + p + 1] = kn.transpose(1, 2, 0)
        arr[..., c - n :] = w.transpose(1, 2, 0)
        return len(image_msg(arr, f"32FC{c}", 0, "bench", "rclpy").data)

    def new_path() -> int:  # the node's output table
        return len(OUTPUTS["trajectory"].build(out, opts, "rclpy")[0][1].data)

    rows = []
    for name, build in (("before: sensor size", old_path), ("after: model grid", new_path)):
        times, size = [], 0
        for _ in range(repeats):
            fresh()
            t = time.thread_time()
            size = build()
            times.append(time.thread_time() - t)
        rows.append((name, statistics.median(times) * 1e3, size))
    msg = OUTPUTS["trajectory"].build(out, opts, "rclpy")[0][1]
    times = []
    for _ in range(repeats):  # what the upsampling now costs a reader that wants the sensor size
        t = time.thread_time()
        image_to_trajectory(msg).flow_at(0.5)
        times.append(time.thread_time() - t)
    reader = statistics.median(times) * 1e3
    h, w = native.grid_size
    print(
        f"~/trajectory per window: default model at input_scale {scale:g} ({w}x{h} grid) of {W}x{H}, "
        f"N={native.n_ctrl}, p={native.degree}; CPU ms median of {repeats}, 1 thread"
    )
    print(f"  {'path':22} {'build ms':>9} {'bytes':>12}")
    for name, ms, size in rows:
        print(f"  {name:22} {ms:9.1f} {size:12,d}")
    print(f"  reader (after): image_to_trajectory + flow_at(0.5) at {W}x{H}: {reader:.1f} ms")


if __name__ == "__main__":
    main()
