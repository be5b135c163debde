"""Continuous-time outputs: sub-step flows (WindowOutput.sub_steps) and the trajectory message."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tiny_model import TINY

from emotive_core.events import make_events
from emotive_core.model.inference import Emotive, Motion3D
from emotive_core.nurbs import uniform_knots_and_weights
from emotive_core.predictor import WindowPredictor
from emotive_core.trajectory_grid import TrajectoryGrid, TrajectoryGridError
from emotive_stream.pipeline import Job, WindowOutput
from emotive_stream.windows import Window
from msg_adapters.images import ImageFormatError, image_msg
from msg_adapters.trajectory import HEAD_CHANNELS, image_to_trajectory, trajectory_msg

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
    msg = trajectory_msg(motion.native_trajectory, DT_US, t0_ns, "cam", backend)  # type: ignore[arg-type]
    assert msg.encoding == f"32FC{4 * N + P + 6}" and (msg.height, msg.width) == (H, W)
    traj = image_to_trajectory(msg)
    assert traj.t0_ns == t0_ns and traj.window_s == pytest.approx(0.1)
    assert traj.sensor_size == (H, W) and traj.native.scale == 1.0
    for tau in (0.0, 0.3, 0.5, 1.0):
        np.testing.assert_allclose(traj.flow_at(tau), motion.flow_at(tau), atol=1e-5)
    both = traj.flow_at(np.array([0.25, 0.75]))
    np.testing.assert_allclose(both[1], motion.flow_at(0.75), atol=1e-5)
    np.testing.assert_allclose(traj.flow_at_time(t0_ns + 25_000_000), motion.flow_at(0.25), atol=1e-4)
    with pytest.raises(ValueError, match="outside the window"):
        traj.flow_at(1.5)


def test_trajectory_layout_is_documented_order() -> None:
    """Channel layout: [p, dt, scale, H, W, P_1x, P_1y, .., P_Nx, P_Ny, knots, weights] (docs)."""
    motion = make_motion(2)
    msg = trajectory_msg(motion.native_trajectory, DT_US, 0, "", "rosbags")
    arr = np.asarray(msg.data).view("<f4").reshape(H, W, -1)
    assert arr[2, 3, 0] == P and arr[2, 3, 1] == pytest.approx(0.1)
    assert tuple(arr[2, 3, 2:5]) == (1.0, H, W)
    c = HEAD_CHANNELS
    assert c == 5
    assert arr[2, 3, c + 2 * 4] == motion.control_points[4, 0, 2, 3]
    assert arr[2, 3, c + 2 * 4 + 1] == motion.control_points[4, 1, 2, 3]
    np.testing.assert_array_equal(arr[2, 3, c + 2 * N : c + 2 * N + N + P + 1], motion.knots[:, 2, 3])
    np.testing.assert_array_equal(arr[2, 3, -N:], motion.weights[:, 2, 3])
    assert torch.is_tensor(image_to_trajectory(msg).trajectory().control_points)


def _tampered(msg: object, channel: int, value: float, pixel: tuple[int, int] | None = None) -> object:
    """`msg` (rosbags) with one head channel set to `value` (at every pixel, or at `pixel`)."""
    arr = np.asarray(msg.data).view("<f4").reshape(msg.height, msg.width, -1).copy()  # type: ignore[attr-defined]
    if pixel is None:
        arr[..., channel] = value
    else:
        arr[pixel[0], pixel[1], channel] = value
    return image_msg(arr, msg.encoding, 0, "", "rosbags")  # type: ignore[attr-defined]


def test_trajectory_layout_errors_are_typed() -> None:
    grid = make_motion(4).native_trajectory
    msg = trajectory_msg(grid, DT_US, 0, "", "rosbags")
    arr = np.asarray(msg.data).view("<f4").reshape(H, W, -1)
    short = image_msg(np.ascontiguousarray(arr[..., :-1]), f"32FC{arr.shape[-1] - 1}", 0, "", "rosbags")
    with pytest.raises(ImageFormatError, match="channels do not fit"):
        image_to_trajectory(short)
    with pytest.raises(ImageFormatError, match="encoding"):
        image_to_trajectory(image_msg(arr.astype(np.float64), f"64FC{arr.shape[-1]}", 0, "", "rosbags"))
    bad = {
        "scale": [(2, 0.0), (2, 1.5), (2, 0.5), (2, float("nan"))],  # 0.5: a 6 x 7 grid is not 6 x 7 at 0.5
        "sensor": [(3, 0.0), (3, H + 0.5), (4, 3.0), (4, 100.0)],  # a grid larger than / far from the sensor
        "window": [(1, 0.0), (1, -0.1)],
        "degree": [(0, 2.5), (0, 0.0)],
    }
    for cases in bad.values():
        for channel, value in cases:
            with pytest.raises(ImageFormatError):
                image_to_trajectory(_tampered(msg, channel, value))
    with pytest.raises(ImageFormatError, match="not constant"):
        image_to_trajectory(_tampered(msg, 3, H + 1, pixel=(1, 1)))
    with pytest.raises(ImageFormatError, match="window_us"):
        trajectory_msg(grid, 0, 0, "", "rosbags")
    with pytest.raises(TrajectoryGridError):
        TrajectoryGrid(grid.control_points, grid.knots[:-1], grid.weights, P, 1.0, (H, W))
    with pytest.raises(TrajectoryGridError, match="scale"):
        TrajectoryGrid(grid.control_points, grid.knots, grid.weights, P, 0.5, (H, W))


@pytest.fixture(scope="module")
def tiny_model() -> Emotive:
    return Emotive.from_config(dict(TINY, iters=2), seed=0)


@pytest.mark.parametrize("scale", [1.0, 0.25])
def test_trajectory_message_at_the_model_grid_gives_the_full_resolution_curve(
    tiny_model: Emotive, scale: float
) -> None:
    """A real (tiny, random) model's message at its own grid: the helper's sensor-size curve equals
    `Motion3D.trajectory()` / `flow_at`; at 0.25 the message is 1/16 of the pixels."""
    size = (37, 52)
    rng = np.random.default_rng(5)
    n = 3000
    t = np.sort(rng.integers(-50_000, 50_000, n))
    ev = make_events(rng.integers(0, size[1], n), rng.integers(0, size[0], n), t, rng.integers(0, 2, n))
    motion = tiny_model.predict(
        ev[ev["t"] < 0], ev[ev["t"] >= 0], size, t_start_us=0, window_us=50_000, input_scale=scale
    )
    assert motion.scale == scale and motion.sensor_size == size
    grid = motion.native_trajectory
    want_grid = (int(np.ceil(size[0] * scale)), int(np.ceil(size[1] * scale)))
    assert grid.grid_size == want_grid
    msg = trajectory_msg(grid, 50_000, 10**18, "cam", "rosbags")
    assert (msg.height, msg.width) == want_grid
    traj = image_to_trajectory(msg)
    assert traj.sensor_size == size
    full = traj.native.upsampled()
    np.testing.assert_array_equal(full.knots, motion.knots)
    np.testing.assert_array_equal(full.weights, motion.weights)
    np.testing.assert_allclose(full.control_points, motion.control_points, rtol=0, atol=1e-5)
    taus = np.array([0.0, 0.2, 0.5, 0.9, 1.0])
    got = traj.flow_at(taus)
    assert got.shape == (len(taus), 2, *size)
    for tau, flow in zip(taus, got, strict=True):
        np.testing.assert_allclose(flow, motion.flow_at(float(tau)), rtol=0, atol=1e-5)
    np.testing.assert_allclose(got[-1], motion.flow, rtol=0, atol=1e-4)
    native = traj.flow_at(0.5, native=True)
    assert native.shape == (2, *want_grid)
    with torch.inference_mode():
        ref = grid.trajectory().at(0.5).permute(2, 0, 1).numpy()
    np.testing.assert_allclose(native, ref, rtol=0, atol=1e-6)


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
