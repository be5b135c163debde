"""Benchmark: emotive_node end to end at 480x640, 1 and 5 M events/s, next to the bare model.

Synthetic evt3 EventPackets of 1 ms are published in real time (packet k at start + k ms) over
loopback DDS to an in-process EmotiveNode; a subscriber in the same process records when each
output arrives. Measured per row:
- input RTF: sensor seconds published / wall seconds it took (1.0 = the publisher kept up);
- windows: completed by the windower, published, dropped from the full queue;
- end-to-end latency: the last packet of a window published -> its flow received (median, max);
  the window is known complete only when the next packet (>= its end) arrives: +1 ms built in;
- bare forward: `predict` on a window of the same rate, called directly (median after warm-up);
- node overhead = e2e median - bare forward median (decode, windowing, queueing, messages, DDS);
- sustained RTF = window length / (mean time per published window): >= 1 keeps up without drops.
Predictors: the `MeanDisplacementPredictor` stand-in (overhead only) and the EMoTive model
(random init unless a checkpoint is embedded; the weights do not change the timing).

    .venv/bin/python bench/node.py [--seconds 3] [--threads 2] [--iters 6]
"""

from __future__ import annotations

import argparse
import os
import statistics
import threading
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from emotive_core.events import EVENT_DTYPE  # noqa: E402

H, W = 480, 640
WINDOW_MS = 100
T_FIRST_US = 1_000_000
T0_NS = 1_700_000_000 * 1_000_000_000


def synth_packets(rate_hz: float, seconds: float, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """(events, evt3 bytes) per 1 ms packet: uniform pixels, sorted times, the first at T_FIRST_US."""
    from msg_adapters.evt3 import encode_evt3

    rng = np.random.default_rng(seed)
    n = int(rate_hz / 1000)
    state = None
    out = []
    for k in range(int(seconds * 1000)):
        ev = np.zeros(n, EVENT_DTYPE)
        ev["x"] = rng.integers(0, W, n)
        ev["y"] = rng.integers(0, H, n)
        ev["t"] = np.sort(rng.integers(0, 1000, n)) + T_FIRST_US + k * 1000
        ev["t"][0] = T_FIRST_US + k * 1000
        ev["p"] = rng.integers(0, 2, n)
        data, state = encode_evt3(ev, state)
        out.append((ev, np.asarray(data, np.uint8)))
    return out


def bare_forward_s(predictor, packets, runs: int) -> float:
    """Median seconds of predict() on the first two windows' events (one warm-up call)."""
    per = WINDOW_MS
    prev = np.concatenate([p[0] for p in packets[:per]])
    curr = np.concatenate([p[0] for p in packets[per : 2 * per]])
    kw = dict(t_start_us=T_FIRST_US + WINDOW_MS * 1000, window_us=WINDOW_MS * 1000)
    predictor.predict(prev, curr, (H, W), **kw)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        predictor.predict(prev, curr, (H, W), **kw)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run_node(predictor, packets, iters: int | None) -> dict[str, float]:
    """Publish `packets` in real time to an EmotiveNode; return the row's measurements."""
    import rclpy
    from event_camera_msgs.msg import EventPacket
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Image, PointCloud2

    from emotive_ros.node import EVENT_QOS, OUTPUT_QOS, EmotiveNode
    from msg_adapters.images import header

    ctx = Context()
    rclpy.init(context=ctx)
    params = [
        Parameter("window_ms", value=WINDOW_MS),
        Parameter("event_type", value="event_camera_msgs/msg/EventPacket"),
        Parameter("iterations", value=iters or 0),
    ]
    node = EmotiveNode(
        predictor=predictor, context=ctx, parameter_overrides=params, namespace="/event_camera"
    )
    helper = rclpy.create_node("bench_helper", context=ctx)
    pub = helper.create_publisher(EventPacket, "/event_camera/events", EVENT_QOS)
    arrivals: dict[int, float] = {}

    def on_flow(msg: Image) -> None:
        arrivals[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = time.perf_counter()

    helper.create_subscription(Image, "/event_camera/emotive_node/flow", on_flow, OUTPUT_QOS)
    helper.create_subscription(
        Image, "/event_camera/emotive_node/motion_in_depth", lambda m: None, OUTPUT_QOS
    )
    helper.create_subscription(
        PointCloud2, "/event_camera/emotive_node/scene_flow", lambda m: None, OUTPUT_QOS
    )
    # the node and the measuring subscriber spin on separate executors (threads), so that receiving
    # ~11 MB of outputs per window does not delay the node's event callbacks
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    helper_executor = SingleThreadedExecutor(context=ctx)
    helper_executor.add_node(helper)
    spinners = [threading.Thread(target=e.spin, daemon=True) for e in (executor, helper_executor)]
    for t in spinners:
        t.start()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not (
        pub.get_subscription_count() and all(node._pubs[n].get_subscription_count() for n in ("flow",))
    ):
        time.sleep(0.01)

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
    sent = [0.0] * len(msgs)
    start = time.perf_counter()
    for k, msg in enumerate(msgs):
        delay = start + k * 1e-3 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        pub.publish(msg)
        sent[k] = time.perf_counter()
    publish_wall = time.perf_counter() - start
    # drain: until the node has taken every packet (or none arrived for 1 s) and the worker is idle
    deadline = time.monotonic() + 60
    last, last_change = -1, time.monotonic()
    while time.monotonic() < deadline:
        got = node.pipeline.decoder.stats.packets
        if got != last:
            last, last_change = got, time.monotonic()
        if (got >= len(msgs) or time.monotonic() - last_change > 1.0) and node.idle():
            break
        time.sleep(0.02)
    received_packets = node.pipeline.decoder.stats.packets
    total_wall = time.perf_counter() - start
    lat = []
    for stamp, t_arr in arrivals.items():
        t_end_us = T_FIRST_US + (stamp - T0_NS) // 1000
        last_pkt = (t_end_us - T_FIRST_US) // 1000 - 1
        if 0 <= last_pkt < len(sent):
            lat.append(t_arr - sent[last_pkt])
    c = node.counters
    row = dict(
        input_rtf=len(msgs) * 1e-3 / publish_wall,
        completed=c.queued,
        published=c.published,
        dropped=c.dropped,
        lat_med=statistics.median(lat) if lat else float("nan"),
        lat_max=max(lat) if lat else float("nan"),
        node_mean=(c.latency_total_s / c.published) if c.published else float("nan"),
        sustained_rtf=(c.published * WINDOW_MS * 1e-3) / total_wall if c.published else 0.0,
        lost_packets=len(msgs) - received_packets,
    )
    executor.shutdown()
    helper_executor.shutdown()
    node.destroy_node()
    helper.destroy_node()
    rclpy.shutdown(context=ctx)
    for t in spinners:
        t.join(timeout=5)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="sensor seconds per row")
    ap.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    ap.add_argument("--iters", type=int, default=6, help="GRU iterations of the model")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--no-model", action="store_true", help="only the stand-in predictor")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from emotive_ros.pipeline import MeanDisplacementPredictor, load_predictor

    predictors = [("stand-in (mean shift)", MeanDisplacementPredictor(), None, 5)]
    if not args.no_model:
        model = load_predictor("", args.device)
        name = "EMoTive" + (" (random init)" if model.random_init else "")
        predictors.append((name, model.predictor, args.iters, 1))
    print(
        f"emotive_node benchmark: {W}x{H}, {WINDOW_MS} ms windows, 1 ms evt3 packets, "
        f"{args.seconds:g} s per row, torch threads {args.threads}, device {args.device}, "
        f"model iterations {args.iters}, outputs subscribed: flow, motion_in_depth, scene_flow"
    )
    head = (
        f"{'predictor':24} {'Mev/s':>5} {'in RTF':>6} {'windows':>7} {'publ':>4} {'drop':>4} "
        f"{'e2e med':>8} {'e2e max':>8} {'bare fwd':>8} {'overhead':>8} {'sust RTF':>8} {'lost pkts':>9}"
    )
    print(head)
    print("-" * len(head))
    for rate in (1e6, 5e6):
        packets = synth_packets(rate, args.seconds)
        for name, predictor, iters, runs in predictors:
            if iters is not None:
                bare = bare_forward_s(_WithIters(predictor, iters), packets, runs)
            else:
                bare = bare_forward_s(predictor, packets, runs)
            r = run_node(predictor, packets, iters)
            print(
                f"{name:24} {rate / 1e6:5.0f} {r['input_rtf']:6.2f} {r['completed']:7d} {r['published']:4d} "
                f"{r['dropped']:4d} {r['lat_med'] * 1e3:6.0f}ms {r['lat_max'] * 1e3:6.0f}ms "
                f"{bare * 1e3:6.0f}ms {(r['lat_med'] - bare) * 1e3:6.0f}ms {r['sustained_rtf']:8.2f} "
                f"{r['lost_packets']:9d}",
                flush=True,
            )
    print(
        "e2e: last packet of a window published -> flow received (same process); "
        "overhead = e2e med - bare fwd\n"
        "sust RTF: published windows x window / wall time (1.0 = every window processed in real time)\n"
        "lost pkts: best-effort packets the node never received (its executor fell behind)"
    )


class _WithIters:
    """predict() with a fixed iteration count (as the node passes it)."""

    def __init__(self, predictor, iters: int) -> None:
        self.predictor, self.iters = predictor, iters

    def predict(self, *args, **kw):
        return self.predictor.predict(*args, iters=self.iters, **kw)


if __name__ == "__main__":
    main()
