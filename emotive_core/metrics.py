"""Evaluation metrics (section 4.1): EPE, Fl, NPE, log-mid, EPE3D, ACC@0.05, dense and event-masked.

numpy throughout (torch tensors are converted). Layouts: flow `[2, H, W]` or `[B, 2, H, W]` px,
scene flow `[3, H, W]` or `[B, 3, H, W]` m, motion in depth `[H, W]` or `[B, H, W]`; `valid` is
`[H, W]` (shared by the batch) or `[B, H, W]`, bool or 0/1. Pixels whose ground truth is not
finite are always excluded. Dense (@D) and event-masked (@S) results are the same call with a
different `valid` (e.g. `valid & event_mask(events, sensor_size)`).

Reduction (`reduction=`), the same for every metric:
- `"image"` (default): mean over the valid pixels of each image, then mean over the images
  that have at least one valid pixel (E-RAFT's DSEC EPE; Expansion / ScaleFlow log-mid).
- `"pixel"`: pooled over all valid pixels of the batch (RAFT's KITTI Fl convention).
- `"none"`: the per-image values `[B]` (NaN for an image without valid pixels).
A result with no valid pixel at all is NaN (never an exception); NaN predictions on valid
pixels propagate to a NaN result.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal

import numpy as np

from emotive_core.errors import EmotiveError

if TYPE_CHECKING:
    from emotive_core.scoring import WindowScore

Reduction = Literal["image", "pixel", "none"]
#: Fl outlier rule (KITTI / the paper's "f1"): error > 3 px AND > 5 % of |gt|.
FL_ABS_PX = 3.0
FL_REL = 0.05
#: Expansion's validity rule for motion in depth: |ln M_gt| < ln 2.
MID_MAX_LOG = math.log(2.0)
#: ACC@0.05: error < 5 cm (RPEFlow); `relative=0.05` adds "or < 5 % of |gt|" (FlowNet3D).
ACC3D_THRESHOLD_M = 0.05
ACC3D_REL = 0.05


class MetricInputError(EmotiveError):
    """Bad metric input: shapes that do not match, wrong channel count, invalid values."""


def _np(name: str, x: object) -> np.ndarray:
    if hasattr(x, "detach"):  # torch.Tensor, without importing torch here
        x = x.detach().cpu().numpy()
    if not isinstance(x, np.ndarray):
        try:
            x = np.asarray(x)
        except Exception as exc:  # pragma: no cover - exotic inputs
            raise MetricInputError(
                f"{name} must be a numpy array or torch tensor, got {type(x).__name__}"
            ) from exc
    return x


def _batched(name: str, x: np.ndarray, channels: int | None) -> np.ndarray:
    """Add the batch dim: `[C, H, W]` -> `[1, C, H, W]` (or `[H, W]` -> `[1, H, W]`)."""
    per_image = 2 if channels is None else 3
    if x.ndim == per_image:
        x = x[None]
    if x.ndim != per_image + 1 or (channels is not None and x.shape[1] != channels):
        want = "[H, W] or [B, H, W]" if channels is None else f"[{channels}, H, W] or [B, {channels}, H, W]"
        raise MetricInputError(f"{name} must be {want}, got {x.shape}")
    return x.astype(np.float64, copy=False)


def _valid_mask(valid: object, shape: tuple[int, ...]) -> np.ndarray:
    """`valid` as bool `[B, H, W]` for image shape `shape = (B, H, W)`."""
    if valid is None:
        return np.ones(shape, dtype=bool)
    v = _np("valid", valid)
    if v.ndim == 2:
        v = v[None]
    if v.ndim != 3 or v.shape[1:] != shape[1:] or v.shape[0] not in (1, shape[0]):
        raise MetricInputError(f"valid must be [H, W] or [B, H, W] for images {shape}, got {v.shape}")
    return np.broadcast_to(v != 0, shape)


def _pair(
    pred: object, gt: object, valid: object, channels: int | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p, g = _np("pred", pred), _np("gt", gt)
    if p.shape != g.shape:
        raise MetricInputError(f"prediction shape {p.shape} does not match ground truth shape {g.shape}")
    p, g = _batched("pred", p, channels), _batched("gt", g, channels)
    image_shape = (g.shape[0], *g.shape[-2:])
    finite = np.isfinite(g) if channels is None else np.isfinite(g).all(axis=1)
    return p, g, _valid_mask(valid, image_shape) & finite


def _per_image(values: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-image mean over valid pixels `[B]` (NaN if none) and valid counts `[B]`."""
    counts = valid.sum(axis=(1, 2))
    sums = np.where(valid, values, 0.0).sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    return means, counts


def _reduce(means: np.ndarray, counts: np.ndarray, reduction: Reduction) -> float | np.ndarray:
    if reduction == "none":
        return means
    has = counts > 0
    if not has.any():
        return float("nan")
    if reduction == "image":
        return float(means[has].mean())
    if reduction == "pixel":
        return float((means[has] * counts[has]).sum() / counts[has].sum())
    raise MetricInputError(f"reduction must be 'image', 'pixel' or 'none', got {reduction!r}")


def _endpoint_error(p: np.ndarray, g: np.ndarray) -> np.ndarray:
    return np.sqrt(((p - g) ** 2).sum(axis=1))


def epe(
    flow_pred: object, flow_gt: object, valid: object = None, reduction: Reduction = "image"
) -> float | np.ndarray:
    """Mean endpoint error in px, `||pred - gt||_2` over valid pixels."""
    p, g, v = _pair(flow_pred, flow_gt, valid, 2)
    return _reduce(*_per_image(_endpoint_error(p, g), v), reduction)


def fl_error(
    flow_pred: object, flow_gt: object, valid: object = None, reduction: Reduction = "image"
) -> float | np.ndarray:
    """Fl in percent: valid pixels with error > 3 px AND error > 5 % of `|gt|`."""
    p, g, v = _pair(flow_pred, flow_gt, valid, 2)
    err = _endpoint_error(p, g)
    mag = np.sqrt((g**2).sum(axis=1))
    out = (err > FL_ABS_PX) & (err > FL_REL * mag)
    return _reduce(*_per_image(100.0 * out, v), reduction)


def npe(
    flow_pred: object,
    flow_gt: object,
    valid: object = None,
    thresholds: Sequence[float] = (1, 2, 3),
    reduction: Reduction = "image",
) -> dict[float, float | np.ndarray]:
    """NPE in percent: `{N: share of valid pixels with error > N px}` for each threshold."""
    p, g, v = _pair(flow_pred, flow_gt, valid, 2)
    err = _endpoint_error(p, g)
    return {thr: _reduce(*_per_image(100.0 * (err > thr), v), reduction) for thr in thresholds}


def mid_valid_mask(mid_gt: object, valid: object = None, max_log: float | None = MID_MAX_LOG) -> np.ndarray:
    """Expansion's rule: `|ln M_gt| < max_log` (ln 2), and finite `M_gt > 0`, and `valid`.

    `max_log=None` keeps every finite positive `M_gt`. Returns bool of `mid_gt`'s shape.
    """
    g = _np("mid_gt", mid_gt).astype(np.float64, copy=False)
    ok = np.isfinite(g) & (g > 0)
    if max_log is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            ok &= np.abs(np.log(np.where(ok, g, 1.0))) < max_log
    if valid is not None:
        v = _np("valid", valid)
        try:
            ok &= np.broadcast_to(v != 0, g.shape)
        except ValueError as exc:
            raise MetricInputError(f"valid shape {v.shape} does not match mid_gt shape {g.shape}") from exc
    return ok


def log_mid(
    mid_pred: object,
    mid_gt: object,
    valid: object = None,
    reduction: Reduction = "image",
    clamp_pred: float | None = None,
) -> float | np.ndarray:
    """log-mid = `1e4 * mean |ln M_pred - ln M_gt|` (natural log) over valid pixels.

    Pixels with non-positive or non-finite `M_gt` are excluded; apply Expansion's
    `|ln M_gt| < ln 2` rule by passing `valid=mid_valid_mask(mid_gt, valid)`. A non-positive
    prediction on a valid pixel raises, unless `clamp_pred` (> 0) floors the predictions.
    """
    p, g, v = _pair(mid_pred, mid_gt, valid, None)
    v = v & (g > 0)
    if clamp_pred is not None:
        if not clamp_pred > 0:
            raise MetricInputError(f"clamp_pred must be > 0, got {clamp_pred}")
        p = np.maximum(p, clamp_pred)
    bad = int((v & (p <= 0)).sum())
    if bad:
        raise MetricInputError(
            f"mid_pred has {bad} non-positive values on valid pixels; ln is undefined there"
        )
    with np.errstate(invalid="ignore", divide="ignore"):
        err = 1e4 * np.abs(np.log(np.where(v, p, 1.0)) - np.log(np.where(v, g, 1.0)))
    return _reduce(*_per_image(err, v), reduction)


def epe3d(
    sf_pred: object, sf_gt: object, valid: object = None, reduction: Reduction = "image"
) -> float | np.ndarray:
    """Mean 3D endpoint error in metres over valid pixels."""
    p, g, v = _pair(sf_pred, sf_gt, valid, 3)
    return _reduce(*_per_image(_endpoint_error(p, g), v), reduction)


def acc3d(
    sf_pred: object,
    sf_gt: object,
    valid: object = None,
    threshold: float = ACC3D_THRESHOLD_M,
    relative: float | None = None,
    reduction: Reduction = "image",
) -> float | np.ndarray:
    """ACC in percent: valid pixels with 3D error < `threshold` m (RPEFlow's absolute rule), or,
    with `relative` (e.g. 0.05), error < `threshold` OR error < `relative * |gt|` (FlowNet3D)."""
    p, g, v = _pair(sf_pred, sf_gt, valid, 3)
    err = _endpoint_error(p, g)
    good = err < threshold
    if relative is not None:
        good |= err < relative * np.sqrt((g**2).sum(axis=1))
    return _reduce(*_per_image(100.0 * good, v), reduction)


def event_mask(events: object, sensor_size: tuple[int, int]) -> np.ndarray:
    """Bool `[H, W]`: pixels with at least one event. events: structured array with `x`, `y` fields."""
    ev = _np("events", events)
    if ev.dtype.names is None or "x" not in ev.dtype.names or "y" not in ev.dtype.names:
        raise MetricInputError(
            f"events must be a structured array with 'x' and 'y' fields, got dtype {ev.dtype}"
        )
    h, w = int(sensor_size[0]), int(sensor_size[1])
    if h <= 0 or w <= 0:
        raise MetricInputError(f"sensor_size must be (height, width) > 0, got {sensor_size}")
    x = ev["x"].astype(np.int64)
    y = ev["y"].astype(np.int64)
    out = int(((x < 0) | (x >= w) | (y < 0) | (y >= h)).sum())
    if out:
        raise MetricInputError(
            f"{out} of {ev.size} events lie outside the sensor (height, width) = ({h}, {w})"
        )
    mask = np.zeros((h, w), dtype=bool)
    mask[y, x] = True
    return mask


class MetricAccumulator:
    """Collects per-image metric values and valid counts over a data set (per recording, split ...).

    `means("image")` averages the per-image values (images without valid pixels skipped);
    `means("pixel")` weights them by valid-pixel count (pooled over all pixels). Keys: the names
    of `scoring.score_window`, e.g. `"epe"`, `"fl"`, `"1pe"`, `"log_mid"`, `"epe3d"`, `"s_epe"`.
    """

    def __init__(self) -> None:
        self._values: dict[str, list[np.ndarray]] = {}
        self._counts: dict[str, list[np.ndarray]] = {}

    def add(self, name: str, values: object, counts: object) -> None:
        """Add per-image `values [B]` with valid-pixel `counts [B]` under `name`."""
        v = np.atleast_1d(_np("values", values)).astype(np.float64)
        c = np.atleast_1d(_np("counts", counts)).astype(np.int64)
        if v.shape != c.shape or v.ndim != 1:
            raise MetricInputError(f"values shape {v.shape} does not match counts shape {c.shape} (both [B])")
        self._values.setdefault(name, []).append(v)
        self._counts.setdefault(name, []).append(c)

    def add_score(self, score: WindowScore) -> None:
        """Add every metric of one window's `scoring.score_window` result."""
        for name, value in score.values.items():
            self.add(name, value, score.counts[name])

    def means(self, reduction: Literal["image", "pixel"] = "image") -> dict[str, float]:
        """Data-set means per metric name (NaN for a metric without any valid pixel)."""
        return {
            k: float(_reduce(np.concatenate(self._values[k]), np.concatenate(self._counts[k]), reduction))
            for k in self._values
        }

    def num_images(self) -> dict[str, int]:
        """Number of images with at least one valid pixel, per metric name."""
        return {k: int((np.concatenate(c) > 0).sum()) for k, c in self._counts.items()}
