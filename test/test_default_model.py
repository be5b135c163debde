"""The embedded default model (`emotive_core/weights/default.pt`) on data it never saw.

It must read motion from the events: a known pan added to fresh generated windows moves its flow by
most of the pan on both axes (the previous default, a driving-scene prior, moved by 0.01 of it;
docs/unlabelled.md). It must beat zero flow and `M = 1` on fresh driving sequences (seeds outside the
training set), the label-free score must agree with the labels on them, and it must sharpen real
recordings (evk4_rect, evbench seq 3) beyond zero flow. A broken, stale or mis-loaded checkpoint fails.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from script_module import load_script

from emotive_core.data.sample import Sample
from emotive_core.data.synthetic import SceneConfig, generate_sequence
from emotive_core.metrics import mid_valid_mask
from emotive_core.model.inference import Emotive, default_checkpoint

SEED = 20261214  # not a training seed (the card's data uses seed 0)
#: EPE / zero flow's and log-mid / M = 1's on the unseen driving windows: measured 0.79 and 0.79 (a
#: random model is about 1; the model card's split: 0.86x and 0.68x, emotive_core/weights/MODEL_CARD.md)
EPE_MAX, MID_MAX = 0.9, 0.9


@pytest.fixture(scope="module")
def model() -> Emotive:
    path = default_checkpoint()
    if path is None:
        pytest.skip("this build ships no embedded default model")
    return Emotive.from_checkpoint(path)


@pytest.fixture(scope="module")
def unseen() -> list[Sample]:
    """Two windows of one fresh sequence per condition (seeds outside the training set)."""
    cfg = SceneConfig(height=96, width=128)
    out = []
    for k, cond in enumerate(("day", "night", "fog")):
        seq = generate_sequence(cfg, cond, 2, seed=SEED + k, name=f"unseen_{cond}")
        out += [seq.sample(i) for i in range(len(seq))]
    return out


def test_the_default_follows_a_pan_added_to_the_events_on_both_axes(
    model: Emotive, unseen: list[Sample]
) -> None:
    """`scripts/pan_gain.py`'s check on these windows: each event moved by `v tau` (8 px per window,
    both signs), the mean flow must move by most of `v` along x and along y (gain 1 = all)."""
    g = load_script("pan_gain").window_gains(model, unseen, 8.0)
    gx, gy = float(g[:, 0].mean()), float(g[:, 1].mean())
    # measured 0.77 / 0.99, every window > 0.15; the previous default 0.01 / 0.09 (scripts/pan_gain.py)
    assert gx > 0.6 and gy > 0.6 and g.min() > 0.0, (gx, gy, float(g.min()))


def test_embedded_model_beats_zero_flow_and_unit_mid_on_unseen_sequences(
    model: Emotive, unseen: list[Sample]
) -> None:
    err, zero, mids, log_err, log_zero = [], [], [], [], []
    for s in unseen:
        m = model.predict(s.events_prev, s.events_curr, s.sensor_size, s.t_start_us, s.window_us)
        v = s.flow_valid
        err.append(float(np.linalg.norm(m.flow - s.flow, axis=0)[v].mean()))
        zero.append(float(np.linalg.norm(s.flow, axis=0)[v].mean()))
        mids.append(m.motion_in_depth)
        ok = mid_valid_mask(s.mid, s.mid_valid)
        log_gt = np.log(s.mid[ok])
        log_err.append(float(np.abs(np.log(np.clip(m.motion_in_depth[ok], 1e-6, None)) - log_gt).mean()))
        log_zero.append(float(np.abs(log_gt).mean()))
    ratio = np.mean(err) / np.mean(zero)
    mid_ratio = np.mean(log_err) / np.mean(log_zero)
    msg = f"EPE {ratio:.2f}x zero flow, log-mid {mid_ratio:.2f}x M = 1"
    assert ratio < EPE_MAX and mid_ratio < MID_MAX, msg
    assert all(np.isfinite(m).all() for m in mids)


def test_the_label_free_score_agrees_with_the_labels_on_generated_windows(
    model: Emotive, unseen: list[Sample]
) -> None:
    """End to end through `score_window` (model -> warp -> FWL): on generated windows, where its EPE
    is below zero flow's (above), the default sharpens the events (blurred FWL; zero flow gives 1, a
    flow of the wrong sign less). So a real recording's FWL says what the model does, not the scorer."""
    from emotive_core.unsupervised.score import score_window

    lin, traj = [], []
    for s in unseen:
        events = np.concatenate([s.events_prev, s.events_curr])
        fwl = score_window(model, events, s.sensor_size, s.t_start_us, s.window_us, input_scale=1.0).fwl
        assert fwl["zero"].blurred == pytest.approx(1.0)
        lin.append(fwl["model_linear"].blurred)
        traj.append(fwl["model_trajectory"].blurred)
    med_lin, med_traj = float(np.median(lin)), float(np.median(traj))
    assert med_lin > 1.2 and med_traj > 1.2, (med_lin, med_traj)  # measured 1.42 and 1.42


def _median_fwl(model: Emotive, path: Path, size: tuple[int, int] | None) -> tuple[int, float, float]:
    """(windows, median blurred FWL trajectory warp, linear warp) of a recording's 100 ms windows."""
    from emotive_core.unsupervised.score import score_window
    from emotive_core.unsupervised.windows import WINDOW_US, load_events, window_starts

    events, size = load_events(path, size)
    t0s = window_starts(int(events["t"][0]) + WINDOW_US, int(events["t"][-1]), WINDOW_US)
    fwl = [score_window(model, events, size, t0, baseline=False).fwl for t0 in t0s]
    traj = float(np.median([f["model_trajectory"].blurred for f in fwl]))
    return len(t0s), traj, float(np.median([f["model_linear"].blurred for f in fwl]))


def test_the_default_sharpens_a_fast_720p_recording(model: Emotive, real_data: Path) -> None:
    """evk4_rect (720 x 1280, fast motion; docs/unlabelled.md): blurred FWL 1.486 trajectory / 1.481
    linear, median of 9 windows (zero flow 1): a stale or broken default, or a change in the recording
    path (reader, windows, input scale), fails here."""
    n, traj, lin = _median_fwl(model, real_data / "evk4_rect" / "rect_fast_cut_cd.dat", None)
    assert n == 9 and traj > 1.35 and lin > 1.35, (n, traj, lin)


def test_the_default_sharpens_a_tilting_real_camera(model: Emotive, real_data: Path) -> None:
    """evbench seq 3 (a DAVIS240 tilting past a scene; docs/unlabelled.md): 1.230 (trajectory warp,
    median of 10 windows); the previous default, which did not read motion, scored 1.012 (zero flow
    1, the global translation 1.294)."""
    n, traj, _ = _median_fwl(model, real_data / "evbench" / "seq_0003_e.mat", (180, 240))
    assert n == 10 and traj > 1.15, (n, traj)
