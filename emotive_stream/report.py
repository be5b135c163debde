"""The metrics report of `GtEvaluator.report()`: `OUT.metrics.json` and a markdown table."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["metrics_markdown", "report_paths", "write_report"]


def report_paths(out: str | Path) -> tuple[Path, Path]:
    """(`OUT.metrics.json`, `OUT.metrics.md`) next to the output bag folder."""
    out = Path(out)
    return out.parent / f"{out.name}.metrics.json", out.parent / f"{out.name}.metrics.md"


_METRIC_ROWS = (
    ("epe", "EPE (px)"),
    ("fl", "Fl (%)"),
    ("1pe", "1PE (%)"),
    ("3pe", "3PE (%)"),
    ("log_mid", "log-mid (1e4 x mean abs ln-ratio)"),
    ("epe3d", "EPE3D (m)"),
    ("acc3d", "ACC@0.05 (%)"),
)


def metrics_markdown(report: dict[str, Any], title: str = "EMoTive metrics") -> str:
    """A markdown table (dense and event-masked) of `GtEvaluator.report()`."""
    from emotive_core.scoring import EVENT_MASKED

    m = report["metrics"]
    has_ev = any(k.startswith(EVENT_MASKED) for k in m)

    def fmt(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3f}"

    lines = [f"# {title}", ""]
    for key in ("model", "input", "output", "event_topic"):
        if key in report:
            lines.append(f"- {key}: {report[key]}")
    if report.get("output_topics"):
        lines.append(f"- output topics: {', '.join(report['output_topics'].values())}")
    lines.append(
        f"- windows: {report['predictions']} predicted, {report['gt_windows']} with GT, "
        f"{report['matched']} matched (stamps within {report['match_tolerance_us']:.0f} us)"
    )
    if report.get("random_init"):
        lines.append(
            "- **the model is RANDOMLY INITIALISED (no trained weights): these numbers are meaningless**"
        )
    lines += [
        "",
        "| metric | dense | event-masked |" if has_ev else "| metric | dense |",
        "|---|---:|---:|" if has_ev else "|---|---:|",
    ]
    for key, label in _METRIC_ROWS:
        if key not in m:
            continue
        cells = [label, fmt(m[key])] + ([fmt(m.get(EVENT_MASKED + key))] if has_ev else [])
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def write_report(report: dict[str, Any], json_path: Path, md_path: Path, *, overwrite: bool = True) -> None:
    """Write the report as JSON and markdown, each atomically."""
    from emotive_core.io_utils import atomic_write

    with atomic_write(json_path, overwrite=overwrite) as tmp:
        tmp.write_text(json.dumps(report, indent=2, default=_json_default) + "\n")
    with atomic_write(md_path, overwrite=overwrite) as tmp:
        tmp.write_text(metrics_markdown(report))


def _json_default(obj: object) -> object:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
