"""`make demo` / `python -m emotive_ros.demo --out DIR` / `emotive-demo`: EMoTive live on ROS 2, end to end.

1. generate a short synthetic sequence (CarlaEvent3D layout, small resolution),
2. convert it to an mcap rosbag2 (evt3 EventPackets, CameraInfo, GT flow / M / depth),
3. start the node (`python -m emotive_ros.node`) and the player (`emotive-bag play`) as two
   processes over loopback-only DDS (`emotive_ros.dds`: a Fast DDS profile on 127.0.0.1, a private
   `ROS_DOMAIN_ID`), and record the node's outputs to a bag in this process,
4. write PNGs (flow colour wheel, motion in depth, scene-flow bird's-eye view; prediction beside
   GT) and a metrics table against the ground truth.

Children are killed on error, timeout or Ctrl-C; their logs are kept in DIR/logs.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from emotive_core.errors import EmotiveError

__all__ = ["DemoError", "bev_figure", "main", "run_demo"]

NODE_NAME = "emotive_node"
CAMERA_NS = "/event_camera"  # the node runs in the camera's namespace (reads <ns>/events)
NODE_FULL = f"{CAMERA_NS}/{NODE_NAME}"  # its outputs: <ns>/emotive_node/flow, ...
#: The outputs recorded (all of `emotive_stream.outputs.OUTPUTS` but the per-pixel trajectory).
RECORDED = ("flow", "motion_in_depth", "scene_flow", "flow_vis", "mid_vis")


class DemoError(EmotiveError):
    """A demo step failed (the message says which, and where its log is)."""


def _log(msg: str) -> None:
    print(f"[demo] {msg}", file=sys.stderr, flush=True)


def _tail(path: Path, n: int = 25) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return "(no log)"
    return "\n".join(lines[-n:])


class _Child:
    """A subprocess with its output in a log file; stopped with SIGINT, then SIGKILL."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str], log: Path) -> None:
        self.name, self.log = name, log
        self._fh = open(log, "wb")  # noqa: SIM115  (closed in stop)
        self.proc = subprocess.Popen(
            cmd, env=env, stdout=self._fh, stderr=subprocess.STDOUT, start_new_session=True
        )

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 10.0) -> int | None:
        if self.alive():
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
                self.proc.wait(timeout=timeout_s)
            except (subprocess.TimeoutExpired, ProcessLookupError):
                try:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.proc.wait(timeout=5.0)
        self._fh.close()
        return self.proc.returncode


# ------------------------------------------------------------------------- steps
def _generate(root: Path, height: int, width: int, samples: int, seed: int, condition: str) -> Path:
    from emotive_core.data.carla import split_sequences, write_sequence, write_splits
    from emotive_core.data.synthetic import SceneConfig, generate_sequence

    if root.exists():
        shutil.rmtree(root)
    cfg = SceneConfig(height=height, width=width)
    seq = generate_sequence(cfg, condition, samples, np.random.SeedSequence([seed, 0]), name="seq_0000")
    folder = write_sequence(root, seq)
    splits = split_sequences([seq.name], (0.0, 0.0, 1.0))
    write_splits(root, splits, {"seed": seed, "height": height, "width": width, "samples_per_seq": samples})
    _log(f"generated {seq.name}: {width}x{height}, {samples} windows, {seq.events.size} events ({condition})")
    return folder


def _read_outputs(bag: Path) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray], dict[str, str]]:
    """Recorded flow and M by header stamp, and the last diagnostics key/values of the node."""
    from msg_adapters import images
    from msg_adapters.bags import iter_messages, list_topics, open_bag
    from msg_adapters.events import stamp_to_ns

    names = {t.name for t in list_topics(bag)}
    flows: dict[int, np.ndarray] = {}
    mids: dict[int, np.ndarray] = {}
    diag: dict[str, str] = {}
    with open_bag(bag) as reader:
        if f"{NODE_FULL}/flow" in names:
            for m in iter_messages(reader, f"{NODE_FULL}/flow"):
                flows[stamp_to_ns(m.msg.header.stamp)] = images.image_to_flow(m.msg)
        if f"{NODE_FULL}/motion_in_depth" in names:
            for m in iter_messages(reader, f"{NODE_FULL}/motion_in_depth"):
                mids[stamp_to_ns(m.msg.header.stamp)] = images.image_to_motion_in_depth(m.msg)
        if "/diagnostics" in names:
            for m in iter_messages(reader, "/diagnostics"):
                for st in m.msg.status:
                    if st.name.startswith(NODE_NAME):
                        diag = {kv.key: kv.value for kv in st.values}
    return flows, mids, diag


def _evaluate(
    input_bag: Path, flows: dict[int, np.ndarray], mids: dict[int, np.ndarray], K: np.ndarray
) -> Any:
    """The node's outputs scored against the input bag's GT (`GtEvaluator`, pairs kept for figures)."""
    from emotive_ros.bag_convert import gt_topics
    from emotive_stream.gt_matching import GtEvaluator
    from msg_adapters import images
    from msg_adapters.bags import iter_messages, open_bag
    from msg_adapters.events import stamp_to_ns

    ev = GtEvaluator(keep_pairs=1000)
    with open_bag(input_bag) as reader:
        for kind, topic in gt_topics().items():
            for m in iter_messages(reader, topic):
                arr = images.image_to_flow(m.msg) if kind == "flow" else images.image_to_numpy(m.msg)
                ev.add_gt(kind, stamp_to_ns(m.msg.header.stamp), arr)
    for stamp in sorted(flows):
        if stamp in mids:
            ev.add_prediction(stamp, 100_000, flows[stamp], mids[stamp], None, K)
    return ev


def bev_figure(
    path: Path,
    K: np.ndarray,
    depth: np.ndarray,
    pred: np.ndarray,
    gt: np.ndarray,
    valid: np.ndarray,
    step: int = 4,
) -> None:
    """Bird's-eye view (X right, Z forward, metres) of the points at the window start with their
    scene flow over the window as arrows; prediction beside GT. `pred`, `gt`: `[3, H, W]` m."""
    from matplotlib.figure import Figure

    from emotive_core.scene_flow import backproject
    from emotive_core.viz import save_figure

    pos = backproject(np.where(valid, depth, 0.0), K).numpy()
    sel = np.zeros_like(valid)
    sel[::step, ::step] = True
    sel &= valid
    if not sel.any():
        raise DemoError("scene-flow view: no pixel with valid depth and motion in depth")
    # the near scene (the backdrop is hundreds of metres away): Z up to 40 m, or the nearer half
    zmax = min(40.0, float(np.percentile(pos[2][sel], 50)) * 2.0)
    sel &= pos[2] <= zmax
    if not sel.any():
        raise DemoError("scene-flow view: no valid point within the plotted depth range")
    x, z = pos[0][sel], pos[2][sel]
    fig = Figure(figsize=(10, 5))
    axes = fig.subplots(1, 2)
    xlim = (float(x.min()) - 1.0, float(x.max()) + 1.0)
    key_m = arrow_key_length(np.hypot(gt[0][sel], gt[2][sel]))
    for ax, sf, title in (
        (axes[0], pred, "scene flow: prediction"),
        (axes[1], gt, "scene flow: ground truth"),
    ):
        ax.scatter(x, z, s=2, c="0.6")
        arrows = ax.quiver(
            x, z, sf[0][sel], sf[2][sel], angles="xy", scale_units="xy", scale=1.0, width=0.003, color="C3"
        )
        # the arrows are drawn to the axes' scale (1 m of displacement = 1 m on the plot): the key says so
        ax.quiverkey(arrows, 0.6, 0.95, key_m, f"{key_m:g} m per window", labelpos="E", coordinates="axes")
        ax.set_title(title)
        ax.set_xlabel("X (m, right)")
        ax.set_xlim(*xlim)
        ax.set_ylim(0, zmax)
        ax.set_aspect("equal", adjustable="box")
    axes[0].set_ylabel("Z (m, forward)")
    fig.suptitle("bird's-eye view: points at the window start, displacement over the window")
    fig.tight_layout()
    save_figure(fig, path)


def arrow_key_length(lengths: np.ndarray) -> float:
    """A round arrow length (m) for the bird's-eye key: 1, 2 or 5 x 10^k near the 90th percentile."""
    finite = lengths[np.isfinite(lengths) & (lengths > 0)]
    ref = float(np.percentile(finite, 90)) if finite.size else 1.0
    k = np.floor(np.log10(ref))
    return float(min((m * 10.0**k for m in (1, 2, 5, 10)), key=lambda c: abs(np.log(c / ref))))


def _pictures(out: Path, pair: dict[str, Any], K: np.ndarray) -> list[Path]:
    """Prediction beside GT of one `GtEvaluator` pair: flow, M and, where the window was scored in
    3D, the bird's-eye view of the scored scene flow (`score_window`'s, on its pixels)."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    from emotive_core.viz import flow_to_rgb, mid_to_rgb, save_figure

    written = []
    gt_flow = pair["gt_flow"]
    fvalid = np.isfinite(gt_flow).all(axis=0)
    g = np.where(fvalid, gt_flow, 0.0)
    # colour-wheel radius: the 95th percentile of the GT magnitude (a few pixels near the camera move far)
    scale = max(float(np.percentile(np.linalg.norm(g, axis=0)[fvalid], 95)) if fvalid.any() else 0.0, 1.0)
    t_s = pair["stamp_ns"] * 1e-9

    def side_by_side(
        path: Path, left: np.ndarray, right: np.ndarray, titles: tuple[str, str], sup: str, key: Any
    ) -> None:
        """Two pictures and, right of them, `key(fig, ax)`: the colour key."""
        fig = Figure(figsize=(11, 3.6))
        axes = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1, 1, 0.45]})
        for ax, img, title in zip(axes[:2], (left, right), titles, strict=True):
            ax.imshow(img)
            ax.set_title(title)
            ax.set_xticks([])
            ax.set_yticks([])
        key(fig, axes[2])
        fig.suptitle(sup)
        fig.tight_layout()
        save_figure(fig, path)
        written.append(path)

    def wheel_key(fig: Any, ax: Any) -> None:
        """The colour wheel itself: the colour of every flow vector up to the radius `scale` px."""
        r = np.linspace(-1.2 * scale, 1.2 * scale, 121)
        u, v = np.meshgrid(r, r)
        ax.imshow(flow_to_rgb(np.stack([u, v]), scale), extent=(r[0], r[-1], r[-1], r[0]))
        ax.add_patch(Circle((0, 0), scale, fill=False, lw=0.8, color="0.3"))
        ax.set_title(f"key: flow (u, v), radius {scale:.1f} px", fontsize=9)
        ax.set_xlabel("u (px, right)")
        ax.set_ylabel("v (px, down)")

    def mid_key(fig: Any, ax: Any) -> None:
        """Colour bar of M (log scale, saturating at M = 1/2 and 2 as the pictures do)."""
        limit = float(np.log(2.0))
        bar = fig.colorbar(ScalarMappable(Normalize(-limit, limit), cmap="RdBu_r"), ax=ax, fraction=0.5)
        ticks = np.log([0.5, 1 / np.sqrt(2), 1.0, np.sqrt(2), 2.0])
        bar.set_ticks(ticks, labels=["0.5", "0.71", "1", "1.41", "2"])
        bar.set_label("M = Z1 / Z0  (< 1 approaching, > 1 receding)")
        ax.axis("off")

    side_by_side(
        out / "flow.png",
        flow_to_rgb(pair["flow"], scale),
        flow_to_rgb(gt_flow, scale, fvalid),
        ("prediction", f"ground truth (wheel radius {scale:.1f} px)"),
        f"optical flow, window ending at {t_s:.2f} s",
        wheel_key,
    )
    if pair["gt_mid"] is not None:
        mvalid = pair["mid_valid"]
        side_by_side(
            out / "motion_in_depth.png",
            mid_to_rgb(pair["mid"]),
            mid_to_rgb(pair["gt_mid"], valid=mvalid),
            ("prediction", "ground truth"),
            "motion in depth Z1/Z0 (ln M in +-ln 2; red receding, blue approaching)",
            mid_key,
        )
        if pair.get("scene_flow") is not None:
            sf_pred, sf_gt = pair["scene_flow"]
            valid = pair["scene_valid"]
            z = np.where(valid, pair["depth"], 0.0)
            bev_figure(out / "scene_flow_bev.png", K, z, sf_pred, sf_gt, valid)
            written.append(out / "scene_flow_bev.png")
    return written


# ------------------------------------------------------------------------- the demo
def run_demo(
    out: Path,
    *,
    height: int = 96,
    width: int = 128,
    samples: int = 20,
    seed: int = 2026,
    condition: str = "day",
    rate: float = 0.5,
    packet_us: int = 1000,
    iterations: int = 6,
    input_scale: float | str = "auto",
    checkpoint: str = "",
    domain_id: int | None = None,
    timeout_s: float = 480.0,
) -> dict[str, Path]:
    """Run every step; returns what was written (name -> path)."""
    import rclpy
    import yaml
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from emotive_ros.bag_convert import ConvertOptions, convert_carla
    from emotive_ros.bag_record import record
    from emotive_ros.topic_names import output_topics
    from emotive_stream.outputs import OUTPUTS
    from emotive_stream.report import metrics_markdown, write_report

    t_start = time.monotonic()
    deadline = t_start + timeout_s
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    written: dict[str, Path] = {}

    # 1-2: data and bag
    seq_dir = _generate(out / "dataset", height, width, samples, seed, condition)
    input_bag = out / "input_bag"
    conv = convert_carla(seq_dir, input_bag, ConvertOptions(packet_us=packet_us), force=True, progress=False)
    _log(f"converted to {input_bag}: {conv.packets} evt3 packets, {conv.gt_windows} GT windows")
    written["input bag"] = input_bag
    K = np.asarray(yaml.safe_load((seq_dir / "calib.yaml").read_text())["K"], dtype=np.float64)

    # 3: node + player in two processes, recorder here
    from emotive_ros.dds import loopback_env

    env = loopback_env(domain_id=domain_id if domain_id is not None else 102 + os.getpid() % 100)
    env["PYTHONUNBUFFERED"] = "1"
    # torch threads of the node: half the cores (the player and the recorder need CPU too); an
    # oversubscribed torch thread pool is many times slower than one thread
    env.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 2) // 2)))
    os.environ.update({k: v for k, v in env.items() if k.startswith(("ROS_", "RMW_", "FAST"))})
    for key in ("ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY"):
        os.environ.pop(key, None)
    node_cmd = [
        sys.executable,
        "-m",
        "emotive_ros.node",
        "--ros-args",
        "-r",
        f"__ns:={CAMERA_NS}",
        "-p",
        f"iterations:={iterations}",
        "-p",
        f"input_scale:={input_scale}",
        "-p",
        "device:=cpu",
        "-p",
        "queue_size:=4",
    ]
    if checkpoint:
        node_cmd += ["-p", f"checkpoint:={checkpoint}"]
    play_cmd = [
        sys.executable,
        "-m",
        "emotive_ros.bag_tool",
        "play",
        str(input_bag),
        "--rate",
        str(rate),
        "--wait-for-subscribers",
        "60",
        "--wait-for-node",
        NODE_FULL,
    ]
    out_bag = out / "output_bag"
    topics = {t: OUTPUTS[name].msg_type for name, t in output_topics(NODE_NAME, RECORDED, CAMERA_NS).items()}
    topics["/diagnostics"] = "diagnostic_msgs/msg/DiagnosticArray"
    children: list[_Child] = []
    ctx = Context()
    rclpy.init(context=ctx)
    rec_node = Node("emotive_demo_recorder", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(rec_node)
    stop_spin = threading.Event()

    def spin() -> None:
        while not stop_spin.is_set() and ctx.ok():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, name="demo_recorder_spin", daemon=True)
    spinner.start()
    try:
        with record(out_bag, rec_node, topics, overwrite=True) as rec:
            _log(
                f"starting the node (ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, loopback), log {logs / 'node.log'}"
            )
            node = _Child("node", node_cmd, env, logs / "node.log")
            children.append(node)
            while not rec.publishers_ready():
                if not node.alive():
                    raise DemoError(f"the node exited (code {node.proc.returncode}):\n{_tail(node.log)}")
                if time.monotonic() > min(deadline, t_start + timeout_s / 2):
                    raise DemoError(
                        f"the node's outputs did not appear in time; log {node.log}:\n{_tail(node.log)}"
                    )
                time.sleep(0.2)
            _log(f"node is up; playing the bag at {rate} x real time, log {logs / 'play.log'}")
            player = _Child("player", play_cmd, env, logs / "play.log")
            children.append(player)
            while player.alive():
                if time.monotonic() > deadline:
                    raise DemoError(f"timeout after {timeout_s:.0f} s while playing; log {player.log}")
                if not node.alive():
                    raise DemoError(
                        f"the node died while playing (code {node.proc.returncode}):\n{_tail(node.log)}"
                    )
                time.sleep(0.2)
            if player.proc.returncode != 0:
                raise DemoError(f"the player failed (code {player.proc.returncode}):\n{_tail(player.log)}")
            # let the node finish the queued windows: wait until no output arrived for 3 s
            flow_topic = f"{NODE_FULL}/flow"
            quiet_since = time.monotonic()
            last = -1
            while time.monotonic() - quiet_since < 3.0 and time.monotonic() < deadline:
                n = rec.counts[flow_topic]
                if n != last:
                    last, quiet_since = n, time.monotonic()
                time.sleep(0.2)
            time.sleep(1.2)  # one more diagnostics message
            counts = dict(rec.counts)
    finally:
        for c in reversed(children):
            c.stop()
        stop_spin.set()
        spinner.join(timeout=5.0)
        executor.shutdown()
        rec_node.destroy_node()
        if ctx.ok():
            rclpy.shutdown(context=ctx)
    written["output bag"] = out_bag
    written["logs"] = logs
    if counts.get(f"{NODE_FULL}/flow", 0) == 0:
        raise DemoError(
            f"the node published no output (recorded: {counts}); node log {logs / 'node.log'}:\n"
            f"{_tail(logs / 'node.log')}"
        )
    _log("recorded " + ", ".join(f"{t}: {n}" for t, n in counts.items()))

    # 4: metrics and pictures
    flows, mids, diag = _read_outputs(out_bag)
    ev = _evaluate(input_bag, flows, mids, K)
    rep = ev.report()
    random_init = "RANDOM INIT" in diag.get("model", "") or (not checkpoint and _default_is_random())
    rep.update(
        {
            "input": str(input_bag),
            "output": str(out_bag),
            "model": diag.get("model", checkpoint or "default"),
            "random_init": bool(random_init),
            "node_diagnostics": diag,
            "recorded": counts,
        }
    )
    json_path, md_path = out / "metrics.json", out / "metrics.md"
    write_report(rep, json_path, md_path)
    written["metrics (markdown)"] = md_path
    written["metrics (json)"] = json_path
    if ev.pairs:
        pair = ev.pairs[len(ev.pairs) // 2]
        for p in _pictures(out, pair, K):
            written[p.stem] = p
    else:
        _log("no output matched a GT window: no pictures")
    print(metrics_markdown(rep, "EMoTive demo metrics"))
    dropped = diag.get("windows_dropped", "?")
    print(
        f"node: {diag.get('windows_published', '?')} windows published, {dropped} dropped (queue full), "
        f"{diag.get('windows_publish_dropped', '?')} dropped before publishing, "
        f"inference {diag.get('inference_latency_mean_ms', '?')} ms mean"
    )
    for name, path in written.items():
        print(f"{name:<20} {path}")
    print(f"total {time.monotonic() - t_start:.0f} s")
    return written


def _default_is_random() -> bool:
    from emotive_core.model import inference

    find = getattr(inference, "default_checkpoint", None)
    return find is None or find() is None


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point `emotive-demo` (`python -m emotive_ros.demo`)."""
    p = argparse.ArgumentParser(
        prog="emotive-demo", description="EMoTive on ROS 2, end to end (see module doc)"
    )
    p.add_argument(
        "--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo; remade)"
    )
    p.add_argument("--height", type=int, default=96)
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--samples", type=int, default=20, help="100 ms windows of the synthetic sequence")
    p.add_argument(
        "--seed", type=int, default=2026, help="sequence seed (the default model trained on seed 0)"
    )
    p.add_argument("--condition", default="day")
    p.add_argument("--rate", type=float, default=0.5, help="playback speed (lower if windows are dropped)")
    p.add_argument("--packet-us", type=int, default=1000, help="sensor time per EventPacket (drivers: ~1000)")
    p.add_argument(
        "--iterations", type=int, default=6, help="GRU iterations of the node (default 6, as in the paper)"
    )
    p.add_argument(
        "--input-scale",
        default="auto",
        help="model input scale 0.125..1 (< 1: faster), or auto: the checkpoint's training size (default)",
    )
    p.add_argument("--checkpoint", default="", help="model checkpoint (default: the embedded model)")
    p.add_argument(
        "--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: private, from the pid)"
    )
    p.add_argument("--timeout", type=float, default=480.0, help="give up after this many seconds")
    args = p.parse_args(argv)
    try:
        run_demo(
            args.out,
            height=args.height,
            width=args.width,
            samples=args.samples,
            seed=args.seed,
            condition=args.condition,
            rate=args.rate,
            packet_us=args.packet_us,
            iterations=args.iterations,
            input_scale=args.input_scale,
            checkpoint=args.checkpoint,
            domain_id=args.domain_id,
            timeout_s=args.timeout,
        )
    except (EmotiveError, FileExistsError) as err:
        print(f"emotive-demo: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("emotive-demo: interrupted; children stopped", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
