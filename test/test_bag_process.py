"""`emotive-bag process`: outputs equal the pipeline fed the same packets, one output per window on
the real evt3 recording, ROS 1 input, and a metrics report checked against numpy on the GT files."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from emotive_core.data.h5events import EventsH5
from emotive_core.predictor import WindowPredictor
from emotive_ros.bag_convert import convert_carla
from emotive_ros.bag_process import process_bag
from emotive_ros.bag_tool import main as bag_main
from emotive_ros.process_options import ProcessError, ProcessOptions
from emotive_stream.pipeline import Pipeline, PipelineConfig
from emotive_stream.predictors import load_predictor
from emotive_stream.report import report_paths
from emotive_stream.windows import Window
from msg_adapters import images, pointcloud
from msg_adapters.bags import iter_messages, open_bag
from msg_adapters.events import PacketDecoder, stamp_to_ns
from msg_adapters.pointcloud import SCENE_FLOW_DTYPE

H, W, N_SAMPLES, DT = 32, 48, 5, 100_000


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """One torch thread: on a shared, oversubscribed CPU a thread pool is many times slower."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def carla(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(sequence folder, converted bag)."""
    from emotive_core.data.carla import write_sequence, write_splits
    from emotive_core.data.synthetic import SceneConfig, generate_sequence

    root = tmp_path_factory.mktemp("carla")
    seq = generate_sequence(
        SceneConfig(height=H, width=W), "day", N_SAMPLES, np.random.SeedSequence([5, 0]), "s0"
    )
    write_sequence(root, seq)
    write_splits(root, {"train": [], "val": [], "test": ["s0"]}, {})
    bag = root.parent / (root.name + "_bag")
    convert_carla(root / "s0", bag, progress=False)
    return root / "s0", bag


def _outputs(bag: Path, node: str = "/event_camera/emotive_node") -> dict[str, list[tuple[int, int, object]]]:
    """output name -> [(bag time, header stamp, msg)] of the node's topics `NODE/name`."""
    out: dict[str, list] = {}
    with open_bag(bag) as r:
        for name in ("flow", "motion_in_depth", "scene_flow"):
            topic = f"{node}/{name}"
            if any(c.topic == topic for c in r.connections):
                out[name] = [
                    (m.timestamp_ns, stamp_to_ns(m.msg.header.stamp), m.msg) for m in iter_messages(r, topic)
                ]
    return out


class _Motion:
    def __init__(self, flow: np.ndarray, mid: np.ndarray) -> None:
        self.flow, self.motion_in_depth = flow, mid


class ZeroPredictor(WindowPredictor):
    """Flow 0, motion in depth 1 everywhere."""

    def predict_window(
        self, window: Window, sensor_size: tuple[int, int], iters: int | None = None, input_scale: float = 1.0
    ) -> _Motion:
        h, w = sensor_size
        return _Motion(np.zeros((2, h, w), np.float32), np.ones((h, w), np.float32))


class OraclePredictor(WindowPredictor):
    """The GT of the CarlaEvent3D window nearest to the requested one."""

    def __init__(self, seq_dir: Path) -> None:
        self.ts = np.loadtxt(seq_dir / "timestamps.txt", delimiter=",", dtype=np.int64, ndmin=2)
        self.seq_dir = seq_dir

    def predict_window(
        self, window: Window, sensor_size: tuple[int, int], iters: int | None = None, input_scale: float = 1.0
    ) -> _Motion:
        i = int(np.argmin(np.abs(self.ts[:, 0] - window.t_start_us)))
        z = np.load(self.seq_dir / "gt" / f"{i:06d}.npz")
        return _Motion(z["flow"].copy(), np.where(z["mid_valid"], z["mid"], 1.0).astype(np.float32))


def test_process_equals_the_pipeline_and_is_deterministic(carla: tuple[Path, Path], tmp_path: Path) -> None:
    _, bag = carla
    model = load_predictor("", "cpu").predictor
    cfg = PipelineConfig(iterations=1, input_scale=0.5)
    s1 = process_bag(bag, tmp_path / "a", cfg, predictor=model, progress=False)
    s2 = process_bag(bag, tmp_path / "b", cfg, predictor=model, progress=False)
    a, b = _outputs(tmp_path / "a"), _outputs(tmp_path / "b")
    # reference: the pipeline fed the packets directly (CameraInfo -> intrinsics, as the node does)
    pipe = Pipeline(model, cfg)
    ref = []
    with open_bag(bag) as r:
        conns = [c for c in r.connections if c.topic in ("/event_camera/events", "/event_camera/camera_info")]
        for conn, _, raw in r.messages(connections=conns):
            msg = r.deserialize(raw, conn.msgtype)
            if conn.topic == "/event_camera/camera_info":
                assert pipe.set_camera_info(msg)
                continue
            ref += [pipe.process(job) for job in pipe.feed(msg)]
    assert len(ref) >= N_SAMPLES - 2 and s1.windows == len(ref) == s2.windows
    for name in ("flow", "motion_in_depth", "scene_flow"):
        assert len(a[name]) == len(ref)
        for (t_bag, stamp, msg), res, (_, _, msg_b) in zip(a[name], ref, b[name], strict=True):
            assert t_bag == stamp == res.job.stamp_ns
            assert msg.header.frame_id == "event_camera"
            assert bytes(msg.data) == bytes(msg_b.data)  # deterministic
            if name == "flow":
                assert msg.encoding == "32FC2"
                np.testing.assert_array_equal(images.image_to_flow(msg), res.flow)
            elif name == "motion_in_depth":
                assert msg.encoding == "32FC1"
                np.testing.assert_array_equal(images.image_to_motion_in_depth(msg), res.motion_in_depth)
            else:
                pts = pointcloud.pointcloud2_to_array(msg)
                assert pts.shape == (H, W)
                # no depth topic: depth-normalised, velocity fields marked as the node marks them
                assert pts.dtype.names == ("x", "y", "z", "vx_over_z", "vy_over_z", "vz_over_z")
                for f, ref_f in zip(pts.dtype.names, SCENE_FLOW_DTYPE.names, strict=True):
                    np.testing.assert_array_equal(pts[f], res.scene_flow_points()[ref_f])


def _expected_windows(events: np.ndarray, dt: int = DT) -> list[tuple[int, int]]:
    """Windows [t_f + k dt, t_f + (k + 1) dt), k >= 1, that hold events and are closed by a later
    event (a slow reference loop, independent of emotive_stream.windows)."""
    t = np.sort(events["t"])
    t_f, t_l = int(t[0]), int(t[-1])
    out = []
    k = 1
    while t_f + (k + 1) * dt <= t_l:
        a, b = t_f + k * dt, t_f + (k + 1) * dt
        if np.any((t >= a) & (t < b)):
            out.append((a, b))
        k += 1
    return out


def test_real_evt3_recording_one_output_per_window(real_data: Path, tmp_path: Path) -> None:
    bag = real_data / "event_camera_codecs" / "test_data_evt3_trigger"
    cfg = PipelineConfig(iterations=1, input_scale=0.125)
    s = process_bag(bag, tmp_path / "out", cfg, ProcessOptions(outputs=("flow",)), progress=False)
    assert s.random_init == (s.model == "random initialisation")
    dec = PacketDecoder()
    with open_bag(bag) as r:
        events = np.concatenate([dec.decode(m.msg) for m in iter_messages(r, "/event_camera/events")])
    assert events.size == 82_469  # the recording's documented CD event count
    windows = _expected_windows(events)
    assert len(windows) >= 9  # 1.25 s of sensor time
    out = _outputs(tmp_path / "out")["flow"]
    assert [st for _, st, _ in out] == [dec.to_ros_time_ns(b) for _, b in windows]
    for _, _, msg in out:
        assert (msg.height, msg.width, msg.encoding) == (720, 1280, "32FC2")
        assert np.isfinite(images.image_to_flow(msg)).all()
    assert s.report is None  # no GT topics in this bag


def test_ros1_bag_input_gives_the_same_outputs(carla: tuple[Path, Path], tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer as Writer1

    from msg_adapters.typestore import get_typestore

    _, bag = carla
    store = get_typestore()
    ros1 = tmp_path / "in.bag"
    with open_bag(bag) as r, Writer1(ros1) as w:
        conns = {}
        for c in r.connections:
            if c.topic in ("/event_camera/events", "/event_camera/camera_info"):
                conns[c.topic] = w.add_connection(c.topic, c.msgtype, typestore=store)
        for conn, t, raw in r.messages(connections=[c for c in r.connections if c.topic in conns]):
            msg = r.deserialize(raw, conn.msgtype)
            w.write(conns[conn.topic], t, store.serialize_ros1(msg, conn.msgtype))
    opts = ProcessOptions(outputs=("flow", "motion_in_depth"))
    p = ZeroPredictor()
    mean = _MeanPredictor()
    for pred in (p, mean):
        name = type(pred).__name__
        process_bag(ros1, tmp_path / f"r1_{name}", None, opts, predictor=pred, progress=False)
        process_bag(bag, tmp_path / f"r2_{name}", None, opts, predictor=pred, progress=False)
        a, b = _outputs(tmp_path / f"r1_{name}"), _outputs(tmp_path / f"r2_{name}")
        assert len(a["flow"]) == len(b["flow"]) > 0
        for (ta, sa, ma), (tb, sb, mb) in zip(a["flow"], b["flow"], strict=True):
            assert (ta, sa) == (tb, sb) and bytes(ma.data) == bytes(mb.data)


class _MeanPredictor(WindowPredictor):
    def predict_window(
        self, window: Window, sensor_size: tuple[int, int], iters: int | None = None, input_scale: float = 1.0
    ) -> _Motion:
        from emotive_stream.predictors import MeanDisplacementPredictor

        return MeanDisplacementPredictor().predict_window(window, sensor_size)


def _gt_windows_matched(seq_dir: Path, tol_us: int = 10_000) -> list[int]:
    with EventsH5(seq_dir / "events.h5") as h5:
        events = h5.read_all()
    ts = np.loadtxt(seq_dir / "timestamps.txt", delimiter=",", dtype=np.int64, ndmin=2)
    out = []
    for _, end in _expected_windows(events):
        d = np.abs(ts[:, 1] - end)
        if d.min() <= tol_us:
            out.append(int(np.argmin(d)))
    return out


def test_metrics_report_against_numpy(carla: tuple[Path, Path], tmp_path: Path) -> None:
    seq_dir, bag = carla
    matched = _gt_windows_matched(seq_dir)
    assert len(matched) >= 2
    # zero motion: EPE = mean |GT flow| over the valid pixels of each window, then over windows;
    # log-mid = 1e4 mean |ln M_gt| over Expansion's valid pixels (|ln M_gt| < ln 2)
    epe, lm = [], []
    for i in matched:
        z = np.load(seq_dir / "gt" / f"{i:06d}.npz")
        v = z["flow_valid"]
        epe.append(np.linalg.norm(z["flow"], axis=0)[v].mean())
        mv = z["mid_valid"] & v & (np.abs(np.log(np.where(z["mid_valid"], z["mid"], 1.0))) < np.log(2.0))
        lm.append(1e4 * np.abs(np.log(z["mid"][mv])).mean())
    out = tmp_path / "zero"
    s = process_bag(
        bag, out, None, ProcessOptions(outputs=("flow",)), predictor=ZeroPredictor(), progress=False
    )
    json_path, md_path = report_paths(out)
    assert s.report_json == json_path and json_path.is_file() and md_path.is_file()
    rep = json.loads(json_path.read_text())
    assert rep["matched"] == len(matched) and rep["predictions"] == s.windows
    assert rep["metrics"]["epe"] == pytest.approx(np.mean(epe), rel=1e-5)
    assert rep["metrics"]["log_mid"] == pytest.approx(np.mean(lm), rel=1e-5)
    assert "| EPE (px) |" in md_path.read_text()
    # the oracle: every error metric 0, ACC 100 %
    out2 = tmp_path / "oracle"
    process_bag(
        bag, out2, None, ProcessOptions(outputs=("flow",)), predictor=OraclePredictor(seq_dir), progress=False
    )
    m = json.loads(report_paths(out2)[0].read_text())["metrics"]
    assert m["epe"] == pytest.approx(0.0, abs=1e-6) and m["fl"] == 0.0
    assert m["log_mid"] == pytest.approx(0.0, abs=1e-3) and m["epe3d"] == pytest.approx(0.0, abs=1e-6)
    assert m["acc3d"] == 100.0
    assert m["s_epe"] == pytest.approx(0.0, abs=1e-6)  # event-masked too
    # the report is not overwritten without force
    report_paths(tmp_path / "zero2")[0].write_text("{}")
    with pytest.raises(ProcessError, match="zero2.metrics.json exists"):
        process_bag(bag, tmp_path / "zero2", None, predictor=ZeroPredictor(), progress=False)
    assert not (tmp_path / "zero2").exists()


def test_cli_errors(carla: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, bag = carla
    assert bag_main(["process", str(bag), str(tmp_path / "o"), "--topic", "/nope", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "/nope is not in the bag" in err and "/event_camera/events" in err
    assert bag_main(["process", str(bag), str(tmp_path / "o"), "--topic", "/gt/flow", "--no-progress"]) == 2
    assert "not an event message" in capsys.readouterr().err
    assert bag_main(["process", str(bag), str(tmp_path / "o"), "--outputs", "flw", "--no-progress"]) == 2
    assert "pick one or more of" in capsys.readouterr().err
    (tmp_path / "exists").mkdir()
    assert bag_main(["process", str(bag), str(tmp_path / "exists"), "--no-progress"]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    assert bag_main(["process", str(tmp_path / "missing"), str(tmp_path / "o2"), "--no-progress"]) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_output_topics_are_the_live_nodes_in_the_event_topics_namespace(
    carla: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Events on /cam1/events: the live node runs in /cam1, so the outputs are /cam1/emotive_node/*
    and its CameraInfo is /cam1/camera_info; `--namespace /` gives /emotive_node/*."""
    from emotive_ros.bag_convert import ConvertOptions

    seq_dir, _ = carla
    bag = tmp_path / "cam1_bag"
    convert_carla(
        seq_dir,
        bag,
        ConvertOptions(event_topic="/cam1/events", camera_info_topic="/cam1/camera_info"),
        progress=False,
    )
    out = tmp_path / "cam1_out"
    outputs = ("flow", "motion_in_depth", "scene_flow")
    s = process_bag(
        bag, out, None, ProcessOptions(outputs=outputs), predictor=ZeroPredictor(), progress=False
    )
    want = [f"/cam1/emotive_node/{n}" for n in outputs]
    with open_bag(out) as r:
        assert sorted(c.topic for c in r.connections) == sorted(want)
    assert list(s.outputs) == want and s.windows > 0
    assert set(_outputs(out, "/cam1/emotive_node")) == set(outputs)
    # the bag's CameraInfo on /cam1/camera_info was used: scene flow with its K, not nominal K
    cloud = _outputs(out, "/cam1/emotive_node")["scene_flow"][0][2]
    nominal = tmp_path / "nominal"
    process_bag(
        bag,
        nominal,
        None,
        ProcessOptions(outputs=("scene_flow",), camera_info_topic=""),
        predictor=ZeroPredictor(),
        progress=False,
    )
    cloud_nominal = _outputs(nominal, "/cam1/emotive_node")["scene_flow"][0][2]
    assert not np.allclose(
        pointcloud.pointcloud2_to_array(cloud)["x"], pointcloud.pointcloud2_to_array(cloud_nominal)["x"]
    )
    rep = json.loads(report_paths(out)[0].read_text())
    assert rep["event_topic"] == "/cam1/events" and rep["output_topics"]["flow"] == "/cam1/emotive_node/flow"
    assert "/cam1/emotive_node/flow" in report_paths(out)[1].read_text()

    root = tmp_path / "root_out"
    args = ["process", str(bag), str(root), "--namespace", "/", "--outputs", "flow", "--no-progress"]
    assert bag_main([*args, "--iterations", "1", "--input-scale", "0.5"]) == 0
    assert "topic      /emotive_node/flow:" in capsys.readouterr().out
    with open_bag(root) as r:
        assert [c.topic for c in r.connections] == ["/emotive_node/flow"]
    assert bag_main(["process", str(bag), str(tmp_path / "bad"), "--namespace", "cam1", "--no-progress"]) == 2
    assert "namespace 'cam1': expected an absolute ROS namespace" in capsys.readouterr().err


def test_gt_depth_as_the_depth_topic_gives_metric_scene_flow(
    carla: tuple[Path, Path], tmp_path: Path
) -> None:
    """`--depth-topic /gt/depth`: the GT depth feeds both the metrics and the pipeline, so the cloud
    is metric (velocity fields vx, vy, vz: metres) at the depth's points; without it, depth-normalised."""
    _, bag = carla
    metric, plain = tmp_path / "metric", tmp_path / "plain"
    for out, opts in ((metric, ProcessOptions(depth_topic="/gt/depth")), (plain, ProcessOptions())):
        process_bag(bag, out, None, opts, predictor=ZeroPredictor(), progress=False)
    clouds = [pointcloud.pointcloud2_to_array(m) for _, _, m in _outputs(metric)["scene_flow"]]
    assert clouds and all(c.dtype.names[3:] == ("vx", "vy", "vz") for c in clouds)
    assert np.nanmax(np.abs(clouds[-1]["z"] - 1.0)) > 0.1  # positions at the depth, not on Z = 1
    plain_clouds = [pointcloud.pointcloud2_to_array(m) for _, _, m in _outputs(plain)["scene_flow"]]
    assert all(c.dtype.names[3:] == ("vx_over_z", "vy_over_z", "vz_over_z") for c in plain_clouds)
    assert all(np.nanmax(np.abs(c["z"] - 1.0)) == 0.0 for c in plain_clouds)


def test_output_options_and_trajectory_offline(carla: tuple[Path, Path], tmp_path: Path) -> None:
    """The node's output options apply offline too (one table): K sub-steps per window on flow and
    motion in depth, a strided cloud, its frame; the stand-in predictor has no trajectory (none written)."""
    from emotive_stream.outputs import OutputOptions

    _, bag = carla
    out = tmp_path / "opts"
    opts = OutputOptions(sub_steps=3, scene_flow_stride=2, scene_flow_frame_id="world")
    s = process_bag(
        bag, out, None, ProcessOptions(outputs=("flow", "motion_in_depth", "scene_flow", "trajectory")),
        predictor=ZeroPredictor(), progress=False, output_options=opts,
    )
    got = _outputs(out)
    node = "/event_camera/emotive_node"
    assert len(got["flow"]) == len(got["motion_in_depth"]) == 3 * s.windows > 0
    assert s.outputs == {f"{node}/flow": 3 * s.windows, f"{node}/motion_in_depth": 3 * s.windows,
                         f"{node}/scene_flow": s.windows, f"{node}/trajectory": 0}
    stamps = [stamp for _, stamp, _ in got["flow"]]
    assert stamps == sorted(stamps) and stamps[2::3] == s.stamps_ns  # the last sub-step is the window end
    cloud = got["scene_flow"][0][2]
    assert (cloud.height, cloud.width) == (H // 2, W // 2) and cloud.header.frame_id == "world"
