"""Inference API: `Emotive.from_checkpoint(path).predict(events_prev, events_curr, sensor_size) -> Motion3D`.

Checkpoint layout (a dict of builtins and tensors, read with `torch.load(weights_only=True)`):
`format = "emotive-checkpoint"`, `format_version`, `package_version`, `config` (ModelConfig.to_dict()),
`state_dict`, `extra` (free-form builtins, e.g. training step and metrics).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from emotive_core import __version__
from emotive_core.errors import EmotiveError
from emotive_core.io_utils import atomic_write, file_sha256
from emotive_core.model.config import ConfigError, ModelConfig, load_config
from emotive_core.model.emotive import EmotiveNet, EmotiveOutput
from emotive_core.model.inputs import ModelInputs, collate, prepare_inputs
from emotive_core.nurbs import Trajectory
from emotive_core.predictor import EventWindow, WindowPredictor, predict_made_up_windows
from emotive_core.representations import GridMap, grid_map
from emotive_core.trajectory_grid import TrajectoryGrid

CHECKPOINT_FORMAT = "emotive-checkpoint"
CHECKPOINT_VERSION = 1


class CheckpointError(EmotiveError):
    """A checkpoint file is missing, unreadable, of another format or version, or does not fit the model."""


class PredictError(EmotiveError):
    """Bad arguments to `Emotive.predict` (scale, window, iterations)."""


@dataclass(eq=False)
class Motion3D:
    """Dense 3D motion over one window `[t_start_us, t_start_us + window_us)`, sensor `H x W`.

    flow `[2, H, W]` float32 px over the window (tau = 1); motion_in_depth `[H, W]` = Z(1)/Z(0);
    `native_trajectory`: the per-pixel NURBS on the model's grid (`TrajectoryGrid`: control points px
    of that grid, knots, weights, key times, degree, `scale` = the input_scale, the sensor size). The
    trajectory at the sensor size (`control_points` `[N_c, 2, H, W]` px (P_1 = 0), `knots` `[m, H, W]`,
    `weights` / `key_times` `[N_c, H, W]`; numpy float32) is upsampled from it on first use
    (`emotive_core.trajectory_grid.upsample_trajectory`, cached): at a reduced input_scale that cost
    more than the network (70 ms of 160 at 640x480 / 0.25) and most windows never read it.
    """

    flow: np.ndarray
    motion_in_depth: np.ndarray
    t_start_us: int
    window_us: int
    native_trajectory: TrajectoryGrid

    @classmethod
    def from_arrays(
        cls,
        flow: np.ndarray,
        motion_in_depth: np.ndarray,
        control_points: np.ndarray,
        knots: np.ndarray,
        weights: np.ndarray,
        key_times: np.ndarray,
        degree: int,
        t_start_us: int,
        window_us: int,
    ) -> Motion3D:
        """A Motion3D whose trajectory arrays are given at the sensor size (scale 1)."""
        size = (int(flow.shape[-2]), int(flow.shape[-1]))
        grid = TrajectoryGrid(control_points, knots, weights, degree, 1.0, size, key_times)
        return cls(flow, motion_in_depth, t_start_us, window_us, grid)

    @property
    def degree(self) -> int:
        return int(self.native_trajectory.degree)

    @property
    def scale(self) -> float:
        """The input_scale the model ran at: its grid's px per sensor px (1: the sensor's grid)."""
        return float(self.native_trajectory.scale)

    @property
    def sensor_size(self) -> tuple[int, int]:
        """(H, W)."""
        return self.native_trajectory.sensor_size

    @property
    def _full(self) -> TrajectoryGrid:
        return self.native_trajectory.upsampled()

    @property
    def control_points(self) -> np.ndarray:
        """`[N_c, 2, H, W]` px (P_1 = 0)."""
        return self._full.control_points

    @property
    def knots(self) -> np.ndarray:
        """`[m, H, W]` in [0, 1]."""
        return self._full.knots

    @property
    def weights(self) -> np.ndarray:
        """`[N_c, H, W]`."""
        return self._full.weights

    @property
    def key_times(self) -> np.ndarray:
        """`[N_c, H, W]` in [0, 1]."""
        keys = self._full.key_times
        if keys is None:
            raise PredictError("this motion carries no key times")
        return keys

    def trajectory(self) -> Trajectory:
        """The per-pixel NURBS (torch, CPU) with leading dims `[H, W]`."""
        return self._full.trajectory()

    def flow_at(self, tau: float) -> np.ndarray:
        """Flow `T(tau)` `[2, H, W]` px from the window start to `t_start_us + tau * window_us`."""
        if not 0.0 <= float(tau) <= 1.0:
            raise PredictError(f"tau={tau}; expected in [0, 1] (fraction of the window)")
        with torch.inference_mode():
            return self.trajectory().at(float(tau)).permute(2, 0, 1).numpy().astype(np.float32)

    def scene_flow(self, K: np.ndarray, depth: np.ndarray | None = None) -> np.ndarray:
        """Scene flow `[3, H, W]`: depth-normalised `S / Z_0` without depth, metres with depth `[H, W]` m."""
        from emotive_core.scene_flow import depth_normalised_scene_flow, metric_scene_flow

        if depth is None:
            out = depth_normalised_scene_flow(self.flow, self.motion_in_depth, K)
        else:
            out = metric_scene_flow(self.flow, self.motion_in_depth, K, depth)
        return out.numpy().astype(np.float32)


# -- checkpoints ----------------------------------------------------------------------------------------
def state_dict_sha256(state_dict: dict[str, Tensor]) -> str:
    """SHA-256 (hex) over the sorted keys, dtypes, shapes and bytes of a state dict."""
    h = hashlib.sha256()
    for k in sorted(state_dict):
        v = state_dict[k].detach().cpu().contiguous()
        h.update(f"{k}|{v.dtype}|{tuple(v.shape)}|".encode())
        h.update(v.reshape(-1).view(torch.uint8).numpy().tobytes() if v.numel() else b"")
    return h.hexdigest()


def save_checkpoint(
    path: str | os.PathLike[str], net: EmotiveNet, extra: dict[str, Any] | None = None
) -> Path:
    """Write `net` (weights + config + versions + `state_dict_sha256`) atomically; returns the path."""
    state = {k: v.detach().cpu() for k, v in net.state_dict().items()}
    payload = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "package_version": __version__,
        "config": net.cfg.to_dict(),
        "state_dict": state,
        "state_dict_sha256": state_dict_sha256(state),
        "extra": dict(extra or {}),
    }
    path = Path(path)
    with atomic_write(path) as tmp:
        torch.save(payload, tmp)
    return path


def read_checkpoint(path: str | os.PathLike[str], *, verify: bool = True) -> dict[str, Any]:
    """Load and check a checkpoint's file integrity, layout and version (weights not yet fitted
    to a model); `verify` also checks the weights (`verify_weights`)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist or is not a file")
    _check_file_integrity(path)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt / foreign files
        raise CheckpointError(
            f"checkpoint {path} is not a readable torch file: {type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''}"
        ) from exc
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise CheckpointError(
            f"checkpoint {path} is not an EMoTive checkpoint (format={got!r}, expected {CHECKPOINT_FORMAT!r})"
        )
    version = data.get("format_version")
    if version != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format_version={version!r}; this package "
            f"({__version__}) reads format_version={CHECKPOINT_VERSION}"
        )
    for key in ("config", "state_dict", "package_version"):
        if key not in data:
            raise CheckpointError(f"checkpoint {path} misses the {key!r} entry")
    state = data["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
        raise CheckpointError(f"checkpoint {path}: state_dict is not a dict of tensors")
    if verify:
        verify_weights(path, data)
    return data


def verify_weights(path: str | os.PathLike[str], data: dict[str, Any]) -> None:
    """CheckpointError unless the state dict matches its stored SHA-256 (when the checkpoint has
    one) and every floating tensor is finite."""
    state = data["state_dict"]
    want = data.get("state_dict_sha256")
    if want is not None and want != state_dict_sha256(state):
        raise CheckpointError(f"checkpoint {path}: the weights do not match their stored SHA-256 (corrupted)")
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        raise CheckpointError(f"checkpoint {path}: {len(bad)} tensors hold NaN or inf (e.g. {bad[:3]})")


def _check_file_integrity(path: Path) -> None:
    """The shipped SHA-256 of the embedded default; the zip CRCs of every torch (zip) checkpoint."""
    import zipfile

    from emotive_core.model.weights import shipped_sha256

    want = shipped_sha256(path)
    if want is not None:
        got = file_sha256(path)
        if got != want:
            raise CheckpointError(
                f"checkpoint {path}: SHA-256 {got} is not the shipped {want} (corrupted install)"
            )
    if not zipfile.is_zipfile(path):
        return  # legacy (non-zip) torch files carry no checksums; torch.load judges them
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise CheckpointError(f"checkpoint {path}: damaged zip container ({exc})") from exc
    if bad is not None:
        raise CheckpointError(f"checkpoint {path}: entry {bad!r} fails its CRC check (corrupted file)")


def load_checkpoint(
    path: str | os.PathLike[str], device: str | torch.device = "cpu"
) -> tuple[EmotiveNet, dict]:
    """`(net in eval mode on device, checkpoint dict)`; any mismatch raises `CheckpointError`."""
    data = read_checkpoint(path, verify=False)  # verified after the fit, which names a key mismatch
    try:
        cfg = ModelConfig.from_stored(data["config"])
        net = EmotiveNet(cfg)
    except (ConfigError, TypeError, ValueError, KeyError, AttributeError) as exc:
        raise CheckpointError(f"checkpoint {path}: bad config: {type(exc).__name__}: {exc}") from exc
    try:
        net.load_state_dict(data["state_dict"], strict=True)
    except RuntimeError as exc:
        want = net.state_dict()
        have = data["state_dict"]
        missing = sorted(set(want) - set(have))
        unexpected = sorted(set(have) - set(want))
        shape = [k for k in set(want) & set(have) if tuple(want[k].shape) != tuple(have[k].shape)]
        raise CheckpointError(
            f"checkpoint {path} does not fit a {cfg.variant!r} model: {len(missing)} missing "
            f"(e.g. {missing[:3]}), {len(unexpected)} unexpected (e.g. {unexpected[:3]}), "
            f"{len(shape)} shape-mismatched (e.g. {sorted(shape)[:3]}) parameters"
        ) from exc
    verify_weights(path, data)
    return net.to(device).eval(), data


# -- the wrapper ------------------------------------------------------------------------------------------
class Emotive(WindowPredictor[Motion3D]):
    """A ready network on a device, with event-in / numpy-out prediction."""

    def __init__(
        self,
        net: EmotiveNet,
        device: str | torch.device = "cpu",
        meta: dict | None = None,
        precision: str = "fp32",
    ) -> None:
        self.device = torch.device(device)
        self.net = net.to(self.device).eval().set_precision(precision)
        self.meta = meta or {}

    @property
    def precision(self) -> str:
        """`fp32` (exact) or `bf16` (convolutions in bfloat16: the fast CPU path on AMX / AVX512-BF16)."""
        return self.net.precision

    @property
    def cfg(self) -> ModelConfig:
        return self.net.cfg

    @classmethod
    def from_config(
        cls,
        cfg: ModelConfig | dict | str | os.PathLike[str] | None = None,
        device: str | torch.device = "cpu",
        seed: int | None = 0,
        precision: str = "fp32",
    ) -> Emotive:
        """An untrained (random, seeded) model from a config, dict, YAML path or bundled name."""
        if seed is not None:
            torch.manual_seed(seed)
        return cls(EmotiveNet(load_config(cfg)), device, precision=precision)

    @classmethod
    def from_checkpoint(
        cls, path: str | os.PathLike[str], device: str | torch.device = "cpu", precision: str = "fp32"
    ) -> Emotive:
        """Load a checkpoint written by `save_checkpoint` (weights_only); `precision` fp32 or bf16."""
        net, data = load_checkpoint(path, device)
        meta = {k: data[k] for k in ("package_version", "format_version", "extra")}
        return cls(net, device, meta, precision)

    def save_checkpoint(self, path: str | os.PathLike[str], extra: dict[str, Any] | None = None) -> Path:
        """Write this model's checkpoint atomically."""
        return save_checkpoint(path, self.net, extra)

    def warm_up(
        self, sensor_size: tuple[int, int], window_us: int, iters: int | None = None, input_scale: float = 1.0
    ) -> bool:
        """`WindowPredictor.warm_up`: torch's first calls at this size (the first window: 1.1-1.7 s)."""
        return predict_made_up_windows(self, sensor_size, window_us, iters, input_scale)

    def predict_window(
        self,
        window: EventWindow,
        sensor_size: tuple[int, int],
        iters: int | None = None,
        input_scale: float = 1.0,
    ) -> Motion3D:
        """3D motion of `window` (`[t0, t0 + window_us)`) given its events and those of the one before.

        t0 (`window.t_start_us`) None: the first event of `events_curr` (or 0 when there is none).
        input_scale in (0, 1] runs the network on event coordinates scaled by it (faster); outputs are
        upsampled back to `sensor_size` (bilinear, knots/weights nearest) and displacements divided by it.
        `predict(events_prev, events_curr, sensor_size, t_start_us, window_us, iters, input_scale)`
        (`WindowPredictor`) is the same call with the window's parts as arguments.
        """
        req = window_request(window, sensor_size, input_scale)
        inputs = req.inputs(self.cfg)
        batch = {k: v.to(self.device) for k, v in collate([inputs]).items()}
        with torch.inference_mode():
            out = self.net(batch, iters=iters, all_outputs=False)[-1]
            return _to_motion(out, req.t0, req.dt, req.sensor_size, req.scale)


@dataclass(frozen=True)
class WindowRequest:
    """A checked predict request: the window's events on the sensor (`sensor_size`), the network's input
    grid `size` (H, W) at `scale` and `grid`, the map onto it (None at scale 1: the sensor's own grid), window
    start `t0` and length `dt` (us). The representations read `grid`'s tables while they scatter the events
    (`prepare_inputs(..., grid=req.grid)`): no scaled copy of the events is made."""

    events_prev: np.ndarray
    events_curr: np.ndarray
    sensor_size: tuple[int, int]
    size: tuple[int, int]
    scale: float
    grid: GridMap | None
    t0: int
    dt: int

    def inputs(self, cfg: ModelConfig, with_prev: bool = True) -> ModelInputs:
        """The model inputs of this window (`prepare_inputs`; `with_prev=False`: no previous voxel)."""
        return prepare_inputs(
            self.events_prev, self.events_curr, self.size, self.t0, self.dt, cfg, with_prev, self.grid
        )


def window_request(window: EventWindow, sensor_size: tuple[int, int], input_scale: float) -> WindowRequest:
    """Check `predict_window`'s arguments (`PredictError`); t0 defaults to the first event of
    `events_curr` (0 when there is none)."""
    events_curr, t_start_us, window_us = window.events_curr, window.t_start_us, window.window_us
    if not 0.0 < float(input_scale) <= 1.0:
        raise PredictError(f"input_scale={input_scale}; expected in (0, 1]")
    if int(window_us) <= 0:
        raise PredictError(f"window_us={window_us}; expected > 0 us")
    sensor = (int(sensor_size[0]), int(sensor_size[1]))
    if t_start_us is None:
        t_start_us = int(events_curr["t"].min()) if len(events_curr) else 0
    scale, t0, dt = float(input_scale), int(t_start_us), int(window_us)
    grid = None if scale == 1.0 else grid_map(sensor, scale)
    size = sensor if grid is None else grid.size
    return WindowRequest(window.events_prev, events_curr, sensor, size, scale, grid, t0, dt)


def _rescale_output(out: EmotiveOutput, size: tuple[int, int], scale: float) -> tuple[Tensor, Tensor]:
    """Flow `[B, 2, *size]` and motion in depth `[B, 1, *size]` of a low-resolution prediction, upsampled
    (bilinear), displacements divided by `scale`; the trajectory: `TrajectoryGrid.upsampled`."""
    return _bilinear(out.flow, size) / scale, _bilinear(out.motion_in_depth, size)


def _bilinear(x: Tensor, size: tuple[int, int]) -> Tensor:
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


def _np32(x: Tensor) -> np.ndarray:
    return x[0].detach().float().cpu().numpy().astype(np.float32, copy=False)


def _to_motion(out: EmotiveOutput, t0: int, dt: int, size: tuple[int, int], scale: float) -> Motion3D:
    """Motion3D at the sensor `size` of a prediction made at `scale` (1: at the sensor size); its
    trajectory stays on the model's grid (`native_trajectory`) until read at the sensor size."""
    if tuple(out.flow.shape[-2:]) != size:
        flow, mid = _rescale_output(out, size, scale)
    else:
        flow, mid = out.flow, out.motion_in_depth
    native = TrajectoryGrid(
        _np32(out.control_points),
        _np32(out.knots),
        _np32(out.weights),
        out.degree,
        scale,
        size,
        _np32(out.key_times),
    )
    return Motion3D(_np32(flow), _np32(mid)[0], t0, dt, native)


from emotive_core.model.weights import default_checkpoint, model_card  # noqa: E402  (re-exported)

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "CheckpointError",
    "Emotive",
    "Motion3D",
    "PredictError",
    "default_checkpoint",
    "load_checkpoint",
    "model_card",
    "read_checkpoint",
    "state_dict_sha256",
    "verify_weights",
    "save_checkpoint",
]
