"""Benchmark: emotive_node end to end at 480x640, 5 M events/s in 1 ms packets, every output subscribed.

Synthetic evt3 EventPackets of 1 ms are published in real time (packet k at start + k ms) over
loopback DDS to an EmotiveNode in this process, by a harness in another process (as a camera driver
would be) that also subscribes to every output topic (as RViz would) and records when each flow
arrives, so that the harness's Python work does not share the node's GIL. Rows, in one run:
- `stand-in`: the `MeanDisplacementPredictor` (the node's own cost: decode, windowing, messages);
- `default full`: the embedded default model as the node loads it, with the node's defaults (fp32,
  6 iterations, input_scale auto: 0.2 at 480x640 for the 96x128 model);
- `realtime`: the same model with config/emotive_node_realtime.yaml;
each alone and with one competing busy process (`python -c "while True: pass"`).
Measured per row:
- windows: completed by the windower, published, dropped from the full predict queue (drop) and
  from the full publish queue (pdrop); lost packets (never taken by the node);
- latency: the last packet of a window published -> its flow received (median, max); the window is
  known complete only when the next packet (>= its end) arrives: +1 ms built in;
- node CPU: CPU seconds of the node's own threads (executor, predict, publish, decode) per window (ms) and
  as a share of one core; RSS: the process's resident memory at the end of the row (MiB);
- RTF: sensor span / arrival span of the published flows (1.0 = outputs as fast as sensor time);
- bare: `predict` on one window of the same rate, called directly (median), for the model rows.
Timings on a shared machine are noisy: compare rows of one run; node CPU per window is the most
robust figure (it counts only the node's threads).

    .venv/bin/python bench/node.py [--seconds 3] [--rows stand-in default realtime] [--no-busy]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

from emotive_ros.dds import apply_loopback  # noqa: E402

# loopback-only DDS whatever the caller's environment says (no wider range, no peers)
apply_loopback(domain_id=int(os.environ.get("ROS_DOMAIN_ID", 101 + os.getpid() % 100)))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from emotive_core.events import EVENT_DTYPE  # noqa: E402
from emotive_core.predictor import WindowPredictor  # noqa: E402

H, W = 480, 640
WINDOW_MS = 100
T_FIRST_US = 1_000_000
T0_NS = 1_700_000_000 * 1_000_000_000


def synth_packets(rate_hz: float, seconds: float, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """(events, evt3 bytes) per 1 ms packet: uniform pixels, sorted times, the first at T_FIRST_US."""
    from emotive_core.recordings.evt3_words import encode_evt3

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


def packet_msgs(packets: list[tuple[np.ndarray, np.ndarray]]) -> list[object]:
    """rclpy evt3 `EventPacket`s of `synth_packets`, packet k stamped at T0_NS + k ms."""
    from event_camera_msgs.msg import EventPacket

    from msg_adapters.images import header

    return [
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


def _thread_cpu_s(tid: int) -> float:
    """CPU seconds (user + system) of thread `tid` of this process, from /proc."""
    try:
        fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _harness(conn, rate: float, seconds: float, skip: tuple[str, ...]) -> None:
    """The other process: a camera driver publishing `synth_packets` in real time and a consumer
    subscribed to every output (as a driver and RViz would be), so that their Python work does
    not share the node's GIL. Protocol on `conn`: send "ready" once matched with the node, wait for
    "go", publish, send the send times; wait for "stop", send {stamp_ns: arrival (time.monotonic)}."""
    import rclpy
    from event_camera_msgs.msg import EventPacket
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from emotive_ros.node import EVENT_QOS
    from emotive_ros.output_publishers import OUTPUT_QOS, message_class
    from emotive_stream.outputs import OUTPUTS

    packets = synth_packets(rate, seconds)
    rclpy.init()
    helper = rclpy.create_node("bench_harness")
    pub = helper.create_publisher(EventPacket, "/event_camera/events", EVENT_QOS)
    arrivals: dict[int, float] = {}

    def on_flow(msg: Image) -> None:
        arrivals[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = time.monotonic()

    subs = [helper.create_subscription(Image, "/event_camera/emotive_node/flow", on_flow, OUTPUT_QOS)]
    for name, output in OUTPUTS.items():  # every output subscribed but `skip`
        if name != "flow" and name not in skip:
            cls = message_class(output.msg_type)
            subs.append(
                helper.create_subscription(
                    cls, f"/event_camera/emotive_node/{name}", lambda m: None, OUTPUT_QOS
                )
            )
    executor = SingleThreadedExecutor()
    executor.add_node(helper)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    msgs = packet_msgs(packets)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not (
        pub.get_subscription_count() and subs[0].get_publisher_count()
    ):
        time.sleep(0.01)
    conn.send("ready")
    conn.recv()  # "go"
    sent = [0.0] * len(msgs)
    start = time.monotonic()
    for k, msg in enumerate(msgs):
        delay = start + k * 1e-3 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        pub.publish(msg)
        sent[k] = time.monotonic()
    conn.send(sent)
    conn.recv()  # "stop"
    conn.send(dict(arrivals))
    executor.shutdown()
    helper.destroy_node()
    rclpy.shutdown()


def run_node(
    predictor, rate: float, seconds: float, params: dict, skip: tuple[str, ...] = ()
) -> dict[str, float]:
    """Run an EmotiveNode here against `_harness` in another process; return the row's measurements."""
    import multiprocessing as mp

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from emotive_ros.node import EmotiveNode

    ctx = Context()
    rclpy.init(context=ctx)
    overrides = [
        Parameter("window_ms", value=WINDOW_MS),
        Parameter("event_type", value="event_camera_msgs/msg/EventPacket"),
        *(Parameter(k, value=v) for k, v in params.items()),
    ]
    node = EmotiveNode(
        predictor=predictor, context=ctx, parameter_overrides=overrides, namespace="/event_camera"
    )
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    conn, child_conn = mp.Pipe()
    harness = mp.get_context("spawn").Process(
        target=_harness, args=(child_conn, rate, seconds, skip), daemon=True
    )
    harness.start()
    if not conn.poll(120):
        raise RuntimeError("bench harness did not match the node within 120 s")
    conn.recv()  # "ready"
    threads = (spinner, node.worker.thread, node.stream.publisher.thread, node.intake.thread)
    node_tids = [t.native_id for t in threads if t.native_id]
    cpu0 = {t: _thread_cpu_s(t) for t in node_tids}
    start = time.monotonic()
    conn.send("go")
    sent = conn.recv()
    n_packets = len(sent)
    publish_wall = sent[-1] - start
    # drain: until the node has taken every packet (or none arrived for 1 s) and both stages are idle
    deadline = time.monotonic() + 60
    last, last_change = -1, time.monotonic()
    while time.monotonic() < deadline:
        got = node.pipeline.decoder.stats.packets
        if got != last:
            last, last_change = got, time.monotonic()
        if (got >= n_packets or time.monotonic() - last_change > 1.0) and node.idle():
            break
        time.sleep(0.02)
    time.sleep(0.2)  # the last outputs in flight
    received_packets = node.pipeline.decoder.stats.packets
    per_thread = [_thread_cpu_s(t) - cpu0[t] for t in node_tids]  # executor, predict, publish, decode
    cpu = sum(per_thread)
    total_wall = time.monotonic() - start
    conn.send("stop")
    arrivals: dict[int, float] = conn.recv()
    harness.join(timeout=30)
    lat = []
    for stamp, t_arr in arrivals.items():
        t_end_us = T_FIRST_US + (stamp - T0_NS) // 1000
        last_pkt = (t_end_us - T_FIRST_US) // 1000 - 1
        if 0 <= last_pkt < len(sent):
            lat.append(t_arr - sent[last_pkt])
    c = node.counters
    stamps = sorted(arrivals)
    span_arrival = arrivals[stamps[-1]] - arrivals[stamps[0]] if len(stamps) > 1 else 0.0
    row = dict(
        input_rtf=n_packets * 1e-3 / publish_wall,
        completed=c.queued,
        published=c.published,
        dropped=c.dropped,
        publish_dropped=c.publish_dropped,
        lat_med=statistics.median(lat) if lat else float("nan"),
        lat_max=max(lat) if lat else float("nan"),
        rtf=((stamps[-1] - stamps[0]) * 1e-9 / span_arrival) if span_arrival > 0 else float("nan"),
        lost_packets=n_packets - received_packets,
        cpu_per_window=cpu / max(c.queued, 1),
        split=[v / max(c.queued, 1) for v in per_thread],
        cpu_share=cpu / total_wall,
        rss=_rss_mib(),
    )
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    spinner.join(timeout=5)
    return row


REALTIME = Path(__file__).resolve().parents[1] / "config" / "emotive_node_realtime.yaml"


def realtime_params() -> dict:
    """The node parameters of the real-time profile (config/emotive_node_realtime.yaml)."""
    from realtime import realtime_settings  # bench/realtime.py

    return realtime_settings()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="sensor seconds per row")
    ap.add_argument("--rate", type=float, default=5e6, help="events per second")
    ap.add_argument("--rows", nargs="+", default=["stand-in", "default", "realtime"])
    ap.add_argument("--no-busy", action="store_true", help="skip the rows with a competing busy process")
    ap.add_argument(
        "--skip",
        nargs="*",
        default=[],
        metavar="OUTPUT",
        help="outputs nobody subscribes to (e.g. trajectory)",
    )
    args = ap.parse_args()
    torch.set_num_threads(2)  # the default model rows: the node's own default (num_threads 0 = per core)

    from emotive_stream import settings
    from emotive_stream.pipeline import Pipeline
    from emotive_stream.predictors import MeanDisplacementPredictor, load_model

    rt = realtime_params()
    rows = {
        "stand-in": ("stand-in", lambda: MeanDisplacementPredictor(), {}),
        "default": ("default full", None, {}),
        "realtime": ("realtime", None, rt),
    }
    packets = synth_packets(args.rate, args.seconds)
    run_node(MeanDisplacementPredictor(), args.rate, 0.3, {})  # warm-up: numba, imports, DDS discovery
    print(
        f"emotive_node benchmark: {W}x{H}, {WINDOW_MS} ms windows, 1 ms evt3 packets, "
        f"{args.rate / 1e6:g} M ev/s, {args.seconds:g} s per row, every output subscribed"
        f"{' but ' + ', '.join(args.skip) if args.skip else ''}; "
        f"realtime = {REALTIME.name} {rt}"
    )
    head = (
        f"{'row':14} {'busy':>4} {'windows':>7} {'publ':>4} {'drop':>4} {'pdrop':>5} {'lost':>4} "
        f"{'lat med':>8} {'lat max':>8} {'RTF':>5} {'CPU/win':>8} {'exec/pred/pub/dec':>17} {'CPU':>5} "
        f"{'RSS MiB':>7} "
        f"{'bare':>7}"
    )
    print(head)
    print("-" * len(head))
    for key in args.rows:
        name, make, params = rows[key]
        bare = float("nan")
        if make is None:  # the model rows: the node loads the model itself, as deployed
            loaded = load_model(settings.model_args({**params, "device": "cpu"}))  # the schema's checks
            cfg = settings.pipeline_config(params, loaded.input_size)
            scale = Pipeline(loaded.predictor, cfg).input_scale_for((H, W))  # auto: as the node picks it
            bare = bare_forward_s(_WithIters(loaded.predictor, cfg.predictor_iters, scale), packets, 1)
        for busy in (False, True) if not args.no_busy else (False,):
            hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
            try:
                r = run_node(
                    make() if make is not None else None, args.rate, args.seconds, params, tuple(args.skip)
                )
            finally:
                if hog is not None:
                    hog.kill()
                    hog.wait()
            print(
                f"{name:14} {'yes' if busy else 'no':>4} {r['completed']:7d} {r['published']:4d} "
                f"{r['dropped']:4d} {r['publish_dropped']:5d} {r['lost_packets']:4d} "
                f"{r['lat_med'] * 1e3:6.0f}ms "
                f"{r['lat_max'] * 1e3:6.0f}ms {r['rtf']:5.2f} {r['cpu_per_window'] * 1e3:6.1f}ms "
                f"{'/'.join(f'{v * 1e3:.0f}' for v in r['split']):>17} "
                f"{r['cpu_share'] * 100:4.0f}% {r['rss']:7.0f} "
                f"{bare * 1e3:5.0f}ms",
                flush=True,
            )
        torch.set_num_threads(2)
    print(
        "lat: last packet of a window published -> flow received (harness process, monotonic clock); "
        "RTF: sensor span / arrival span\n"
        "CPU/win: CPU time of the node's threads per completed window, split exec/pred/pub/dec ms\n"
        "(executor: timers, parameters; predict: the model; publish: messages, publishing; decode:\n"
        "packet takes, decode, windowing); CPU: their share of one core; lost: best-effort packets the\n"
        "node never took; pdrop: predicted windows dropped before publishing;\n"
        "bare: predict() alone, one window"
    )


class _WithIters(WindowPredictor):
    """predict_window() with a fixed iteration count and input scale (as the node passes them)."""

    def __init__(self, predictor, iters: int | None, input_scale: float = 1.0) -> None:
        self.predictor, self.iters, self.input_scale = predictor, iters, input_scale

    def predict_window(self, window, sensor_size, iters=None, input_scale=1.0):
        return self.predictor.predict_window(window, sensor_size, self.iters, self.input_scale)


if __name__ == "__main__":
    main()
