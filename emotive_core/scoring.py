"""One window's score: the metrics every command reports (`emotive-eval`, `emotive-bag process`,
training validation, the demo), computed by one function so that the same prediction gets the
same numbers everywhere. The formulas are those of `emotive_core.metrics`; the masks are decided
here (docs/design-choices.md, "Metrics"):

- flow metrics (`epe`, `fl`, `1pe` / `2pe` / `3pe`): `flow_valid` and a finite ground truth;
- `log_mid`: `mid_valid` (a finite `M_gt > 0`) and Expansion's `|ln M_gt| < ln 2`;
  `log_mid_all`: every valid `M_gt`;
- scene flow (`epe3d`, `acc3d` (< 5 cm), `acc3d_rel` (< 5 cm or < 5 %)): `flow_valid`,
  `mid_valid` and a finite depth > 0 (no `ln 2` rule: that rule is log-mid's comparison
  convention, not a limit of the 3D ground truth). Both scene flows are the metric scene flow
  of (flow, M) at the ground-truth depth and `K`, so EPE3D measures flow and M, not a depth source;
- with the window's events, each metric again over the pixels with an event (prefix `s_`, the
  paper's @S).

Predicted M is floored at `MID_FLOOR` before the log (a trained model's M is positive; a raw
network's may not be); a NaN prediction on a valid pixel gives a NaN score.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emotive_core.metrics import (
    ACC3D_REL,
    MetricInputError,
    acc3d,
    epe,
    epe3d,
    event_mask,
    fl_error,
    log_mid,
    mid_valid_mask,
    npe,
)

__all__ = ["EVENT_MASKED", "MID_FLOOR", "WindowScore", "WindowTruth", "score_window"]

#: Prefix of the metrics over the pixels with an event in the window (the paper's @S).
EVENT_MASKED = "s_"
#: Predicted motion in depth is floored here before `ln`.
MID_FLOOR = 1e-6


@dataclass(frozen=True)
class WindowTruth:
    """Ground truth of one window (numpy arrays or torch tensors).

    flow `[2, H, W]` px (non-finite where unknown); flow_valid `[H, W]` bool (None: everywhere);
    mid `[H, W]` M = Z1 / Z0 (None: no motion-in-depth truth); mid_valid `[H, W]` bool (None:
    everywhere); depth `[H, W]` m at the window start (<= 0 or non-finite where unknown) and K
    `[3, 3]` px intrinsics, both needed for the scene-flow metrics.
    """

    flow: object
    flow_valid: object = None
    mid: object = None
    mid_valid: object = None
    depth: object = None
    K: object = None


@dataclass(frozen=True)
class WindowScore:
    """values: metric name -> mean over the window's valid pixels (NaN where none); counts: name ->
    valid pixels. flow_valid / mid_valid / scene_valid `[H, W]`: the masks of the dense flow,
    log-mid and scene-flow metrics (None where not scored); scene_flow: (predicted, ground truth)
    metric scene flow `[3, H, W]` m (None where not scored)."""

    values: dict[str, float]
    counts: dict[str, int]
    flow_valid: np.ndarray
    mid_valid: np.ndarray | None = None
    scene_valid: np.ndarray | None = None
    scene_flow: tuple[np.ndarray, np.ndarray] | None = None


def _array(name: str, x: object, shape: tuple[int, ...] | None = None) -> np.ndarray:
    if hasattr(x, "detach"):  # torch.Tensor, without importing torch here
        x = x.detach().cpu().numpy()
    a = np.asarray(x)
    if shape is not None and a.shape != shape:
        raise MetricInputError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def _mask(name: str, valid: object, shape: tuple[int, ...]) -> np.ndarray:
    return np.ones(shape, bool) if valid is None else _array(name, valid, shape) != 0


def score_window(
    flow: object, mid: object, truth: WindowTruth, events: np.ndarray | None = None
) -> WindowScore:
    """Score a prediction of one window: flow `[2, H, W]` px, motion in depth `[H, W]`.

    Metrics: flow ones always, log-mid where `truth.mid` is given, scene flow where `truth.mid`,
    `truth.depth` and `truth.K` are; with `events` (EVENT_DTYPE, the window's) the same again
    over the pixels with an event (`s_` + name). Raises MetricInputError for mismatched shapes.
    """
    g_flow = _array("truth.flow", truth.flow).astype(np.float64)
    if g_flow.ndim != 3 or g_flow.shape[0] != 2:
        raise MetricInputError(f"truth.flow must be [2, H, W], got {g_flow.shape}")
    hw = g_flow.shape[1:]
    p_flow = _array("flow", flow, g_flow.shape).astype(np.float64)
    fv = _mask("truth.flow_valid", truth.flow_valid, hw) & np.isfinite(g_flow).all(axis=0)
    g_flow = np.where(fv, g_flow, 0.0)
    regions = {"": np.ones(hw, bool)}
    if events is not None:
        regions[EVENT_MASKED] = event_mask(events, hw)
    values: dict[str, float] = {}
    counts: dict[str, int] = {}

    def put(name: str, per_image: object, mask: np.ndarray) -> None:
        values[name] = float(np.asarray(per_image).reshape(-1)[0])
        counts[name] = int(mask.sum())

    for prefix, region in regions.items():
        m = fv & region
        put(prefix + "epe", epe(p_flow, g_flow, m, reduction="none"), m)
        put(prefix + "fl", fl_error(p_flow, g_flow, m, reduction="none"), m)
        for thr, v in npe(p_flow, g_flow, m, reduction="none").items():
            put(f"{prefix}{thr}pe", v, m)
    if truth.mid is None:
        return WindowScore(values, counts, fv)

    g_mid = _array("truth.mid", truth.mid, hw).astype(np.float64)
    # floored in the prediction's own dtype (float32 for every model here), NaN stays NaN
    p_mid = np.maximum(_array("mid", mid, hw), MID_FLOOR).astype(np.float64)
    mv = _mask("truth.mid_valid", truth.mid_valid, hw) & np.isfinite(g_mid) & (g_mid > 0)
    g_mid = np.where(mv, g_mid, 1.0)
    expansion = mid_valid_mask(g_mid, mv)
    for prefix, region in regions.items():
        for name, m in (("log_mid", expansion & region), ("log_mid_all", mv & region)):
            put(prefix + name, log_mid(p_mid, g_mid, m, reduction="none"), m)
    if truth.depth is None or truth.K is None:
        return WindowScore(values, counts, fv, expansion)

    from emotive_core.scene_flow import metric_scene_flow  # torch: imported where scene flow is scored

    depth = _array("truth.depth", truth.depth, hw).astype(np.float64)
    sv = fv & mv & np.isfinite(depth) & (depth > 0)
    z = np.where(sv, depth, 1.0)
    K = _array("truth.K", truth.K, (3, 3)).astype(np.float64)
    sf_pred = metric_scene_flow(p_flow, p_mid, K, z).numpy()
    sf_gt = metric_scene_flow(g_flow, g_mid, K, z).numpy()
    for prefix, region in regions.items():
        m = sv & region
        put(prefix + "epe3d", epe3d(sf_pred, sf_gt, m, reduction="none"), m)
        put(prefix + "acc3d", acc3d(sf_pred, sf_gt, m, reduction="none"), m)
        put(prefix + "acc3d_rel", acc3d(sf_pred, sf_gt, m, relative=ACC3D_REL, reduction="none"), m)
    return WindowScore(values, counts, fv, expansion, sv, (sf_pred, sf_gt))
