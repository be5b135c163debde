"""Training logs in the out dir: `train_log.csv`, `val_log.csv`, `log.json` and `loss_curve.png`."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from emotive_core.io_utils import atomic_write

if TYPE_CHECKING:  # viz (matplotlib) is imported when the curves are drawn
    from emotive_core.viz import Series


def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, restval="")
    w.writeheader()
    w.writerows(rows)
    with atomic_write(path) as tmp:
        tmp.write_text(buf.getvalue())


def _parse_number(v: str | None) -> int | float:
    if v in ("", None):
        return math.nan
    try:
        return int(v)
    except ValueError:
        return float(v)


def read_log(path: Path, max_step: int) -> list[dict[str, Any]]:
    """The rows of a CSV log written by `write_logs` up to step `max_step` (numbers parsed; a resume)."""
    if not path.exists():
        return []
    rows = []
    with path.open(newline="") as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = {k: _parse_number(v) for k, v in r.items()}
            if row["step"] <= max_step:
                rows.append(row)
    return rows



def _smooth(y: np.ndarray, k: int) -> np.ndarray:
    if k <= 1 or y.size < k:
        return y
    c = np.cumsum(np.insert(y, 0, 0.0))
    head = c[1:k] / np.arange(1, k)
    return np.concatenate([head, (c[k:] - c[:-k]) / k])


def write_logs(out: Path, train_rows: list[dict[str, Any]], val_rows: list[dict[str, Any]],
                summary: dict[str, Any], smooth: int, lambda_t: float) -> None:
    """The CSV logs, `log.json` (`summary` + the validation rows) and the loss curves (curves smoothed
    over `smooth` steps; `lambda_t` scales the L_t curve as it enters the loss)."""
    from emotive_core.viz import save_loss_curves

    _write_csv(out / "train_log.csv", train_rows)
    if val_rows:
        _write_csv(out / "val_log.csv", val_rows)
    with atomic_write(out / "log.json") as tmp:
        tmp.write_text(json.dumps({**summary, "validation": val_rows}, indent=2, default=float))
    if train_rows:
        steps = np.array([r["step"] for r in train_rows])
        curves: dict[str, tuple[Series, Series]] = {}
        loss = np.array([r["loss"] for r in train_rows], dtype=np.float64)
        curves["loss"] = (steps, loss)
        if smooth > 1 and loss.size > smooth:
            curves[f"loss (mean of {smooth})"] = (steps, _smooth(loss, smooth))
        def column(key: str) -> np.ndarray:
            return np.array([r.get(key, math.nan) for r in train_rows], dtype=np.float64)

        for key in ("flow", "mid", "flow_taus", "views"):
            if f"loss_{key}" in train_rows[-1]:
                curves[f"L_{key}"] = (steps, _smooth(column(f"loss_{key}"), smooth))
        if "loss_temporal" in train_rows[-1]:
            lam = float(lambda_t)
            curves["lambda_t * L_t"] = (steps, _smooth(lam * column("loss_temporal"), smooth))
        panels: dict[str, tuple[Series, Series]] = {}
        if "loss_epe" in train_rows[-1]:
            panels[f"training EPE (px, mean of {smooth})"] = (steps, _smooth(column("loss_epe"), smooth))
        for k, label in (("epe", "validation EPE (px)"), ("log_mid", "validation log-mid")):
            if val_rows and k in val_rows[-1]:
                panels[label] = ([r["step"] for r in val_rows], [r[k] for r in val_rows])
        save_loss_curves(out / "loss_curve.png", curves, panels)

