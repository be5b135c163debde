"""`score_window`, the one scoring rule: analytic windows with known EPE, Fl, NPE, log-mid, EPE3D and
ACC; the masks; and `emotive-eval` and `emotive-bag process` giving the same numbers on the same window."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from emotive_core.events import EVENT_DTYPE
from emotive_core.metrics import MetricAccumulator, MetricInputError
from emotive_core.scoring import MID_FLOOR, WindowTruth, score_window

# One 1 x 3 window: gt flow (0,0) (10,0) (100,0); pred errors 5, 4, 4 (|gt| 0, 10, 100)
GT_FLOW = np.zeros((2, 1, 3))
GT_FLOW[0, 0] = [0.0, 10.0, 100.0]
PRED_FLOW = GT_FLOW.copy()
PRED_FLOW[0, 0, 0] = 3.0
PRED_FLOW[1, 0] = 4.0
# Camera: f = 1, principal point at pixel (1, 0): the rays of x = 0, 1, 2 are (x - 1, 0, 1)
K = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


def test_flow_metrics_of_a_known_window() -> None:
    s = score_window(PRED_FLOW, np.ones((1, 3)), WindowTruth(GT_FLOW))
    assert s.values["epe"] == pytest.approx(13 / 3) and s.counts["epe"] == 3
    # Fl: 5 > 3 and > 0 yes; 4 > 3 and > 0.5 yes; 4 > 3 but not > 5 (5 % of 100): 2 of 3
    assert s.values["fl"] == pytest.approx(200 / 3)
    assert (s.values["1pe"], s.values["2pe"], s.values["3pe"]) == (100.0, 100.0, 100.0)
    assert "log_mid" not in s.values and "epe3d" not in s.values  # no M truth: flow metrics only
    # flow_valid and a non-finite ground truth both take a pixel out
    gt = GT_FLOW.copy()
    gt[1, 0, 0] = np.nan
    s = score_window(PRED_FLOW, np.ones((1, 3)), WindowTruth(gt, flow_valid=np.array([[True, True, False]])))
    assert s.values["epe"] == pytest.approx(4.0) and s.counts["epe"] == 1
    assert s.flow_valid.tolist() == [[False, True, False]]
    none = score_window(PRED_FLOW, np.ones((1, 3)), WindowTruth(GT_FLOW, flow_valid=np.zeros((1, 3))))
    assert math.isnan(none.values["epe"]) and none.counts["epe"] == 0


def test_log_mid_and_the_expansion_rule() -> None:
    gt_mid = np.array([[1.0, 1.5, 2.5, 2.0, np.nan]])
    pred = np.array([[math.e, 1.5, 2.5, 2.0, 1.0]])
    flow = np.zeros((2, 1, 5))
    s = score_window(flow, pred, WindowTruth(flow, mid=gt_mid))
    # |ln 2.5| and |ln 2| are not < ln 2: out of log_mid (Expansion), in log_mid_all; NaN out of both
    assert s.values["log_mid"] == pytest.approx(1e4 * 1.0 / 2) and s.counts["log_mid"] == 2
    assert s.values["log_mid_all"] == pytest.approx(1e4 * 1.0 / 4) and s.counts["log_mid_all"] == 4
    assert s.mid_valid.tolist() == [[True, True, False, False, False]]
    # a non-positive prediction is floored, a NaN one makes the window NaN
    s = score_window(flow, np.array([[0.0, 1.5, 2.5, 2.0, 1.0]]), WindowTruth(flow, mid=gt_mid))
    assert s.values["log_mid"] == pytest.approx(1e4 * abs(math.log(MID_FLOOR)) / 2, rel=1e-9)
    s = score_window(flow, np.array([[np.nan, 1.5, 2.5, 2.0, 1.0]]), WindowTruth(flow, mid=gt_mid))
    assert math.isnan(s.values["log_mid"])


def test_scene_flow_metrics_of_a_known_window() -> None:
    # ground truth: no flow, M = 1.1, 1.1, 2.5 at depth 10 m: S = Z0 (M - 1) (x - 1, 0, 1)
    flow = np.zeros((2, 1, 3))
    gt_mid = np.array([[1.1, 1.1, 2.5]])
    truth = WindowTruth(flow, mid=gt_mid, depth=np.full((1, 3), 10.0), K=K)
    s = score_window(flow, np.ones((1, 3)), truth)  # predicted: nothing moves
    expect = [math.sqrt(2), 1.0, 15 * math.sqrt(2)]  # |S_gt|, pixel by pixel
    # the ln 2 rule is log-mid's: the M = 2.5 pixel counts for EPE3D
    assert s.values["epe3d"] == pytest.approx(np.mean(expect)) and s.counts["epe3d"] == 3
    assert s.values["acc3d"] == 0.0 and s.values["acc3d_rel"] == 0.0
    assert s.values["log_mid"] == pytest.approx(1e4 * math.log(1.1)) and s.counts["log_mid"] == 2
    sf_pred, sf_gt = s.scene_flow
    np.testing.assert_allclose(sf_gt[:, 0, 0], [-1.0, 0.0, 1.0])
    np.testing.assert_allclose(sf_pred, 0.0)
    # unknown depth takes the pixel out of the scene-flow metrics only
    depth = np.array([[10.0, 0.0, np.nan]])
    s = score_window(flow, np.ones((1, 3)), WindowTruth(flow, mid=gt_mid, depth=depth, K=K))
    assert s.values["epe3d"] == pytest.approx(math.sqrt(2)) and s.counts["epe3d"] == 1
    assert s.counts["log_mid"] == 2 and s.scene_valid.tolist() == [[True, False, False]]
    # the oracle: 0 m, ACC 100 %; 4 cm off passes the 5 cm rule
    s = score_window(flow, gt_mid, truth)
    assert s.values["epe3d"] == pytest.approx(0.0, abs=1e-12) and s.values["acc3d"] == 100.0
    off = gt_mid.copy()
    off[0, 1] = 1.104  # S_z = 10 * 0.104: 4 cm from 1 m
    s = score_window(flow, off, truth)
    assert s.values["acc3d"] == pytest.approx(100.0) and s.values["epe3d"] == pytest.approx(0.04 / 3)


def test_event_masked_metrics_and_the_accumulator() -> None:
    ev = np.zeros(3, EVENT_DTYPE)
    ev["x"], ev["y"] = [0, 0, 2], 0  # events at pixels 0 and 2
    s = score_window(PRED_FLOW, np.ones((1, 3)), WindowTruth(GT_FLOW), ev)
    assert s.values["s_epe"] == pytest.approx(4.5) and s.counts["s_epe"] == 2
    assert s.values["s_fl"] == pytest.approx(50.0)  # pixel 0 is an outlier, pixel 2 is not
    # per-recording aggregation: image mean of two windows, and pooled over their pixels
    acc = MetricAccumulator()
    acc.add_score(s)
    one = score_window(PRED_FLOW, np.ones((1, 3)), WindowTruth(GT_FLOW, flow_valid=np.array([[1, 0, 0]])))
    acc.add_score(one)
    assert acc.means()["epe"] == pytest.approx((13 / 3 + 5) / 2)
    assert acc.means("pixel")["epe"] == pytest.approx((13 + 5) / 4)
    assert acc.num_images()["s_epe"] == 1


def test_torch_inputs_and_bad_shapes() -> None:
    s = score_window(torch.tensor(PRED_FLOW), torch.ones(1, 3), WindowTruth(torch.tensor(GT_FLOW)))
    assert s.values["epe"] == pytest.approx(13 / 3)
    with pytest.raises(MetricInputError, match=r"flow must have shape \(2, 1, 3\)"):
        score_window(np.zeros((2, 1, 4)), np.ones((1, 3)), WindowTruth(GT_FLOW))
    with pytest.raises(MetricInputError, match=r"truth.flow must be \[2, H, W\]"):
        score_window(PRED_FLOW, np.ones((1, 3)), WindowTruth(GT_FLOW[0]))
    with pytest.raises(MetricInputError, match=r"truth.K must have shape \(3, 3\)"):
        ones = np.ones((1, 3))
        score_window(PRED_FLOW, ones, WindowTruth(GT_FLOW, mid=ones, depth=ones, K=np.eye(2)))


def test_eval_and_process_report_the_same_numbers_on_the_same_window(tmp_path) -> None:
    """`emotive-eval` on one generated sample and the bag processor's `GtEvaluator` fed the same
    prediction and the sample's GT as `convert` writes it (NaN where invalid)."""
    from emotive_core.data.synthetic import SceneConfig, generate_sequence
    from emotive_core.evaluate import EvalModel, evaluate
    from emotive_stream.gt_matching import GtEvaluator

    torch.set_num_threads(1)
    sc = SceneConfig(height=32, width=48, render_hz=500.0, texture_size=64, ego_speed_mps=(25.0, 35.0),
                     min_object_depth_m=1.5)  # fast and near: M beyond 2 (or 1/2) at some pixels
    sample = generate_sequence(sc, "day", 2, seed=1, name="q").sample(1)
    rng = np.random.default_rng(0)
    flow = (sample.flow + rng.normal(0, 2, sample.flow.shape)).astype(np.float32)
    mid = np.where(sample.mid_valid, sample.mid, 1.0) * rng.uniform(0.9, 1.1, sample.mid.shape)

    class Noisy(EvalModel):
        def predict(self, s, device, cache):
            return flow, mid.astype(np.float32)

    report = evaluate([Noisy("noisy", None, "test")], [sample], progress=False, num_vis=0)
    overall = report["models"]["noisy"]["overall"]
    ev = GtEvaluator()
    t_end = 10**9
    ev.add_gt("flow", t_end, np.where(sample.flow_valid, sample.flow, np.nan))
    ev.add_gt("motion_in_depth", t_end, np.where(sample.mid_valid, sample.mid, np.nan))
    ev.add_gt("depth", t_end - sample.window_us * 1000, sample.depth)
    ev.add_prediction(t_end, sample.window_us, flow, mid.astype(np.float32), sample.events_curr, sample.K)
    processed = ev.report()["metrics"]
    assert set(processed) == set(overall) and len(overall) == 20
    for k, v in overall.items():
        assert processed[k] == pytest.approx(v, rel=1e-12, abs=1e-12), k
    assert overall["log_mid"] != overall["log_mid_all"]  # the window has M_gt beyond ln 2 ...
    assert math.isfinite(overall["epe3d"]) and math.isfinite(overall["s_epe3d"])  # ... and is scored in 3D
