"""The onnxruntime backend against torch: the same streaming predictions (to float32 rounding), and the
settings and errors that select it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from test_streaming import DT, SIZE, moving_dots, run

from emotive_core.model import onnx_backend
from emotive_core.model.inference import Emotive, default_checkpoint
from emotive_core.model.onnx_backend import BackendUnavailableError, OnnxRefiner
from emotive_core.model.streaming import StreamingEmotive
from emotive_stream import settings
from emotive_stream.pipeline import PipelineError
from emotive_stream.predictors import load_predictor

needs_ort = pytest.mark.skipif(not onnx_backend.onnxruntime_available(), reason="onnxruntime not installed")


@pytest.fixture(scope="module")
def model() -> Emotive:
    torch.set_num_threads(1)
    return Emotive.from_checkpoint(default_checkpoint())


@pytest.fixture(autouse=True)
def graph_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The exported graphs go to a folder of this test module, not the user's cache."""
    folder = tmp_path_factory.getbasetemp() / "onnx_cache"
    monkeypatch.setenv(onnx_backend.ONNX_CACHE_ENV, str(folder))
    return folder


@needs_ort
@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_streaming_predictions_equal_torch(model: Emotive, scale: float) -> None:
    ev = moving_dots(6 * DT, seed=2)
    ref = StreamingEmotive(model)
    refiner = OnnxRefiner(model.net, threads=1)
    ort = StreamingEmotive(model, refiner=refiner)
    for t0 in (DT, 2 * DT, 3 * DT, DT, 5 * DT):  # cold, reused features, a jump back and a gap (cold again)
        prev, curr = (ev[(ev["t"] >= t0 - DT) & (ev["t"] < t0)], ev[(ev["t"] >= t0) & (ev["t"] < t0 + DT)])
        want = ref.predict(prev, curr, SIZE, t_start_us=t0, window_us=DT, iters=2, input_scale=scale)
        got = ort.predict(prev, curr, SIZE, t_start_us=t0, window_us=DT, iters=2, input_scale=scale)
        assert float(np.abs(got.flow - want.flow).max()) < 1e-3  # px; measured ~2e-5
        assert float(np.abs(got.motion_in_depth - want.motion_in_depth).max()) < 1e-4
        np.testing.assert_allclose(got.control_points, want.control_points, atol=1e-3)
        assert float(np.abs(want.flow).max()) > 0.1  # a real prediction, not zeros on both sides
    assert ort.stats.features_reused == ref.stats.features_reused == 2
    assert ort.stats.resets == ref.stats.resets == 2
    assert len(refiner.built) == 1  # one input shape and iteration count: one exported graph


@needs_ort
def test_load_predictor_selects_the_backend(model: Emotive) -> None:
    loaded = load_predictor("", "cpu", "fp32", True, "onnxruntime")
    assert isinstance(loaded.predictor, StreamingEmotive)
    assert isinstance(loaded.predictor.refiner, OnnxRefiner)
    got = run(loaded.predictor, moving_dots(3 * DT, seed=4), DT)
    want = run(model, moving_dots(3 * DT, seed=4), DT)
    assert float(np.abs(got.flow - want.flow).max()) < 1e-3


def test_backend_choices_are_checked() -> None:
    with pytest.raises(PipelineError, match="backend"):
        load_predictor("", "cpu", "fp32", True, "tensorrt")
    with pytest.raises(PipelineError, match="fp32 only"):
        load_predictor("", "cpu", "bf16", True, "onnxruntime")
    with pytest.raises(PipelineError, match="streaming predictor"):
        load_predictor("", "cpu", "fp32", False, "onnxruntime")
    with pytest.raises(settings.SettingError, match="backend"):
        settings.model_args({"backend": "tensorrt"})
    assert settings.model_args({"backend": "onnxruntime"}).backend == "onnxruntime"
    assert settings.model_args({}).backend == "torch"  # the default stays torch


def test_warm_start_and_a_missing_package_are_named(model: Emotive, monkeypatch: pytest.MonkeyPatch) -> None:
    class Fake:
        pass

    with pytest.raises(BackendUnavailableError, match="warm start"):
        StreamingEmotive(model, warm=True, refiner=Fake())  # type: ignore[arg-type]
    monkeypatch.setattr(onnx_backend, "onnxruntime_available", lambda: False)
    with pytest.raises(BackendUnavailableError, match="pip install onnxruntime"):
        OnnxRefiner(model.net)


@needs_ort
def test_a_second_refiner_loads_the_cached_graph(
    model: Emotive, graph_cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ev = moving_dots(3 * DT, seed=5)
    want = run(StreamingEmotive(model, refiner=OnnxRefiner(model.net)), ev, 2 * DT)
    assert len(list(graph_cache.glob("*.onnx"))) >= 1

    def no_export(*args: object) -> bytes:
        raise AssertionError("exported again: the cached graph was not used")

    monkeypatch.setattr(onnx_backend, "export_onnx", no_export)
    got = run(StreamingEmotive(model, refiner=OnnxRefiner(model.net)), ev, 2 * DT)
    np.testing.assert_array_equal(got.flow, want.flow)
    monkeypatch.setenv(onnx_backend.ONNX_CACHE_ENV, "")  # no disk cache: exported (here: refused)
    with pytest.raises(AssertionError, match="exported again"):
        run(StreamingEmotive(model, refiner=OnnxRefiner(model.net)), ev, 2 * DT)


@needs_ort
def test_the_runtime_optimised_graph_is_cached_and_a_damaged_one_rebuilt(
    model: Emotive, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first session optimises the graph and saves the result; a later one loads it with
    optimisation off, with the same predictions bit for bit; a damaged file is optimised again."""
    monkeypatch.setenv(onnx_backend.ONNX_CACHE_ENV, str(tmp_path))
    ev = moving_dots(3 * DT, seed=6)
    asked: list[bool] = []
    options = OnnxRefiner._options

    def spy(self: OnnxRefiner, optimise: bool) -> object:
        asked.append(optimise)
        return options(self, optimise)

    monkeypatch.setattr(OnnxRefiner, "_options", spy)
    want = run(StreamingEmotive(model, refiner=OnnxRefiner(model.net)), ev, 2 * DT)
    (opt,) = tmp_path.glob("*.opt.onnx")
    assert asked == [True] and opt.stat().st_size > 1000
    assert not list(tmp_path.glob(".*.tmp"))  # written under a temporary name, then renamed
    got = run(StreamingEmotive(model, refiner=OnnxRefiner(model.net)), ev, 2 * DT)
    assert asked == [True, False]
    np.testing.assert_array_equal(got.flow, want.flow)
    opt.write_bytes(b"not an onnx graph")
    again = run(StreamingEmotive(model, refiner=OnnxRefiner(model.net)), ev, 2 * DT)
    assert asked == [True, False, False, True]  # the damaged file refused, then optimised again
    np.testing.assert_array_equal(again.flow, want.flow)
    assert opt.stat().st_size > 1000  # replaced by a good one
