"""Two processes over loopback DDS: `emotive-bag play` in a subprocess -> the node (here, with rclpy
executors) -> outputs received, equal to `emotive-bag process` on the same bag."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from emotive_ros.bag_convert import convert_carla
from emotive_ros.bag_process import process_bag
from emotive_ros.process_options import ProcessOptions
from emotive_stream.predictors import MeanDisplacementPredictor
from msg_adapters import images, pointcloud
from msg_adapters.bags import iter_messages, open_bag
from msg_adapters.events import stamp_to_ns

pytestmark = pytest.mark.ros
H, W = 32, 48


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """One torch thread: on a shared, oversubscribed CPU a thread pool is many times slower."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from emotive_core.data.carla import write_sequence, write_splits
    from emotive_core.data.synthetic import SceneConfig, generate_sequence

    root = tmp_path_factory.mktemp("carla")
    seq = generate_sequence(SceneConfig(height=H, width=W), "day", 6, np.random.SeedSequence([7, 0]), "s0")
    write_sequence(root, seq)
    write_splits(root, {"train": [], "val": [], "test": ["s0"]}, {})
    out = root.parent / "two_process_bag"
    convert_carla(root / "s0", out, progress=False)  # evt3, 1 ms packets (the drivers' default)
    return out


def test_play_subprocess_node_outputs(ros_context: object, bag: Path, tmp_path: Path) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image, PointCloud2

    from emotive_ros.node import EmotiveNode

    # the reference: the offline processor with the same (deterministic) predictor
    process_bag(
        bag,
        tmp_path / "ref",
        None,
        ProcessOptions(outputs=("flow",)),
        predictor=MeanDisplacementPredictor(),
        progress=False,
    )
    with open_bag(tmp_path / "ref") as r:
        expected = {
            stamp_to_ns(m.msg.header.stamp): images.image_to_flow(m.msg)
            for m in iter_messages(r, "/event_camera/emotive_node/flow")  # the live node's topic
        }
    assert len(expected) >= 4

    node = EmotiveNode(predictor=MeanDisplacementPredictor(), context=ros_context, namespace="/event_camera")
    listener = Node("listener", context=ros_context)
    got: dict[str, list] = {"flow": [], "motion_in_depth": [], "scene_flow": []}
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, depth=50)
    listener.create_subscription(Image, "/event_camera/emotive_node/flow", got["flow"].append, qos)
    listener.create_subscription(
        Image, "/event_camera/emotive_node/motion_in_depth", got["motion_in_depth"].append, qos
    )
    listener.create_subscription(
        PointCloud2, "/event_camera/emotive_node/scene_flow", got["scene_flow"].append, qos
    )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(listener)
    env = dict(os.environ)  # conftest: the loopback-only DDS profile, this process's ROS_DOMAIN_ID
    from emotive_ros.dds import LOOPBACK_PROFILE

    assert env["FASTDDS_DEFAULT_PROFILES_FILE"] == str(LOOPBACK_PROFILE)
    player = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "emotive_ros.bag_tool",
            "play",
            str(bag),
            "--rate",
            "2",
            "--wait-for-subscribers",
            "30",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 60.0
        done_at = None
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if player.poll() is not None and done_at is None:
                done_at = time.monotonic()
            if (
                done_at is not None
                and node.idle()
                and (len(got["flow"]) >= len(expected) or time.monotonic() - done_at > 5.0)
            ):
                break
        log = player.communicate(timeout=10)[0].decode(errors="replace") if player.poll() is not None else ""
        assert player.returncode == 0, log
        assert "published  /event_camera/events" in log
    finally:
        if player.poll() is None:
            player.kill()
            player.wait()
        executor.shutdown()
        node.destroy_node()
        listener.destroy_node()

    stats = node.pipeline.decoder.stats
    print(f"two-process: {len(got['flow'])} of {len(expected)} windows, seq gaps {stats.seq_gaps}")
    assert node.event_type == "event_camera_msgs/msg/EventPacket"  # detected from the graph
    stamps = [stamp_to_ns(m.header.stamp) for m in got["flow"]]
    assert stamps and set(stamps) <= set(expected)
    c = node.counters
    if stats.seq_gaps == 0 and c.dropped == c.publish_dropped == 0:  # nothing lost on the way
        assert sorted(stamps) == sorted(expected)
        for m in got["flow"]:
            np.testing.assert_array_equal(images.image_to_flow(m), expected[stamp_to_ns(m.header.stamp)])
    else:
        assert len(stamps) >= len(expected) // 2
    for m in got["flow"] + got["motion_in_depth"]:
        assert (m.height, m.width) == (H, W) and m.header.frame_id == "event_camera"
    assert {m.encoding for m in got["flow"]} == {"32FC2"}
    assert {m.encoding for m in got["motion_in_depth"]} == {"32FC1"}
    for m in got["scene_flow"]:
        pts = pointcloud.pointcloud2_to_array(m)
        assert pts.shape == (H, W) and stamp_to_ns(m.header.stamp) in expected


def test_play_start_offset_loop_and_errors(ros_context: object, bag: Path) -> None:
    import threading

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo

    from emotive_ros.bag_play import PlayError, PlayOptions, play_bag, rclpy_class
    from msg_adapters.bags import BagError

    with open_bag(bag) as r:
        t_all = [t for _, t, _ in r.messages()]
        t_info = [t for c, t, _ in r.messages() if c.topic == "/event_camera/camera_info"]
    start_s = 0.25
    expected = sum(1 for t in t_info if (t - min(t_all)) * 1e-9 >= start_s)
    assert 0 < expected < len(t_info)

    listener = Node("info_listener", context=ros_context)
    got: list = []
    listener.create_subscription(
        CameraInfo,
        "/event_camera/camera_info",
        got.append,
        QoSProfile(reliability=ReliabilityPolicy.RELIABLE, depth=100),
    )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(listener)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.02)

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        opts = PlayOptions(
            rate=0.0,
            start_s=start_s,
            loop=2,
            topics=("/event_camera/camera_info",),
            wait_for_subscribers_s=10.0,
        )
        s = play_bag(bag, opts, context=ros_context)
        assert s.passes == 2 and s.published == {"/event_camera/camera_info": 2 * expected}
        deadline = time.monotonic() + 10.0
        while len(got) < 2 * expected and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        stop.set()
        spinner.join()
        executor.shutdown()
        listener.destroy_node()
    assert len(got) == 2 * expected  # reliable: every message of both passes arrived
    stamps = [stamp_to_ns(m.header.stamp) for m in got]
    assert stamps[:expected] == stamps[expected:] == sorted(t_info)[-expected:]
    with pytest.raises(BagError, match="/nope"):
        play_bag(bag, PlayOptions(topics=("/nope",)), context=ros_context)
    with pytest.raises(PlayError, match="rate"):
        PlayOptions(rate=-1.0)
    with pytest.raises(PlayError, match="no rclpy class for nopkg/msg/Nothing"):
        rclpy_class("nopkg/Nothing")
