"""Benchmark: where the node's own work per window goes (no DDS), stage by stage, and a cProfile.

The node's per-window work without the transport: 100 evt3 packets of 1 ms at `--rate` decoded and
windowed (`Pipeline.feed`), the stand-in predictor (`Pipeline.process`), and every output message
built (flow, motion in depth, both visualisations, the scene-flow cloud; `msg_adapters`, rclpy
classes). CPU time (`time.thread_time`, robust to other processes' load) per window, per stage,
median over the windows after a warm-up; then the top functions by cumulative time (cProfile).

    .venv/bin/python bench/node_cost.py [--seconds 1.0] [--rate 5e6] [--top 25]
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

from node import T0_NS, H, W, synth_packets  # noqa: E402  (bench/node.py)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--rate", type=float, default=5e6)
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args()
    from event_camera_msgs.msg import EventPacket

    from emotive_stream.outputs import OUTPUTS, OutputOptions
    from emotive_stream.pipeline import Pipeline, PipelineConfig
    from emotive_stream.predictors import MeanDisplacementPredictor
    from msg_adapters.images import header

    packets = synth_packets(args.rate, args.seconds)
    msgs = [
        EventPacket(
            header=header(T0_NS + k * 1_000_000, "bench"),
            height=H,
            width=W,
            seq=k,
            time_base=0,
            encoding="evt3",
            is_bigendian=False,
            events=data.tobytes(),
        )
        for k, (_, data) in enumerate(packets)
    ]
    stages = ("decode+window", "predict", "flow", "motion_in_depth", "flow_vis", "mid_vis", "scene_flow")

    options = OutputOptions()

    def one_pass(times: dict[str, list[float]] | None) -> None:
        pipe = Pipeline(MeanDisplacementPredictor(), PipelineConfig(window_us=100_000))
        acc = 0.0
        for m in msgs:
            t = time.thread_time()
            jobs = pipe.feed(m)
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


if __name__ == "__main__":
    main()
