"""Pictures for training and evaluation: flow / motion-in-depth colour maps, pred-vs-GT panels,
loss curves, error vs motion amplitude, per-condition bars. Matplotlib with the Agg canvas only
(no pyplot state, no display); every PNG is written atomically."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import TypeAlias

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from emotive_core.colour_wheel import flow_to_rgb  # the one flow colour map
from emotive_core.errors import EmotiveError
from emotive_core.io_utils import atomic_write

#: A 1-D series of numbers (steps, values, bin edges): a sequence or an array.
Series: TypeAlias = Sequence[float] | np.ndarray

__all__ = [
    "VizError",
    "flow_to_rgb",
    "mid_to_rgb",
    "save_figure",
    "save_sample_panel",
    "save_loss_curves",
    "save_error_vs_amplitude",
    "save_condition_bars",
]


class VizError(EmotiveError):
    """An array handed to a plotting function has the wrong shape or content."""


def _as_hw2(flow: np.ndarray, name: str = "flow") -> np.ndarray:
    """Accept `[2, H, W]` or `[H, W, 2]` and return float64 `[H, W, 2]`."""
    a = np.asarray(flow, dtype=np.float64)
    if a.ndim == 3 and a.shape[0] == 2 and a.shape[-1] != 2:
        a = np.moveaxis(a, 0, -1)
    if a.ndim != 3 or a.shape[-1] != 2:
        raise VizError(f"{name} must be [2, H, W] or [H, W, 2], got shape {tuple(np.shape(flow))}")
    return a


def mid_to_rgb(
    mid: np.ndarray, limit: float = math.log(2.0), valid: np.ndarray | None = None, cmap: str = "RdBu_r"
) -> np.ndarray:
    """Motion in depth `M = Z1/Z0` `[H, W]` -> uint8 `[H, W, 3]`, diverging map on `ln M` centred on
    `M = 1` (white), saturating at `|ln M| = limit`. Red: receding (`M > 1`), blue: approaching.
    Pixels outside `valid`, non-finite or `M <= 0` are black."""
    m = np.asarray(mid, dtype=np.float64)
    if m.ndim == 3 and m.shape[0] == 1:
        m = m[0]
    if m.ndim != 2:
        raise VizError(f"motion in depth must be [H, W] or [1, H, W], got shape {tuple(np.shape(mid))}")
    if not limit > 0:
        raise VizError(f"limit must be > 0 (|ln M| at saturation), got {limit}")
    ok = np.isfinite(m) & (m > 0)
    if valid is not None:
        v = np.asarray(valid, dtype=bool)
        if v.shape != ok.shape:
            raise VizError(f"valid mask shape {v.shape} does not match motion in depth {ok.shape}")
        ok &= v
    logm = np.log(np.where(ok, m, 1.0))
    rgba = colormaps[cmap](Normalize(-limit, limit, clip=True)(logm))
    rgb = (rgba[..., :3] * 255.0 + 0.5).astype(np.uint8)
    rgb[~ok] = 0
    return rgb


def save_figure(fig: Figure, path: str | os.PathLike[str], dpi: int = 100) -> None:
    """Render `fig` with the Agg canvas and write it to `path` (PNG) atomically."""
    FigureCanvasAgg(fig)
    with atomic_write(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)


def save_sample_panel(
    path: str | os.PathLike[str],
    pred_flow: np.ndarray,
    gt_flow: np.ndarray,
    pred_mid: np.ndarray | None = None,
    gt_mid: np.ndarray | None = None,
    flow_valid: np.ndarray | None = None,
    mid_valid: np.ndarray | None = None,
    events_image: np.ndarray | None = None,
    title: str = "",
) -> None:
    """A side-by-side panel: [events] | predicted flow | GT flow (one row), and predicted | GT
    motion in depth on a second row when given. Flows are `[2, H, W]` pixels; `M` is `[H, W]`;
    `events_image` is any `[H, W]` float image (e.g. signed event counts)."""
    gt = _as_hw2(gt_flow, "gt_flow")
    pr = _as_hw2(pred_flow, "pred_flow")
    if gt.shape != pr.shape:
        raise VizError(f"pred_flow {pr.shape} and gt_flow {gt.shape} differ in shape")
    gmag = np.linalg.norm(np.where(np.isfinite(gt), gt, 0.0), axis=-1)
    if flow_valid is not None:
        gmag = np.where(np.asarray(flow_valid, dtype=bool), gmag, 0.0)
    scale = max(float(gmag.max()) if gmag.size else 0.0, 1.0)
    has_mid = pred_mid is not None and gt_mid is not None
    cols = 3 if events_image is not None else 2
    rows = 2 if has_mid else 1
    h, w = gt.shape[:2]
    fig = Figure(figsize=(3.2 * cols, 3.2 * rows * h / max(w, 1) + 0.6 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    c0 = 0
    if events_image is not None:
        ev = np.asarray(events_image, dtype=np.float64)
        lim = max(float(np.abs(ev).max()) if ev.size else 0.0, 1e-6)
        axes[0, 0].imshow(ev, cmap="gray", vmin=-lim, vmax=lim)
        axes[0, 0].set_title("events")
        if rows == 2:
            axes[1, 0].axis("off")
        c0 = 1
    axes[0, c0].imshow(flow_to_rgb(pr, scale))
    axes[0, c0].set_title("flow: prediction")
    axes[0, c0 + 1].imshow(flow_to_rgb(gt, scale, flow_valid))
    axes[0, c0 + 1].set_title(f"flow: ground truth (wheel {scale:.0f} px)")
    if pred_mid is not None and gt_mid is not None:  # has_mid
        axes[1, c0].imshow(mid_to_rgb(pred_mid))
        axes[1, c0].set_title("M: prediction")
        axes[1, c0 + 1].imshow(mid_to_rgb(gt_mid, valid=mid_valid))
        axes[1, c0 + 1].set_title("M: ground truth (ln M in +-ln 2)")
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)


def save_loss_curves(
    path: str | os.PathLike[str],
    train: Mapping[str, tuple[Series, Series]],
    panels: Mapping[str, tuple[Series, Series]] | None = None,
    title: str = "training",
) -> None:
    """Loss curves: `train` maps a name to `(steps, values)` (one log-scale panel); `panels` maps a
    panel title (e.g. "validation EPE (px)") to `(steps, values)`, one extra panel each."""
    val = dict(panels or {})
    n = 1 + len(val)
    fig = Figure(figsize=(5.0 * n, 3.6))
    axes = fig.subplots(1, n, squeeze=False)[0]
    ax = axes[0]
    for name, (steps, values) in train.items():
        y = np.asarray(values, dtype=np.float64)
        if y.size:
            ax.plot(np.asarray(steps), y, label=name, linewidth=1.0)
    if any(np.any(np.asarray(v, dtype=np.float64) > 0) for _, v in train.values()):
        ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    if train:
        ax.legend(fontsize=8)
    for ax, (name, (steps, values)) in zip(axes[1:], val.items(), strict=True):
        y = np.asarray(values, dtype=np.float64)
        ax.plot(np.asarray(steps), y, marker="o" if y.size < 50 else None, markersize=3, linewidth=1.0)
        ax.set_xlabel("step")
        ax.set_title(name)
    fig.tight_layout()
    save_figure(fig, path)


def save_error_vs_amplitude(
    path: str | os.PathLike[str],
    bin_edges: Series,
    curves: Mapping[str, tuple[Series, Series]],
    ylabel: str = "EPE (px)",
    title: str = "error vs motion amplitude",
) -> None:
    """Error against ground-truth flow magnitude (pixels per window), like the paper's
    supplementary figure: `curves` maps a model name to `(mean, std)` per bin (NaN for an empty
    bin); drawn as a line with a +-std band."""
    edges = np.asarray(bin_edges, dtype=np.float64)
    centres = 0.5 * (edges[:-1] + edges[1:])
    fig = Figure(figsize=(6.0, 4.0))
    ax = fig.subplots()
    for name, (mean, std) in curves.items():
        m = np.asarray(mean, dtype=np.float64)
        s = np.asarray(std, dtype=np.float64)
        if m.shape != centres.shape or s.shape != centres.shape:
            raise VizError(
                f"curve {name!r}: mean {m.shape} / std {s.shape} must have one value per bin "
                f"({centres.size} bins)"
            )
        (line,) = ax.plot(centres, m, marker="o", markersize=3, label=name)
        ax.fill_between(centres, m - s, m + s, alpha=0.2, color=line.get_color())
    ax.set_xlabel("ground-truth flow magnitude (px / window)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if curves:
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def save_condition_bars(
    path: str | os.PathLike[str],
    values: Mapping[str, Mapping[str, float]],
    metric: str,
    title: str | None = None,
) -> None:
    """Grouped bars: `values[model][condition]` of one metric, one group per condition."""
    conditions = sorted({c for per in values.values() for c in per})
    models = list(values)
    fig = Figure(figsize=(max(5.0, 1.1 * len(conditions) * max(1, len(models)) * 0.6 + 2), 3.8))
    ax = fig.subplots()
    width = 0.8 / max(1, len(models))
    x = np.arange(len(conditions))
    for i, name in enumerate(models):
        y = [float(values[name].get(c, np.nan)) for c in conditions]
        ax.bar(x + (i - (len(models) - 1) / 2) * width, y, width, label=name)
    ax.set_xticks(x, conditions)
    ax.set_ylabel(metric)
    ax.set_title(title or f"{metric} per condition")
    if models:
        ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)
