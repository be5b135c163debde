"""scripts/pan_gain.py: a predictor that matches the events follows a pan (gain 1 on both axes);
one that predicts where things are (a fixed field) does not (gain 0)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType, SimpleNamespace

import numpy as np
import pytest

from emotive_core.unsupervised.baseline import global_translation
from emotive_core.unsupervised.warp import event_coordinates

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "pan_gain.py"


@pytest.fixture(scope="module")
def pan_gain() -> ModuleType:
    spec = importlib.util.spec_from_file_location("pan_gain", SCRIPT)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class Matcher:
    """Flow = the best global translation of the window's events (contrast maximisation)."""

    def predict(self, prev, curr, size, t_start_us, window_us):  # noqa: ANN001, ANN201 - duck-typed stand-in
        xy, tau = event_coordinates(curr, t_start_us, window_us)
        v = global_translation(xy, tau, size).numpy()
        return SimpleNamespace(flow=np.broadcast_to(v[:, None, None], (2, *size)).astype(np.float32))


class Prior:
    """Flow = a fixed field of the pixel position (what a scene prior predicts)."""

    def predict(self, prev, curr, size, t_start_us, window_us):  # noqa: ANN001, ANN201 - duck-typed stand-in
        ys, xs = np.mgrid[0 : size[0], 0 : size[1]].astype(np.float32)
        return SimpleNamespace(flow=np.stack([xs / size[1], ys / size[0]]) * 4.0)


def test_a_matcher_follows_the_pan_and_a_prior_does_not(pan_gain: ModuleType) -> None:
    g = pan_gain.generated_gains(Matcher(), 8.0, sequences=1)
    assert g.shape == (2, 2, 2)  # windows, axes, signs
    # a global translation is not the scene's flow (borders, parallax): 0.84-1.0 measured
    assert 0.75 < g.min() and g.max() < 1.1 and g.mean() > 0.85, g
    np.testing.assert_allclose(pan_gain.generated_gains(Prior(), 8.0, sequences=1), 0.0, atol=1e-6)
