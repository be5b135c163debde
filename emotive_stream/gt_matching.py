"""Predictions matched to ground truth by stamp, scored by `emotive_core.scoring.score_window`.

Used by `emotive-bag process` (GT topics of the input bag) and the demo (the node's recorded
outputs against the input bag's GT). Pure numpy: no ROS.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from emotive_core.errors import EmotiveError

__all__ = ["MAX_UNMATCHED", "GtEvaluator", "GtMatchError"]


class GtMatchError(EmotiveError):
    """An unknown GT kind, or a prediction and its GT of different sizes."""


def _nearest(keys: list[int], value: int, tol: int) -> int | None:
    i = bisect.bisect_left(keys, value)
    best = None
    for j in (i - 1, i):
        if (
            0 <= j < len(keys)
            and abs(keys[j] - value) <= tol
            and (best is None or abs(keys[j] - value) < abs(best - value))
        ):
            best = keys[j]
    return best


#: At most this many predictions wait for GT, and GT images per kind for a prediction (memory:
#: one window's arrays each, ~11 MB at 640x480 with events); the oldest go first.
MAX_UNMATCHED = 32


@dataclass
class _Pending:
    stamp_ns: int
    window_us: int
    flow: np.ndarray
    mid: np.ndarray
    events: np.ndarray | None
    K: np.ndarray | None


class GtEvaluator:
    """Match predictions to ground truth by stamp and accumulate the metrics of section 4.1.

    GT flow / motion in depth are stamped at the window end (= the prediction's stamp), GT depth
    at the window start. Invalid GT is NaN (flow, M) or 0 (depth). Each matched window is scored
    by `emotive_core.scoring.score_window` (the metrics and masks of `emotive-eval`), dense and,
    when the window's events are given, event-masked (`s_` prefix). `keep_pairs` keeps the last
    matched (pred, GT) arrays for figures.
    """

    def __init__(self, tolerance_us: int = 10_000, keep_pairs: int = 0) -> None:
        from emotive_core.metrics import MetricAccumulator

        self.tolerance_ns = int(tolerance_us) * 1000
        self.acc = MetricAccumulator()
        self.gt: dict[str, dict[int, np.ndarray]] = {"flow": {}, "motion_in_depth": {}, "depth": {}}
        self.gt_count = {k: 0 for k in self.gt}
        self.pending: list[_Pending] = []
        self.rows: list[dict[str, Any]] = []
        self.predictions = 0
        self.keep_pairs = keep_pairs
        self.pairs: list[dict[str, Any]] = []
        self.dropped_unmatched = 0  # predictions given up on (no GT within the horizon)
        self._horizon_ns = 10 * max(self.tolerance_ns, 100_000_000)

    @property
    def has_gt(self) -> bool:
        """True once any GT flow arrived."""
        return self.gt_count["flow"] > 0

    def add_gt(self, kind: str, stamp_ns: int, array: np.ndarray) -> None:
        """GT `kind` (flow [2, H, W] / motion_in_depth [H, W] / depth [H, W]) at `stamp_ns`."""
        if kind not in self.gt:
            raise GtMatchError(f"GT kind {kind!r}: expected one of {', '.join(self.gt)}")
        self.gt[kind][int(stamp_ns)] = array
        self.gt_count[kind] += 1
        self._retry()
        # predictions far older than this GT will never match (stamps grow in a bag)
        old = [p for p in self.pending if p.stamp_ns < int(stamp_ns) - self._horizon_ns]
        if old:
            self.dropped_unmatched += len(old)
            self.pending = [p for p in self.pending if p.stamp_ns >= int(stamp_ns) - self._horizon_ns]
        if len(self.gt[kind]) > MAX_UNMATCHED:
            del self.gt[kind][min(self.gt[kind])]

    def add_prediction(
        self,
        stamp_ns: int,
        window_us: int,
        flow: np.ndarray,
        mid: np.ndarray,
        events: np.ndarray | None = None,
        K: np.ndarray | None = None,
    ) -> None:
        """A prediction of the window ending at `stamp_ns` (flow [2, H, W] px, M [H, W])."""
        self.predictions += 1
        p = _Pending(int(stamp_ns), int(window_us), flow, mid, events, K)
        if not self._try(p):
            self.pending.append(p)
            if len(self.pending) > MAX_UNMATCHED:
                del self.pending[0]
                self.dropped_unmatched += 1
            self._prune(p.stamp_ns)  # GT far older than this prediction will never match either

    def _retry(self) -> None:
        if self.pending:
            self.pending = [p for p in self.pending if not self._try(p)]

    def _take(self, kind: str, stamp_ns: int) -> tuple[int, np.ndarray] | None:
        pool = self.gt[kind]
        key = _nearest(sorted(pool), stamp_ns, self.tolerance_ns)
        return None if key is None else (key, pool[key])

    def _try(self, p: _Pending) -> bool:
        from emotive_core.scoring import WindowTruth, score_window

        hit = self._take("flow", p.stamp_ns)
        if hit is None:
            return False
        gt_stamp, gt_flow = hit
        del self.gt["flow"][gt_stamp]
        if p.flow.shape != gt_flow.shape:
            raise GtMatchError(f"prediction {p.flow.shape} and GT flow {gt_flow.shape} differ in size")
        gmid = depth = None
        mid_hit = self._take("motion_in_depth", gt_stamp)
        if mid_hit is not None:
            del self.gt["motion_in_depth"][mid_hit[0]]
            gmid = mid_hit[1]
            depth_hit = self._take("depth", gt_stamp - p.window_us * 1000)
            if depth_hit is not None and p.K is not None:
                del self.gt["depth"][depth_hit[0]]
                depth = depth_hit[1]
        score = score_window(p.flow, p.mid, WindowTruth(gt_flow, None, gmid, None, depth, p.K), p.events)
        self.acc.add_score(score)
        row: dict[str, Any] = {"stamp_ns": p.stamp_ns, "gt_offset_us": (p.stamp_ns - gt_stamp) / 1000.0}
        row.update({k: score.values[k] for k in ("epe", "log_mid", "epe3d") if k in score.values})
        self.rows.append(row)
        if self.keep_pairs:
            self.pairs.append(
                {
                    "stamp_ns": p.stamp_ns,
                    "flow": p.flow,
                    "gt_flow": gt_flow,
                    "mid": p.mid,
                    "gt_mid": gmid,
                    "mid_valid": score.mid_valid,
                    "K": p.K,
                    "depth": depth,
                    "scene_flow": score.scene_flow,
                    "scene_valid": score.scene_valid,
                }
            )
            del self.pairs[: -self.keep_pairs]
        self._prune(gt_stamp)
        return True

    def _prune(self, stamp_ns: int) -> None:
        """Drop GT far older than the last match (windows the predictor never produced)."""
        horizon = stamp_ns - self._horizon_ns
        for pool in self.gt.values():
            for k in [k for k in pool if k < horizon]:
                del pool[k]

    def report(self) -> dict[str, Any]:
        """Means (per image, and pooled over pixels), counts and one row per matched window."""
        means = self.acc.means("image")
        pooled = self.acc.means("pixel")
        return {
            "predictions": self.predictions,
            "gt_windows": self.gt_count["flow"],
            "matched": len(self.rows),
            "unmatched_predictions": len(self.pending) + self.dropped_unmatched,
            "match_tolerance_us": self.tolerance_ns / 1000.0,
            "metrics": {k: _finite(v) for k, v in sorted(means.items())},
            "metrics_pixel_pooled": {k: _finite(v) for k, v in sorted(pooled.items())},
            "images_per_metric": self.acc.num_images(),
            "windows": [
                {k: _finite(v) if isinstance(v, float) else v for k, v in r.items()} for r in self.rows
            ],
        }


def _finite(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)
