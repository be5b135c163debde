"""Packets -> events -> windows -> predictor -> output arrays. Pure Python: no rclpy.

The live node and the offline bag processor share this class, so the same packets in the
same order give the same outputs (stamps included): every decision (windowing, empty
windows, the output-rate limit) is taken in sensor time, never in wall-clock time.

    pipe = Pipeline(predictor, PipelineConfig(window_us=100_000))
    for msg in messages:                 # rclpy or rosbags messages, in arrival order
        pipe.set_camera_info(msg)        # CameraInfo: intrinsics for the scene flow
        pipe.set_depth_image(msg)        # Image 32FC1 (m) / 16UC1 (mm): metric scene flow
        for job in pipe.feed(msg):       # events (EventPacket / EventArray): decode + window, cheap
            out = pipe.process(job)      # the model (the node runs this on a worker thread)
            emotive_stream.outputs.OUTPUTS["flow"].build(out, OutputOptions(), "rosbags")
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import check_sensor_size
from emotive_stream import inputs, settings
from emotive_stream.windows import EventWindower, Reset, Window, WindowerStats
from msg_adapters.images import wire_array
from msg_adapters.pointcloud import SCENE_FLOW_DTYPE, make_scene_flow_points

if TYPE_CHECKING:
    from emotive_core.trajectory_grid import TrajectoryGrid
    from msg_adapters.events import DecoderStats

__all__ = [
    "MAX_SENSOR_SIZE",
    "SCENE_FLOW_DTYPE",
    "EventDecoder",
    "Job",
    "MotionLike",
    "Pipeline",
    "PipelineConfig",
    "PipelineError",
    "PipelineStats",
    "Predictor",
    "SensorSizeLimitError",
    "StreamStats",
    "TrajectoryLike",
    "WindowOutput",
    "nominal_intrinsics",
]


#: The largest sensor (H, W) a message may declare: evt3's 11-bit x / y address range, above every
#: event camera sold; a larger (or smaller, cropping) size needs `PipelineConfig.sensor_size`.
MAX_SENSOR_SIZE = (2048, 2048)


class PipelineError(EmotiveError):
    """Bad pipeline configuration, input or predictor output."""


class SensorSizeLimitError(PipelineError):
    """A message declares a sensor larger than MAX_SENSOR_SIZE (and no sensor_size override is set)."""


class MotionLike(Protocol):
    """What a predictor returns (`emotive_core.model.inference.Motion3D` fits)."""

    flow: Any  # [2, H, W] px over the window (torch or numpy)
    motion_in_depth: Any  # [H, W], Z1 / Z0


@runtime_checkable
class TrajectoryLike(Protocol):
    """A motion that carries its per-pixel trajectory (`Motion3D` does; the stand-in does not)."""

    native_trajectory: TrajectoryGrid  # on the model's grid, with its scale and the sensor size


class EventDecoder(Protocol):
    """What the pipeline needs of a decoder (`msg_adapters.events.PacketDecoder` fits; it may also
    have `sensor_size` (H, W) and `stats`, read when present)."""

    def decode(self, msg: Any) -> np.ndarray: ...  # EVENT_DTYPE
    def to_ros_time_ns(self, t_us: int) -> int: ...


class Predictor(Protocol):
    """The model interface: one window in, its motion out (`emotive_core.predictor.WindowPredictor`:
    `Emotive`, `StreamingEmotive` and the stand-in `MeanDisplacementPredictor` fit)."""

    def predict_window(
        self, window: Window, sensor_size: tuple[int, int], iters: int | None = None, input_scale: float = 1.0
    ) -> MotionLike: ...


@dataclass(frozen=True)
class PipelineConfig:
    """Windowing and inference settings (times in microseconds). Front ends build it from the
    settings schema (`emotive_stream.settings.pipeline_config`), which validates the values."""

    window_us: int = 100_000  # paper 4.1: dt = 100 ms (docs/design-choices.md)
    hop_us: int | None = None  # None: = window_us (back-to-back windows)
    publish_empty: bool = False  # empty windows: False = no output, True = zero motion (flow 0, M 1)
    iterations: int = 0  # GRU iterations; 0 = the model's default (settings: the one sentinel)
    input_scale: float | str = "auto"  # 0.125..1, or "auto": the model's training size (model_input_size)
    model_input_size: tuple[int, int] | None = None  # (H, W) the checkpoint was trained at
    max_output_rate_hz: float = 0.0  # 0 = unlimited; applied in sensor time
    frame_id: str = ""  # "" = the input's header.frame_id
    sensor_size: tuple[int, int] | None = None  # (H, W); None = from the messages

    def __post_init__(self) -> None:
        if not (self.max_output_rate_hz >= 0.0 and math.isfinite(self.max_output_rate_hz)):
            raise PipelineError(f"max_output_rate_hz must be finite and >= 0, got {self.max_output_rate_hz}")
        settings.check("input_scale", self.input_scale)  # the schema's bounds, one place
        settings.check("iterations", self.iterations)
        if self.sensor_size is not None:
            check_sensor_size(self.sensor_size)

    @property
    def predictor_iters(self) -> int | None:
        """`iterations` as the predictor takes it: None for the model's default."""
        return self.iterations or None

    def make_windower(self) -> EventWindower:
        """A windower for these settings (empty windows emitted only when they are published; a
        time gap resets the grid after 5 s or one window + hop, whichever is longer)."""
        return EventWindower(
            self.window_us,
            self.hop_us,
            emit_empty=self.publish_empty,
            max_gap_us=max(5_000_000, self.window_us + (self.hop_us or self.window_us)),
        )


@dataclass(frozen=True)
class Job:
    """A window ready for inference, with everything fixed at the time it completed."""

    window: Window
    stamp_ns: int  # ROS time of the window end
    frame_id: str
    sensor_size: tuple[int, int]  # (H, W)
    K: np.ndarray | None  # float64 [3, 3] intrinsics (None: nominal pinhole, see nominal_intrinsics)
    depth: np.ndarray | None  # float32 [H, W] metres at the window start (NaN = unknown)
    seq: int  # jobs created so far (0-based), across resets


def nominal_intrinsics(sensor_size: tuple[int, int]) -> np.ndarray:
    """float64 [3, 3]: f = max(H, W) px, principal point at the centre (used when no CameraInfo)."""
    height, width = sensor_size
    f = float(max(height, width))  # no CameraInfo: ~53 deg horizontal field of view
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


@dataclass
class WindowOutput:
    """The model's result for one window."""

    job: Job
    flow: np.ndarray  # float32 [2, H, W] px over the window (u right, v down)
    motion_in_depth: np.ndarray  # float32 [H, W], Z1 / Z0
    empty: bool  # True: no events in the window; zero motion, the model was not run
    inference_s: float  # seconds spent in predict (0 for empty windows)
    motion: MotionLike | None = None  # the predictor's full result (Motion3D: trajectory); None if empty
    _steps: dict[int, list[tuple[int, np.ndarray, np.ndarray]]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )
    _clouds: dict[int, np.ndarray] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def metric(self) -> bool:
        """True when the scene flow is in metres (depth and CameraInfo intrinsics present)."""
        return self.job.depth is not None and self.job.K is not None

    def sub_steps(self, k: int) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """`k` outputs inside the window: `(stamp_ns, flow [2, H, W], motion in depth [H, W])` at
        `t0 + j dt / k`, j = 1..k (the last is the window's own output).

        Flow from the trajectory (`Motion3D.trajectory`, all taus in one evaluation; a predictor without
        one, e.g. the stand-in, gives `tau * flow`); motion in depth `1 + tau (M - 1)`: Z linear in time,
        exact for the constant 3D velocity that M itself assumes (paper section 3.4).
        """
        if k < 1:
            raise PipelineError(f"sub_steps k={k}; expected >= 1")
        if k not in self._steps:  # flow and motion in depth each read them: the trajectory once
            self._steps[k] = self._sub_steps(k)
        return self._steps[k]

    def _sub_steps(self, k: int) -> list[tuple[int, np.ndarray, np.ndarray]]:
        dt_ns = self.job.window.window_us * 1000
        t0_ns = self.job.stamp_ns - dt_ns
        taus = [j / k for j in range(1, k + 1)]
        flows: list[np.ndarray] = []
        traj = getattr(self.motion, "trajectory", None)
        if k > 1 and traj is not None:
            import torch

            with torch.inference_mode():
                pts = traj().at(torch.tensor(taus[:-1], dtype=torch.float32))  # [H, W, k-1, 2]
            flows = list(pts.permute(2, 3, 0, 1).numpy().astype(np.float32))
        elif k > 1:
            flows = [np.float32(tau) * self.flow for tau in taus[:-1]]
        flows.append(self.flow)
        out = []
        for j, (tau, flow) in enumerate(zip(taus, flows, strict=True), start=1):
            mid = self.motion_in_depth if j == k else 1.0 + np.float32(tau) * (self.motion_in_depth - 1.0)
            out.append((t0_ns + (j * dt_ns) // k, flow, mid.astype(np.float32, copy=False)))
        return out

    def scene_flow_points(self, stride: int = 1) -> np.ndarray:
        """Structured `SCENE_FLOW_DTYPE` [ceil(H / stride), ceil(W / stride)]: point `Z0 K^-1 u~` and
        displacement `S` over the window, at pixels (stride i, stride j).

        Metric (metres) with depth and K; else depth-normalised (`Z0 = 1`, positions on the unit
        plane) with the CameraInfo K or, lacking one, `nominal_intrinsics`. NaN where depth is unknown.
        """
        if stride not in self._clouds:
            self._clouds[stride] = self._scene_flow_points(stride)
        return self._clouds[stride]

    def _scene_flow_points(self, stride: int) -> np.ndarray:
        from emotive_core import output_kernels
        from emotive_core.scene_flow import backproject, depth_normalised_scene_flow

        H, W = self.job.sensor_size
        K = self.job.K if self.job.K is not None else nominal_intrinsics((H, W))
        if output_kernels.available():  # one pass into the cloud's float32 block (reference: below)
            mid, depth = self.motion_in_depth, self.job.depth
            out = wire_array(output_kernels.scene_flow_block_shape((H, W), stride), np.float32)  # the payload
            block = output_kernels.scene_flow_block(self.flow, mid, K, depth, stride, out)
            return block.view(SCENE_FLOW_DTYPE)[..., 0]
        if stride > 1:
            return np.ascontiguousarray(self._scene_flow_points(1)[::stride, ::stride])
        sf = depth_normalised_scene_flow(self.flow, self.motion_in_depth, K).numpy()  # [3, H, W]
        if self.job.depth is None:  # Z0 = 1: the unit-plane rays of K, computed once per K and size
            pos = _unit_rays(K.tobytes(), H, W)
        else:
            pos = backproject(self.job.depth, K).numpy()
            sf = sf * self.job.depth[None]
        # velocity fields carry the displacement over the window (like the flow: px over the window)
        return make_scene_flow_points(np.moveaxis(pos, 0, -1), np.moveaxis(sf, 0, -1))


@functools.lru_cache(maxsize=4)
def _unit_rays(k_bytes: bytes, height: int, width: int) -> np.ndarray:
    """float32 `[3, H, W]`: `K^-1 u~` (positions at depth 1) for the float64 `K` given as bytes."""
    from emotive_core.scene_flow import backproject

    K = np.frombuffer(k_bytes, np.float64).reshape(3, 3).copy()
    rays = backproject(np.ones((height, width), np.float32), K).numpy()
    rays.flags.writeable = False
    return rays


@dataclass
class PipelineStats:
    """Counters since construction (seconds for latencies)."""

    jobs: int = 0
    processed: int = 0
    empty_outputs: int = 0
    rate_limited: int = 0
    inference_last_s: float = 0.0
    inference_total_s: float = 0.0
    inferences: int = 0
    resets_seen: int = 0
    extra: dict[str, int] = field(default_factory=dict)

    @property
    def inference_mean_s(self) -> float:
        """Mean predict time over the non-empty windows processed."""
        return self.inference_total_s / self.inferences if self.inferences else 0.0


@dataclass(frozen=True)
class StreamStats:
    """A snapshot of the stream's counters: the pipeline's, the windower's and the decoder's (copies)."""

    pipeline: PipelineStats
    windower: WindowerStats
    decoder: DecoderStats  # zeros for an injected decoder that keeps none


def _as_array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    arr = np.ascontiguousarray(np.asarray(value, dtype=np.float32))
    if arr.shape != shape:
        raise PipelineError(f"predictor returned {name} of shape {arr.shape}, expected {shape}")
    return arr


def _default_decoder_type() -> type:
    from msg_adapters.events import PacketDecoder

    return PacketDecoder


def _default_decoder() -> EventDecoder:
    from msg_adapters.events import PacketDecoder

    return PacketDecoder()


class Pipeline:
    """Decoder -> windower -> predictor for one event topic.

    `feed` (decode + window) and `process` (inference) may run on different threads, one
    thread each: `feed`, the other inputs (`set_camera_info`, `set_depth_image`, ...) and
    `reconfigure` on one, `process` on the other.
    """

    def __init__(
        self, predictor: Predictor, config: PipelineConfig | None = None, decoder: EventDecoder | None = None
    ) -> None:
        self.predictor = predictor
        self.config = config or PipelineConfig()
        self.decoder = decoder if decoder is not None else _default_decoder()
        self.windower = self.config.make_windower()
        self.stats = PipelineStats()
        self.frame_id = ""
        self._K: np.ndarray | None = None
        self._depth: np.ndarray | None = None
        self._last_out_end: tuple[int, int] | None = None  # (epoch, t_end_us) of the last job kept
        self._resets_told = 0  # windower resets already returned by `new_resets`

    # -------------------------------------------------------------- inputs
    def reconfigure(self, config: PipelineConfig) -> None:
        """Swap the settings; a new window length, hop or empty policy restarts the windowing."""
        old = self.config
        self.config = config
        keys = ("window_us", "hop_us", "publish_empty")
        if any(getattr(old, k) != getattr(config, k) for k in keys):
            stats, epoch = self.windower.stats, self.windower.epoch
            self.windower = config.make_windower()
            self.windower.stats = stats  # counters carry on; a new epoch starts
            self.windower.epoch = epoch + 1
            self._last_out_end = None

    def input_scale_for(self, sensor_size: tuple[int, int]) -> float:
        """The input scale used for `sensor_size` (H, W): the configured one, or for "auto" the one
        that matches the model's training size (`emotive_core.model.weights.auto_input_scale`)."""
        if self.config.input_scale != "auto":
            return float(self.config.input_scale)
        from emotive_core.model.weights import auto_input_scale

        return auto_input_scale(sensor_size, self.config.model_input_size)

    def input_scale_note(self, sensor_size: tuple[int, int]) -> str:
        """One line: the input scale for `sensor_size` (H, W), why, and the model input size."""
        scale = self.input_scale_for(sensor_size)
        H, W = sensor_size
        auto, trained = self.config.input_scale == "auto", self.config.model_input_size
        how = (
            f"auto from the checkpoint's training size {trained[0]}x{trained[1]}"
            if auto and trained
            else "auto; the checkpoint was trained on crops at the sensor's pixel scale or records no "
            "training size: full resolution"
            if auto
            else "set by the input_scale parameter"
        )
        model = f"{round(H * scale)}x{round(W * scale)}"
        return f"input_scale {scale:.3f} ({how}): sensor {H}x{W} -> model input {model}"

    def restart_stream(self) -> None:
        """Forget the decoder and window state (after packets were skipped): a fresh default
        decoder (an injected one is kept) and a new window epoch."""
        if isinstance(self.decoder, _default_decoder_type()):
            self.decoder = _default_decoder()
        stats, epoch = self.windower.stats, self.windower.epoch
        self.windower = self.config.make_windower()
        self.windower.stats = stats
        self.windower.epoch = epoch + 1
        self._last_out_end = None

    def set_intrinsics(self, K: np.ndarray | None) -> None:
        """Camera matrix float [3, 3] (pixels) for the scene flow; None to fall back to nominal."""
        if K is None:
            self._K = None
            return
        k = np.asarray(K, dtype=np.float64)
        if k.shape != (3, 3) or not np.isfinite(k).all() or k[0, 0] <= 0 or k[1, 1] <= 0:
            raise PipelineError(f"intrinsics must be a finite [3, 3] with fx, fy > 0, got {k.tolist()}")
        self._K = k

    def set_camera_info(self, msg: Any) -> bool:
        """Intrinsics from a CameraInfo message (`inputs.camera_info_intrinsics`); False (ignored,
        the intrinsics unchanged) when it carries none (fx or fy 0)."""
        K = inputs.camera_info_intrinsics(msg)
        if K is not None:
            self.set_intrinsics(K)
        return K is not None

    def set_depth_image(self, msg: Any) -> None:
        """Depth from an Image message (`inputs.depth_image_to_metres`); `inputs.DepthImageError`
        for another encoding or a size other than the events' (the depth is then unchanged)."""
        depth = inputs.depth_image_to_metres(msg)
        size = self.sensor_size
        if size is not None and depth.shape != size:
            raise inputs.DepthImageError(
                f"depth image is {depth.shape[1]}x{depth.shape[0]}, events are {size[1]}x{size[0]}"
            )
        self.set_depth(depth)

    def set_depth(self, depth_m: np.ndarray | None) -> None:
        """Latest depth image float [H, W] metres (0 or NaN = unknown) for metric scene flow."""
        if depth_m is None:
            self._depth = None
            return
        d = np.asarray(depth_m, dtype=np.float32)
        if d.ndim != 2:
            raise PipelineError(f"depth must be [H, W], got shape {d.shape}")
        d = np.where(d > 0, d, np.float32(np.nan)).astype(np.float32)
        self._depth = d

    @property
    def sensor_size(self) -> tuple[int, int] | None:
        """(H, W): the configured override, else the decoder's, else None (nothing decoded yet)."""
        if self.config.sensor_size is not None:
            return tuple(self.config.sensor_size)  # type: ignore[return-value]
        size = getattr(self.decoder, "sensor_size", None)
        if size is None or min(size) <= 0:
            return None
        return int(size[0]), int(size[1])

    def stats_snapshot(self) -> StreamStats:
        """The counters now (copies): pipeline, windower and decoder."""
        from msg_adapters.events import DecoderStats

        dstats = getattr(self.decoder, "stats", None)
        return StreamStats(
            pipeline=replace(self.stats, extra=dict(self.stats.extra)),
            windower=replace(self.windower.stats),
            decoder=replace(dstats) if isinstance(dstats, DecoderStats) else DecoderStats(),
        )

    def new_resets(self) -> list[Reset]:
        """The time resets of the windowing since the last call (oldest first; at most the
        windower's `max_resets_kept`)."""
        count = self.windower.stats.resets
        fresh = count - self._resets_told
        self._resets_told = count
        return list(self.windower.resets)[-fresh:] if fresh > 0 else []

    def feed(self, msg: Any) -> list[Job]:
        """Decode one event message and return the jobs (completed windows) it produced."""
        events = self.decoder.decode(msg)
        header = getattr(msg, "header", None)
        frame = getattr(header, "frame_id", "") if header is not None else ""
        if frame:
            self.frame_id = frame
        return self.feed_events(events)

    def feed_run(self, msgs: Sequence[Any]) -> list[Job] | None:
        """Decode consecutive event messages in one pass (`PacketDecoder.decode_run`, written
        straight into the windower's free space where every decoded event is inside the sensor
        size) and window them in one push; the jobs `feed` of each in turn gives for in-order
        events. None, with nothing fed, where one pass might not equal that (then `feed` each)."""
        frames = {getattr(getattr(m, "header", None), "frame_id", "") for m in msgs}
        decode_run = getattr(self.decoder, "decode_run", None)
        if len(frames) != 1 or decode_run is None:
            return None
        reserved: list[np.ndarray] = []

        def space(n_words: int) -> np.ndarray | None:
            view = self.windower.reserve(n_words + 1)
            if view is not None:
                reserved.append(view)
            return view

        declared: tuple[int, int] | None = getattr(self.decoder, "sensor_size", None)
        bound = self.config.sensor_size or declared  # every decoded event lies inside `declared`
        inside = declared is not None and bound is not None and all(np.less_equal(declared, bound))
        events = decode_run(msgs, space if inside else None)
        if events is None:
            return None
        frame = frames.pop()
        if frame:
            self.frame_id = frame
        if reserved and events.size and events.ctypes.data == reserved[0].ctypes.data:
            return self._jobs(lambda: self.windower.push_reserved(len(events)))
        return self.feed_events(events)

    def _bounded(self, events: np.ndarray) -> np.ndarray:
        """Events inside the configured sensor size; without one, the declared size must be at
        most MAX_SENSOR_SIZE (memory grows with H x W), else SensorSizeLimitError."""
        if self.config.sensor_size is not None:
            H, W = self.config.sensor_size
            inside = (events["x"] < W) & (events["y"] < H)
            if not inside.all():
                extra = self.stats.extra
                extra["outside_sensor_size"] = extra.get("outside_sensor_size", 0) + int((~inside).sum())
                events = events[inside]
            return events
        size = getattr(self.decoder, "sensor_size", None)
        if size is not None and (size[0] > MAX_SENSOR_SIZE[0] or size[1] > MAX_SENSOR_SIZE[1]):
            raise SensorSizeLimitError(
                f"event messages declare a {size[1]}x{size[0]} (width x height) sensor, more than the "
                f"{MAX_SENSOR_SIZE[1]}x{MAX_SENSOR_SIZE[0]} limit; set the sensor size explicitly "
                "(settings sensor_width / sensor_height: node parameters, emotive-bag process "
                "--sensor-width / --sensor-height)"
            )
        return events

    def feed_events(self, events: np.ndarray) -> list[Job]:
        """Window already-decoded events (`EVENT_DTYPE`); time mapping from the decoder."""
        events = self._bounded(events)
        return self._jobs(lambda: self.windower.push(events))

    def _jobs(self, push: Callable[[], list[Window]]) -> list[Job]:
        """The jobs of the windows that `push` (of the windower) completes."""
        resets = self.windower.stats.resets
        windows = push()
        self.stats.resets_seen += self.windower.stats.resets - resets
        if not windows:
            return []
        size = self.sensor_size
        if size is None:
            raise PipelineError(
                "sensor size unknown: the event messages carry height/width 0; set the sensor size "
                "(settings sensor_width / sensor_height)"
            )
        depth = self._depth
        if depth is not None and depth.shape != size:
            depth = None  # a depth image of another size cannot be used (the node warns)
        jobs = []
        for win in windows:
            if not self._rate_ok(win):
                self.stats.rate_limited += 1
                continue
            stamp = int(self.decoder.to_ros_time_ns(win.t_end_us))
            jobs.append(
                Job(
                    window=win,
                    stamp_ns=stamp,
                    frame_id=self.config.frame_id or self.frame_id,
                    sensor_size=size,
                    K=self._K,
                    depth=depth,
                    seq=self.stats.jobs,
                )
            )
            self.stats.jobs += 1
        return jobs

    def _rate_ok(self, win: Window) -> bool:
        rate = self.config.max_output_rate_hz
        if rate > 0 and self._last_out_end is not None and self._last_out_end[0] == win.epoch:
            if win.t_end_us - self._last_out_end[1] < round(1e6 / rate):
                return False
        self._last_out_end = (win.epoch, win.t_end_us)
        return True

    # ----------------------------------------------------------- inference
    def process(self, job: Job) -> WindowOutput:
        """Run the predictor on a job (zero motion, without the model, for an empty window)."""
        H, W = job.sensor_size
        win = job.window
        if win.empty:
            self.stats.processed += 1
            self.stats.empty_outputs += 1
            return WindowOutput(
                job=job,
                flow=np.zeros((2, H, W), np.float32),
                motion_in_depth=np.ones((H, W), np.float32),  # "zeros" = no motion: M = Z1/Z0 = 1
                empty=True,
                inference_s=0.0,
            )
        t0 = time.perf_counter()
        motion = self.predictor.predict_window(
            win, (H, W), iters=self.config.predictor_iters, input_scale=self.input_scale_for((H, W))
        )
        flow = _as_array("flow", motion.flow, (2, H, W))
        mid = _as_array("motion_in_depth", motion.motion_in_depth, (H, W))
        dt = time.perf_counter() - t0
        st = self.stats
        st.processed += 1
        st.inferences += 1
        st.inference_last_s = dt
        st.inference_total_s += dt
        return WindowOutput(
            job=job, flow=flow, motion_in_depth=mid, empty=False, inference_s=dt, motion=motion
        )

    def warm_up(self, sensor_size: tuple[int, int]) -> float | None:
        """Pay the predictor's one-time costs for `sensor_size` (H, W) at this config's window,
        iterations and input scale (`WindowPredictor.warm_up`); seconds spent, None for a predictor
        without a warm-up of its own (the stand-in)."""
        warm = getattr(self.predictor, "warm_up", None)  # a duck-typed predictor may have none
        if warm is None:
            return None
        t0 = time.perf_counter()
        cfg = self.config
        did = warm(sensor_size, cfg.window_us, cfg.predictor_iters, self.input_scale_for(sensor_size))
        return time.perf_counter() - t0 if did else None

    def run(self, msgs: Iterable[Any]) -> Iterator[WindowOutput]:
        """Offline: feed every message in order and process each job at once."""
        for msg in msgs:
            for job in self.feed(msg):
                yield self.process(job)
