"""The embedded default model (`emotive_core/weights/default.pt`) on a synthetic sequence it never saw.

Its card reports EPE at 0.41x zero flow and log-mid at 0.39x `M = 1` on the held-out split; here one
fresh sequence per condition (seeds outside the training set) must stay clearly below both (measured
0.51x and 0.45x), so a broken, stale or mis-loaded checkpoint fails (the previous default's log-mid
was 2.4x `M = 1`). The label-free score must agree on generated windows, and the default must keep
sharpening the one shared real recording where its motion is right (evk4_rect).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from emotive_core.data.sample import Sample
from emotive_core.data.synthetic import SceneConfig, generate_sequence
from emotive_core.metrics import mid_valid_mask
from emotive_core.model.inference import Emotive, default_checkpoint

SEED = 20261214  # not a training seed (the card's data uses seed 0)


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
    assert ratio < 0.7, f"EPE {np.mean(err):.2f} px vs zero flow {np.mean(zero):.2f} px ({ratio:.2f}x)"
    assert all(np.isfinite(m).all() for m in mids)
    mid_ratio = np.mean(log_err) / np.mean(log_zero)
    assert mid_ratio < 0.7, f"log-mid {np.mean(log_err) * 1e4:.0f} vs M = 1 {np.mean(log_zero) * 1e4:.0f}"


def test_the_label_free_score_agrees_with_the_labels_on_generated_windows(
    model: Emotive, unseen: list[Sample]
) -> None:
    """End to end through `score_window` (model -> warp -> FWL): on generated windows, where its EPE
    is well below zero flow's (above), the default sharpens the events (blurred FWL; zero flow gives 1,
    a flow of the wrong sign less). So an FWL of about 1 on a real recording is the model, not the
    scorer."""
    from emotive_core.unsupervised.score import score_window

    lin, traj = [], []
    for s in unseen:
        events = np.concatenate([s.events_prev, s.events_curr])
        fwl = score_window(model, events, s.sensor_size, s.t_start_us, s.window_us, input_scale=1.0).fwl
        assert fwl["zero"].blurred == pytest.approx(1.0)
        lin.append(fwl["model_linear"].blurred)
        traj.append(fwl["model_trajectory"].blurred)
    assert np.median(lin) > 1.2 and np.median(traj) > 1.2, (lin, traj)  # measured 1.45 and 1.48


def test_the_default_sharpens_the_real_recording_it_reads(model: Emotive, real_data: Path) -> None:
    """The one shared real recording where the shipped default's motion is right (docs/unlabelled.md:
    blurred FWL 1.636 trajectory / 1.434 linear, median of 9 windows; zero flow 1): a stale or
    broken default, or a change in the recording path (reader, windows, input scale), fails here."""
    from emotive_core.unsupervised.score import score_window
    from emotive_core.unsupervised.windows import WINDOW_US, load_events, window_starts

    events, size = load_events(real_data / "evk4_rect" / "rect_fast_cut_cd.dat", None)
    t0s = window_starts(int(events["t"][0]) + WINDOW_US, int(events["t"][-1]), WINDOW_US)
    fwl = [score_window(model, events, size, t0, baseline=False).fwl for t0 in t0s]
    traj = np.median([f["model_trajectory"].blurred for f in fwl])
    lin = np.median([f["model_linear"].blurred for f in fwl])
    assert len(t0s) == 9 and traj > 1.5 and lin > 1.3, (len(t0s), traj, lin)
