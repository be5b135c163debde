"""Metrics vs hand-computed answers on tiny arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from emotive_core.metrics import (
    MetricAccumulator,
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

# Two 1x3 flow images, [B, 2, H, W].
# image 0: gt (0,0) (10,0) (100,0); pred (3,4) (10,4) (100,4) -> errors 5, 4, 4; |gt| 0, 10, 100
#          Fl: 5 > 3 & 5 > 0 yes; 4 > 3 & 4 > 0.5 yes; 4 > 3 & 4 > 5 no -> 2 / 3
# image 1: gt 0; pred (1,0) (0,2) (0,0) -> errors 1, 2, 0; third pixel invalid
GT = np.zeros((2, 2, 1, 3))
GT[0, 0, 0] = [0.0, 10.0, 100.0]
PRED = GT.copy()
PRED[0, 0, 0, 0] = 3.0
PRED[0, 1, 0] = 4.0
PRED[1, 0, 0, 0] = 1.0
PRED[1, 1, 0, 1] = 2.0
VALID = np.array([[[1, 1, 1]], [[1, 1, 0]]], dtype=bool)


def test_epe_image_and_pixel_reduction() -> None:
    assert epe(PRED, GT, VALID) == pytest.approx((13 / 3 + 3 / 2) / 2)
    assert epe(PRED, GT, VALID, reduction="pixel") == pytest.approx(16 / 5)
    np.testing.assert_allclose(epe(PRED, GT, VALID, reduction="none"), [13 / 3, 1.5])
    assert epe(PRED[0], GT[0]) == pytest.approx(13 / 3)  # [2, H, W], no mask
    assert epe(torch.tensor(PRED), torch.tensor(GT), torch.tensor(VALID)) == pytest.approx(2.9166666666)


def test_fl_and_npe() -> None:
    assert fl_error(PRED, GT, VALID) == pytest.approx((200 / 3 + 0) / 2)
    assert fl_error(PRED, GT, VALID, reduction="pixel") == pytest.approx(40.0)
    got = npe(PRED, GT, VALID)
    # image 0 errors 5, 4, 4 (all > 1, 2, 3); image 1 errors 1, 2 -> >1: 1/2, >2: 0, >3: 0
    assert got == pytest.approx({1: 75.0, 2: 50.0, 3: 50.0})
    assert npe(PRED, GT, VALID, thresholds=(4.5,))[4.5] == pytest.approx((100 / 3 + 0) / 2)


def test_invalid_pixels_images_and_non_finite_gt() -> None:
    none = np.zeros_like(VALID)
    assert math.isnan(epe(PRED, GT, none))
    assert math.isnan(fl_error(PRED, GT, none, reduction="pixel"))
    # image 1 without valid pixels is skipped, not counted as 0
    only0 = VALID.copy()
    only0[1] = False
    assert epe(PRED, GT, only0) == pytest.approx(13 / 3)
    assert np.isnan(epe(PRED, GT, only0, reduction="none")[1])
    # a NaN ground truth pixel is excluded
    gt = GT.copy()
    gt[0, 0, 0, 0] = np.nan
    assert epe(PRED, gt, VALID, reduction="none")[0] == pytest.approx(4.0)
    # a [H, W] mask is shared by the batch
    assert epe(PRED, GT, np.array([[1, 1, 0]])) == pytest.approx((4.5 + 1.5) / 2)


def test_log_mid_and_valid_mask() -> None:
    # image 0: gt 1, 2; pred e, 2 -> |1 - 0|, 0 -> 0.5e4; image 1: gt 0.5, -1 (excluded); pred 1, 5 -> ln 2
    gt = np.array([[[1.0, 2.0]], [[0.5, -1.0]]])
    pred = np.array([[[math.e, 2.0]], [[1.0, 5.0]]])
    assert log_mid(pred, gt) == pytest.approx((5000.0 + 1e4 * math.log(2)) / 2)
    assert log_mid(pred, gt, reduction="pixel") == pytest.approx(1e4 * (1 + math.log(2)) / 3)
    m = mid_valid_mask(np.array([1, 2, 0.5, 1.9, 0.6, -1, np.nan, 0]))
    assert m.tolist() == [True, False, False, True, True, False, False, False]
    assert mid_valid_mask(np.array([2.0, 3.0]), max_log=None).tolist() == [True, True]
    assert mid_valid_mask(np.array([1.0, 1.0]), valid=np.array([0, 1])).tolist() == [False, True]
    # Expansion rule through the mask: gt 2 drops out of image 0 and gt 0.5 (|ln| = ln 2, not <)
    # empties image 1, which is skipped -> image 0 alone: |ln e - ln 1| = 1
    assert log_mid(pred, gt, mid_valid_mask(gt)) == pytest.approx(1e4)


def test_log_mid_non_positive_prediction() -> None:
    gt = np.ones((1, 2))
    with pytest.raises(MetricInputError, match="1 non-positive"):
        log_mid(np.array([[0.0, 1.0]]), gt)
    assert log_mid(np.array([[0.0, 1.0]]), gt, clamp_pred=math.exp(-1)) == pytest.approx(5000.0)
    # on an invalid pixel it does not matter
    assert log_mid(np.array([[0.0, 1.0]]), gt, np.array([[0, 1]])) == 0.0


# Scene flow, one 1x3 image: errors 0.03, 0.12, 0.1 m; |gt| 0, 1, 4 m
SF_GT = np.array([[[0.0, 1.0, 4.0]], [[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]]])
SF_PRED = SF_GT.copy()
SF_PRED[0, 0, 0] = 0.03
SF_PRED[2, 0, 1] = 0.12
SF_PRED[1, 0, 2] = 0.1


def test_epe3d_and_acc3d() -> None:
    assert epe3d(SF_PRED, SF_GT) == pytest.approx(0.25 / 3)
    assert acc3d(SF_PRED, SF_GT) == pytest.approx(100 / 3)  # only 0.03 < 0.05
    assert acc3d(SF_PRED, SF_GT, relative=0.05) == pytest.approx(200 / 3)  # 0.1 < 5 % of 4
    assert acc3d(SF_PRED, SF_GT, threshold=0.11) == pytest.approx(200 / 3)
    assert epe3d(SF_PRED, SF_GT, np.array([[0, 1, 1]])) == pytest.approx(0.11)
    assert math.isnan(acc3d(SF_PRED, SF_GT, np.zeros((1, 3))))


def test_event_mask_and_sparse_metrics() -> None:
    ev = np.zeros(3, dtype=[("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "i1")])
    ev["x"] = [0, 2, 2]
    ev["y"] = [0, 0, 0]
    mask = event_mask(ev, (1, 3))
    assert mask.tolist() == [[True, False, True]]
    # @S: the same call with valid & events: image 0 errors 5, 4 -> 4.5; image 1 error 1
    assert epe(PRED, GT, VALID & mask) == pytest.approx((4.5 + 1.0) / 2)
    bad = ev.copy()
    bad["y"][0] = 1
    with pytest.raises(MetricInputError, match="1 of 3 events"):
        event_mask(bad, (1, 3))
    with pytest.raises(MetricInputError, match="'x' and 'y'"):
        event_mask(np.zeros((3, 2)), (1, 3))


def test_accumulator_image_and_pixel_means() -> None:
    acc = MetricAccumulator()
    acc.add("epe", epe(PRED, GT, VALID, reduction="none"), VALID.sum(axis=(1, 2)))
    acc.add("epe", float("nan"), 0)  # an image without a valid pixel: skipped
    img, pix = acc.means(), acc.means("pixel")
    assert img["epe"] == pytest.approx((13 / 3 + 1.5) / 2) and pix["epe"] == pytest.approx(16 / 5)
    assert acc.num_images()["epe"] == 2


@pytest.mark.parametrize(
    ("call", "fragment"),
    [
        (lambda: epe(np.zeros((2, 1, 3)), np.zeros((2, 1, 4))), r"\(2, 1, 3\).*\(2, 1, 4\)"),
        (lambda: epe(np.zeros((3, 1, 3)), np.zeros((3, 1, 3))), r"\[2, H, W\]"),
        (lambda: epe3d(np.zeros((2, 1, 3)), np.zeros((2, 1, 3))), r"\[3, H, W\]"),
        (lambda: epe(PRED, GT, np.ones((1, 4))), "valid must be"),
        (lambda: log_mid(np.ones((2, 2)), np.ones((2, 3))), r"\(2, 2\).*\(2, 3\)"),
        (lambda: epe(PRED, GT, reduction="sum"), "reduction"),
        (lambda: MetricAccumulator().add("x", [1.0, 2.0], [1]), "counts"),
    ],
)
def test_bad_input_raises(call, fragment: str) -> None:
    with pytest.raises(MetricInputError, match=fragment):
        call()
