"""`emotive-eval --unlabelled`: label-free scores of a model on recordings, with a report and pictures.

Per 100 ms window and per recording (median over windows): FWL plain and blurred of the model's
trajectory warp and linear warp (flow at tau = 1), of zero flow and of the best global translation.
Out dir: `unlabelled.json`, `unlabelled.md`, `<recording>_iwe.png` (the middle window's images of
warped events), `<recording>_fwl.png` (blurred FWL over time).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from emotive_core.io_utils import atomic_write
from emotive_core.model.inference import Emotive
from emotive_core.unsupervised.score import METHODS, WindowScore, score_window, summarise
from emotive_core.unsupervised.windows import WINDOW_US, load_events, window_starts

#: method names in the report's tables
LABELS = {
    "model_trajectory": "model T(tau_e)",
    "model_linear": "model tau F",
    "zero": "zero flow",
    "global_translation": "global translation",
}


def score_recording(
    model: Emotive,
    path: str | os.PathLike[str],
    window_us: int = WINDOW_US,
    input_scale: float | None = None,
    sensor_size: tuple[int, int] | None = None,
    progress: bool = False,
) -> tuple[dict[str, Any], WindowScore | None]:
    """Scores of every whole window of the recording after its first (the model's previous window);
    returns the JSON-able result and the middle window's score with its images (for the picture)."""
    events, size = load_events(path, sensor_size)
    starts = (
        window_starts(int(events["t"][0]) + window_us, int(events["t"][-1]), window_us) if events.size else []
    )
    mid = starts[len(starts) // 2] if starts else None
    it: Any = starts
    if progress:
        from tqdm import tqdm

        it = tqdm(starts, desc=Path(path).stem, unit="window", dynamic_ncols=True, leave=False)
    scores = [
        score_window(model, events, size, t0, window_us, input_scale, True, keep_images=t0 == mid)
        for t0 in it
    ]
    middle = next((s for s in scores if s.images), None)
    result = {
        "path": str(path),
        "sensor_size": list(size),
        "events": int(events.size),
        "windows": [s.row() for s in scores],
        "median": summarise(scores),
    }
    return result, middle


def markdown(report: dict[str, Any]) -> str:
    """Per-recording medians (blurred and plain FWL) and the per-window blurred FWL."""
    lines = [
        f"# emotive-eval --unlabelled: {report['model']}",
        "",
        f"Flow-warp loss (Stoffregen et al. 2020) over {report['window_us'] / 1e3:g} ms windows, median "
        "over windows; blurred: both images blurred by a Gaussian of sigma 1 px. Above 1 the warp "
        "sharpens the events (zero flow gives 1).",
        "",
        "| recording | windows | "
        + " | ".join(f"{LABELS[m]} blurred" for m in METHODS)
        + " | "
        + " | ".join(f"{LABELS[m]} plain" for m in METHODS)
        + " |",
        "|---|---|" + "---|" * (2 * len(METHODS)),
    ]
    for name, r in report["recordings"].items():
        m = r["median"]
        cells = [_fmt(m.get(f"{k}_{kind}")) for kind in ("blurred", "plain") for k in METHODS]
        lines.append(f"| {name} | {int(m['windows'])} | " + " | ".join(cells) + " |")
    for name, r in report["recordings"].items():
        lines += [
            "",
            f"## {name}: blurred FWL per window",
            "",
            "| t0 (s) | events | " + " | ".join(LABELS[m] for m in METHODS) + " | baseline v (px) |",
            "|---|---|" + "---|" * (len(METHODS) + 1),
        ]
        for w in r["windows"]:
            v = f"({w['baseline_vx']:.1f}, {w['baseline_vy']:.1f})" if "baseline_vx" in w else "-"
            lines.append(
                f"| {w['t0_us'] / 1e6:.2f} | {w['events']} | "
                + " | ".join(_fmt(w.get(f"{m}_blurred")) for m in METHODS)
                + f" | {v} |"
            )
    return "\n".join(lines) + "\n"


def _fmt(v: Any) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.3f}"


def evaluate_unlabelled(
    model: Emotive,
    model_name: str,
    paths: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    window_us: int = WINDOW_US,
    input_scale: float | None = None,
    sensor_size: tuple[int, int] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Score `model` on every recording of `paths` (`FILE[:HxW]`; the size is for a file that holds
    none, `sensor_size` the fallback) and write the report into `out_dir`."""
    from emotive_core.recordings.base import split_recording_spec
    from emotive_core.unsupervised.pictures import save_fwl_over_time, save_iwe_panel

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {
        "model": model_name,
        "window_us": window_us,
        "input_scale": input_scale or "auto",
        "recordings": {},
    }
    for spec in paths:
        path, given = split_recording_spec(str(spec))
        name = Path(path).stem
        result, middle = score_recording(model, path, window_us, input_scale, given or sensor_size, progress)
        report["recordings"][name] = result
        if middle is not None:
            save_iwe_panel(
                out / f"{name}_iwe.png",
                middle.images,
                {k: f.blurred for k, f in middle.fwl.items()},
                f"{name}, window at {middle.t0_us / 1e6:.2f} s",
            )
        rows = result["windows"]
        if rows:
            save_fwl_over_time(
                out / f"{name}_fwl.png",
                [w["t0_us"] / 1e6 for w in rows],
                {LABELS[m]: [w.get(f"{m}_blurred", math.nan) for w in rows] for m in METHODS},
                f"{name}: blurred flow-warp loss per {window_us / 1e3:g} ms window",
            )
    from emotive_core.evaluate import _nan_to_none

    with atomic_write(out / "unlabelled.json") as tmp:
        tmp.write_text(json.dumps(_nan_to_none(report), indent=2))
    with atomic_write(out / "unlabelled.md") as tmp:
        tmp.write_text(markdown(report))
    return report


def summary_lines(report: dict[str, Any]) -> list[str]:
    """One line per recording: median blurred FWL of each warp."""
    return [
        f"{name}: "
        + ", ".join(f"{LABELS[m]} {_fmt(r['median'].get(f'{m}_blurred'))}" for m in METHODS)
        + f" (blurred FWL, median of {int(r['median']['windows'])} windows)"
        for name, r in report["recordings"].items()
    ]
