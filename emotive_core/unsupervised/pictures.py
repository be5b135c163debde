"""Pictures of the label-free scores: IWEs side by side, FWL over time (Agg canvas, atomic PNGs)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from emotive_core.viz import save_figure

#: panel titles of the IWE picture, in order (keys of `WindowScore.images`)
IWE_PANELS = (
    ("zero", "unwarped"),
    ("model_trajectory", "model (trajectory)"),
    ("model_linear", "model (flow at tau = 1)"),
    ("global_translation", "global translation"),
)


def save_iwe_panel(
    path: str | os.PathLike[str], images: Mapping[str, np.ndarray], fwl: Mapping[str, float], title: str
) -> None:
    """Images of warped events (event counts per pixel, grey = 0, darker = more events, one scale
    for all panels: the 99.5th percentile of the unwarped image) with each warp's blurred FWL."""
    panels = [(k, t) for k, t in IWE_PANELS if k in images]
    fig = Figure(figsize=(3.2 * len(panels), 3.0))
    vmax = max(1.0, float(np.percentile(images["zero"], 99.5)))
    for i, (key, name) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        ax.imshow(images[key], cmap="gray_r", vmin=0.0, vmax=vmax, interpolation="nearest")
        ax.set_title(f"{name}\nFWL blurred {fwl[key]:.3f}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{title} (key: events per pixel, 0 white .. >= {vmax:.0f} black)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=80)


def save_fwl_over_time(
    path: str | os.PathLike[str], t_s: Sequence[float], series: Mapping[str, Sequence[float]], title: str
) -> None:
    """Blurred FWL per window against the window start (s), one line per warp; 1 = zero flow."""
    fig = Figure(figsize=(6.0, 3.0))
    ax = fig.add_subplot(1, 1, 1)
    for name, ys in series.items():
        ax.plot(t_s, ys, marker="o", markersize=3, label=name)
    ax.axhline(1.0, color="k", linewidth=0.6, linestyle=":")
    ax.set_xlabel("window start (s)")
    ax.set_ylabel("FWL, blurred (1 = zero flow)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=80)
