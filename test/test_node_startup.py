"""`emotive_node` as a user starts it: --help, bad parameters, device, RMW, namespaces, params
files, and a node that never needs the bag library (`rosbags`) nor `flow_vis`.

The console entry point runs in a subprocess (its stdout / stderr / exit code are what is
checked); events come from this process over loopback DDS (conftest's domain id).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_node import FRAME, H, Source, W

ROOT = Path(__file__).resolve().parents[1]

#: Run the entry point with `rosbags` and `flow_vis` unimportable (a meta-path blocker that
#: also reports every attempt on stderr).
BLOCKED_MAIN = textwrap.dedent(
    """
    import sys

    class Blocker:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("rosbags", "flow_vis"):
                print(f"BLOCKED IMPORT {name}", file=sys.stderr, flush=True)
                raise ImportError(f"{name} is blocked by the test")
            return None

    sys.meta_path.insert(0, Blocker())
    from emotive_ros.node_cli import main

    sys.exit(main(["emotive_node", *sys.argv[1:]]))
    """
)


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    env.update(extra)
    return env


def _node(*args: str, env: dict[str, str] | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "emotive_ros.node_cli", *args],
        env=env or _env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_help_prints_every_parameter_and_exits_0() -> None:
    from emotive_stream.settings import for_front_end

    PARAMETERS = for_front_end("node")

    r = _node("--help")
    assert r.returncode == 0, r.stderr
    for p in PARAMETERS:
        assert f"  {p.name} " in r.stdout
    assert "input_scale" in r.stdout and "'auto'" in r.stdout and "__ns:=" in r.stdout
    assert "subscribed" not in r.stdout + r.stderr  # no node was started


@pytest.mark.parametrize(
    ("arg", "name", "allowed"),
    [
        ("precision:=fp16", "precision", "'fp32', 'bf16'"),
        ("window_ms:=5000", "window_ms", "int in [1, 1000]"),
        ("input_scale:=2.0", "input_scale", "'auto' or a number in [0.125, 1]"),
        ("input_scale:=big", "input_scale", "'auto' or a number in [0.125, 1]"),
        ("device:=tpu", "device", "'auto', 'cpu', 'cuda', 'cuda:N'"),
        ("window_ms:=ten", "window_ms", "int in [1, 1000]"),
    ],
)
def test_bad_parameter_is_one_line_naming_it(arg: str, name: str, allowed: str) -> None:
    r = _node("--ros-args", "-p", arg)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert f"'{name}'" in lines[0] and allowed in lines[0] and "Traceback" not in r.stderr


def test_device_cuda_without_cuda_is_refused_at_start() -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    r = _node("--ros-args", "-p", "device:=cuda")
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "'device'" in lines[0] and "CUDA is not available" in lines[0], r.stderr


def test_missing_rmw_implementation_is_one_line() -> None:
    from emotive_ros.node_cli import missing_rmw

    assert missing_rmw({}) == ""
    assert missing_rmw({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}) == ""  # the one installed here
    r = _node(env=_env(RMW_IMPLEMENTATION="rmw_cyclonedds_cpp"), timeout=60)
    assert r.returncode == 1, r.stdout + r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "RMW_IMPLEMENTATION=rmw_cyclonedds_cpp is not installed" in lines[0]
    assert "rmw_fastrtps_cpp" in lines[0]  # what is installed instead


def _wait_log(proc: subprocess.Popen, log: Path, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and text not in log.read_text():
        assert proc.poll() is None, log.read_text()
        time.sleep(0.1)
    assert text in log.read_text(), log.read_text()


def test_namespaced_node_reads_params_file_subscribes_relative_topic_without_rosbags_flow_vis(
    ros_context: Any, tmp_path: Path
) -> None:
    """`-r __ns:=/cam1 --params-file F` (key `/**:`): the node reads F (window 10 ms, frame id,
    stride 2), reads /cam1/events, publishes every output under /cam1/emotive_node/ and never
    imports rosbags or flow_vis (both blocked). The real default model runs (1 iteration)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from emotive_ros.node import EVENT_QOS
    from emotive_ros.output_publishers import OUTPUT_QOS, message_class
    from emotive_stream.outputs import OUTPUTS
    from msg_adapters.images import image_to_flow
    from msg_adapters.pointcloud import pointcloud2_to_array

    params = tmp_path / "params.yaml"
    params.write_text(
        textwrap.dedent(
            """
            /**:
              ros__parameters:
                window_ms: 10
                device: cpu
                iterations: 1
                scene_flow_stride: 2
                scene_flow_frame_id: cam1_optical
                flow_vis_max_flow: 8.0
                queue_size: 8
            """
        )
    )
    log = tmp_path / "node.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-c",
                BLOCKED_MAIN,
                "--ros-args",
                "-r",
                "__ns:=/cam1",
                "--params-file",
                str(params),
            ],
            env=_env(),
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    helper = rclpy.create_node("startup_helper", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(helper)
    try:
        _wait_log(proc, log, "DEPTH-NORMALISED", 90)  # the node is up, waiting for the event topic
        source = Source("evt3")
        pub = helper.create_publisher(source.msg_type, "/cam1/events", EVENT_QOS)
        got: dict[str, list] = {name: [] for name in OUTPUTS}
        for name, output in OUTPUTS.items():
            cls = message_class(output.msg_type)
            helper.create_subscription(cls, f"/cam1/emotive_node/{name}", got[name].append, OUTPUT_QOS)

        def spin_until(cond: Any, timeout: float) -> bool:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and not cond():
                assert proc.poll() is None, log.read_text()
                executor.spin_once(timeout_sec=0.05)
            return cond()

        assert spin_until(
            lambda: (
                pub.get_subscription_count() > 0
                and all(helper.count_publishers(f"/cam1/emotive_node/{n}") for n in OUTPUTS)
            ),
            30,
        )
        time.sleep(0.5)  # let the node see the subscribers
        assert "subscribed to /cam1/events (event_camera_msgs/msg/EventPacket" in log.read_text()
        for k in range(45):
            pub.publish(source.message(k))
            executor.spin_once(timeout_sec=0.002)
        assert spin_until(lambda: all(got.values()), 120), {k: len(v) for k, v in got.items()}
    finally:
        executor.shutdown()
        helper.destroy_node()
        proc.terminate()
        proc.wait(timeout=30)
    text = log.read_text()
    assert "BLOCKED IMPORT" not in text and "Traceback" not in text, text
    assert "input_scale" in text and f"sensor {H}x{W}" in text  # says what it chose
    stamps = sorted(m.header.stamp.nanosec + m.header.stamp.sec * 10**9 for m in got["flow"])
    if len(stamps) > 1:
        assert (np.diff(stamps) % 10_000_000 == 0).all()  # 10 ms windows from the params file
    assert image_to_flow(got["flow"][0]).shape == (2, H, W)
    cloud = got["scene_flow"][0]
    assert cloud.header.frame_id == "cam1_optical" and (cloud.height, cloud.width) == (H // 2, W // 2)
    assert pointcloud2_to_array(cloud).shape == (H // 2, W // 2)
    assert got["flow_vis"][0].header.frame_id == FRAME and got["flow_vis"][0].encoding == "bgr8"
