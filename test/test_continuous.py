"""Continuous-time outputs: sub-step flows (WindowOutput.sub_steps) and the trajectory message."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from emotive_core.model.inference import Motion3D
from emotive_core.nurbs import uniform_knots_and_weights
from emotive_core.predictor import WindowPredictor
from emotive_stream.pipeline import Job, WindowOutput
from emotive_stream.windows import Window
from msg_adapters.trajectory import image_to_trajectory, trajectory_msg

H, W, N, P = 6, 7, 5, 3
DT_US = 100_000
T_END_NS = 1_700_000_000_123_456_789


def make_motion(seed: int = 0) -> Motion3D:
    """A random rational curve per pixel (non-uniform weights, clamped uniform knots)."""
    rng = np.random.default_rng(seed)
    ctrl = rng.normal(0, 4, (N, 2, H, W)).astype(np.float32)
    ctrl[0] = 0.0
    knots, _, keys = uniform_knots_and_weights((H, W), N, P, 6)
    weights = rng.uniform(0.5, 2.0, (N, H, W)).astype(np.float32)
    mid = rng.uniform(0.8, 1.2, (H, W)).astype(np.float32)
    return Motion3D.from_arrays(
        flow=ctrl[-1].copy(),
        motion_in_depth=mid,
        control_points=ctrl,
        knots=knots.permute(2, 0, 1).numpy().astype(np.float32),
        weights=weights,
        key_times=keys.permute(2, 0, 1).numpy().astype(np.float32),
        degree=P,
        t_start_us=900_000,
        window_us=DT_US,
    )


def make_output(motion: Motion3D | None) -> WindowOutput:
    win = Window(0, 0, 900_000, 1_000_000, np.zeros(0), np.zeros(1))
    job = Job(win, T_END_NS, "cam", (H, W), None, None, 0)
    flow = motion.flow if motion is not None else np.full((2, H, W), 3.0, np.float32)
    mid = motion.motion_in_depth if motion is not None else np.full((H, W), 1.5, np.float32)
    return WindowOutput(job, flow, mid, False, 0.0, motion)


@pytest.mark.parametrize("k", [1, 3, 4])
def test_sub_step_flows_equal_flow_at(k: int) -> None:
    motion = make_motion()
    steps = make_output(motion).sub_steps(k)
    assert len(steps) == k
    t0_ns = T_END_NS - DT_US * 1000
    for j, (stamp, flow, mid) in enumerate(steps, start=1):
        assert stamp == t0_ns + j * DT_US * 1000 // k
        np.testing.assert_allclose(flow, motion.flow_at(j / k), atol=1e-5)
        # Z linear in time: M(tau) = 1 + tau (M(1) - 1)
        np.testing.assert_allclose(mid, 1.0 + (j / k) * (motion.motion_in_depth - 1.0), rtol=1e-6)
    assert steps[-1][0] == T_END_NS
    np.testing.assert_array_equal(steps[-1][1], motion.flow)
    np.testing.assert_array_equal(steps[-1][2], motion.motion_in_depth)


def test_sub_steps_without_a_trajectory_are_linear() -> None:
    steps = make_output(None).sub_steps(2)
    np.testing.assert_allclose(steps[0][1], 1.5)
    np.testing.assert_allclose(steps[0][2], 1.25)


@pytest.mark.parametrize("backend", ["rosbags", "rclpy"])
def test_trajectory_message_round_trips(backend: str) -> None:
    motion = make_motion(1)
    t0_ns = 1_700_000_000_000_000_000
    msg = trajectory_msg(
        motion.control_points,
        motion.knots,
        motion.weights,
        P,
        DT_US,
        t0_ns,
        "cam",
        backend,  # type: ignore[arg-type]
    )
    assert msg.encoding == f"32FC{4 * N + P + 3}" and (msg.height, msg.width) == (H, W)
    traj = image_to_trajectory(msg)
    assert traj.t0_ns == t0_ns and traj.window_s == pytest.approx(0.1)
    for tau in (0.0, 0.3, 0.5, 1.0):
        np.testing.assert_allclose(traj.flow_at(tau), motion.flow_at(tau), atol=1e-5)
    both = traj.flow_at(np.array([0.25, 0.75]))
    np.testing.assert_allclose(both[1], motion.flow_at(0.75), atol=1e-5)
    np.testing.assert_allclose(traj.flow_at_time(t0_ns + 25_000_000), motion.flow_at(0.25), atol=1e-4)
    with pytest.raises(ValueError, match="outside the window"):
        traj.flow_at(1.5)


def test_trajectory_layout_is_documented_order() -> None:
    """Channel layout: [p, dt, P_1x, P_1y, .., P_Nx, P_Ny, knots, weights] (docs)."""
    motion = make_motion(2)
    msg = trajectory_msg(motion.control_points, motion.knots, motion.weights, P, DT_US, 0, "", "rosbags")
    arr = np.asarray(msg.data).view("<f4").reshape(H, W, -1)
    assert arr[2, 3, 0] == P and arr[2, 3, 1] == pytest.approx(0.1)
    assert arr[2, 3, 2 + 2 * 4] == motion.control_points[4, 0, 2, 3]
    assert arr[2, 3, 2 + 2 * 4 + 1] == motion.control_points[4, 1, 2, 3]
    np.testing.assert_array_equal(arr[2, 3, 2 + 2 * N : 2 + 2 * N + N + P + 1], motion.knots[:, 2, 3])
    np.testing.assert_array_equal(arr[2, 3, -N:], motion.weights[:, 2, 3])
    assert torch.is_tensor(image_to_trajectory(msg).trajectory.control_points)


@pytest.mark.ros
def test_node_publishes_sub_steps_and_the_trajectory(ros_context: object) -> None:
    """The node with sub_steps 3: three flows per window at t0 + j dt / 3, and a trajectory message
    whose helper gives the same flows (the node's worker publishes; a helper node receives)."""
    import time

    import rclpy
    from event_camera_msgs.msg import EventPacket
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Image

    from emotive_core.events import EVENT_DTYPE
    from emotive_ros.node import EmotiveNode
    from msg_adapters.images import header, image_to_flow
    from msg_adapters.mono import encode_mono

    motion = make_motion(3)

    class Fixed(WindowPredictor):
        def predict_window(self, *args: object, **kw: object) -> Motion3D:
            return motion

    node = EmotiveNode(
        predictor=Fixed(),
        context=ros_context,
        parameter_overrides=[
            Parameter("window_ms", value=10),
            Parameter("event_type", value="event_camera_msgs/msg/EventPacket"),
            Parameter("sub_steps", value=3),
        ],
    )
    helper = rclpy.create_node("sub_step_helper", context=ros_context)
    got: dict[str, list] = {"flow": [], "trajectory": []}
    for name in got:
        helper.create_subscription(Image, f"/emotive_node/{name}", got[name].append, 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(helper)
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not all(node._pubs[n].get_subscription_count() for n in got):
            ex.spin_once(timeout_sec=0.05)
        for k in range(35):  # 1 ms packets: windows [10, 20) and [20, 30) ms complete
            ev = np.zeros(H, EVENT_DTYPE)
            ev["t"] = 1_000_000 + k * 1000 + np.arange(H)
            ev["x"], ev["y"] = 3, np.arange(H)
            data, base = encode_mono(ev)
            node._on_events(
                EventPacket(
                    header=header(10**18 + k * 10**6, "cam"),
                    height=H,
                    width=W,
                    seq=k,
                    time_base=base,
                    encoding="mono",
                    is_bigendian=False,
                    events=np.asarray(data, np.uint8).tobytes(),
                )
            )
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and (len(got["flow"]) < 6 or len(got["trajectory"]) < 2):
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()
        helper.destroy_node()
        node.destroy_node()
    assert len(got["flow"]) == 6 and len(got["trajectory"]) == 2
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got["flow"]]
    dt_ns = 10 * 10**6
    t0 = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got["trajectory"]]
    assert stamps == [t + j * dt_ns // 3 for t in t0 for j in (1, 2, 3)]
    traj = image_to_trajectory(got["trajectory"][0])
    for j, msg in enumerate(got["flow"][:3], start=1):
        np.testing.assert_allclose(image_to_flow(msg), traj.flow_at(j / 3), atol=1e-5)
        np.testing.assert_allclose(image_to_flow(msg), motion.flow_at(j / 3), atol=1e-5)
