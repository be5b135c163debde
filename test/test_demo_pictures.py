"""The demo's pictures carry their keys: colour wheel, M colour bar, arrow scale."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from emotive_core.scoring import WindowTruth, score_window
from emotive_ros.demo import _pictures, arrow_key_length


@pytest.mark.parametrize(
    ("lengths", "key"), [([0.3, 0.4, 0.5], 0.5), ([1.7], 2.0), ([0.034], 0.05), ([12.0], 10.0)]
)
def test_arrow_key_is_a_round_length_near_the_90th_percentile(lengths: list[float], key: float) -> None:
    assert arrow_key_length(np.asarray(lengths)) == pytest.approx(key)


def test_pictures_have_a_key_panel(tmp_path: Path) -> None:
    from PIL import Image

    H, W = 48, 64
    yy, xx = np.mgrid[0:H, 0:W]
    gt = np.stack([(xx - 32) / 8.0, (yy - 24) / 8.0]).astype(np.float32)
    K = np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]])
    depth, gt_mid, mid = np.full((H, W), 5.0), np.full((H, W), 0.9), np.full((H, W), 0.95)
    score = score_window(0.9 * gt, mid, WindowTruth(gt, None, gt_mid, None, depth, K))  # as GtEvaluator
    pair = {
        "gt_flow": gt,
        "flow": 0.9 * gt,
        "stamp_ns": 10**9,
        "gt_mid": gt_mid,
        "mid": mid,
        "mid_valid": score.mid_valid,
        "depth": depth,
        "scene_flow": score.scene_flow,
        "scene_valid": score.scene_valid,
    }
    paths = _pictures(tmp_path, pair, K)
    assert [p.name for p in paths] == ["flow.png", "motion_in_depth.png", "scene_flow_bev.png"]
    flow = np.asarray(Image.open(tmp_path / "flow.png").convert("RGB")).astype(int)
    # the key (right fifth of the picture) holds the wheel's saturated hues: red, green, blue
    key = flow[:, int(flow.shape[1] * 0.8) :].reshape(-1, 3)
    for c in range(3):
        others = [o for o in range(3) if o != c]
        assert ((key[:, c] > 200) & (key[:, others].max(axis=1) < 80)).any(), c
    mid = np.asarray(Image.open(tmp_path / "motion_in_depth.png").convert("RGB")).astype(int)
    bar = mid[:, int(mid.shape[1] * 0.8) :].reshape(-1, 3)
    assert ((bar[:, 0] > 100) & (bar[:, 2] < 60)).any() and ((bar[:, 2] > 100) & (bar[:, 0] < 60)).any()
