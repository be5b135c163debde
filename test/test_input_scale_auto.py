"""`input_scale: auto`: the model runs at the size its checkpoint was trained at."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emotive_core.model.weights import auto_input_scale, default_checkpoint, training_input_size
from emotive_stream.pipeline import Pipeline, PipelineConfig
from emotive_stream.predictors import MeanDisplacementPredictor, load_predictor
from emotive_stream.settings import SettingError


def test_default_checkpoint_records_its_input_size_and_auto_picks_it() -> None:
    if default_checkpoint() is None:
        pytest.skip("this build ships no default checkpoint")
    import torch

    raw = torch.load(default_checkpoint(), map_location="cpu", weights_only=True)
    crop = raw["extra"]["train_config"]["data"]["augment"]["crop"]  # the shipped run trained on 96x128 crops
    assert tuple(raw["extra"]["input_size"]) == tuple(crop) == (96, 128)  # stamped by publish_default.py
    model = load_predictor("", "cpu")
    assert model.input_size == (96, 128)
    pipe = Pipeline(model.predictor, PipelineConfig(input_scale="auto", model_input_size=model.input_size))
    assert pipe.input_scale_for((480, 640)) == pytest.approx(0.2)  # 640x480 -> 128x96
    assert pipe.input_scale_for((260, 346)) == pytest.approx(math.sqrt(96 * 128 / (260 * 346)))
    assert pipe.input_scale_for((64, 80)) == 1.0  # smaller than the training size: never upsampled
    assert pipe.input_scale_for((4000, 4000)) == 0.125  # the parameter's lower bound


def test_training_size_sources_in_order() -> None:
    assert training_input_size(None) is None and training_input_size({}) is None
    cfg = {"data": {"root": None, "augment": {"crop": None}, "generate": {"height": 48, "width": 64}}}
    assert training_input_size({"train_config": cfg}) == (48, 64)
    cfg_crop = {
        "data": {"root": "/d", "augment": {"crop": [320, 480]}, "generate": {"height": 1, "width": 1}}
    }
    # crops keep the sensor's pixel scale: auto runs the model at 1, whatever train_size (the crop) says
    assert training_input_size({"train_config": cfg_crop}) is None
    assert training_input_size({"train_size": [320, 480], "train_config": cfg_crop}) is None
    assert training_input_size({"train_config": {"data": {"root": "/d", "augment": {}}}}) is None  # unknown
    assert training_input_size({"train_size": [10, 20], "train_config": cfg}) == (10, 20)
    # a published checkpoint's stamp comes first, crops or not
    stamped = {"input_size": [96, 128], "train_size": [320, 480], "train_config": cfg_crop}
    assert training_input_size(stamped) == (96, 128)
    for bad in ([96], [0, 128], "96x128", [96.5, None]):
        with pytest.raises(ValueError, match="input_size"):
            training_input_size({"input_size": bad})
    assert auto_input_scale((480, 640), None) == 1.0


def test_auto_scale_reaches_the_predictor_and_fixed_scale_stays() -> None:
    seen: list[float] = []

    class Spy(MeanDisplacementPredictor):
        def predict_window(self, window, sensor_size, iters=None, input_scale=1.0):  # type: ignore[override]
            seen.append(input_scale)
            return super().predict_window(window, sensor_size, iters, input_scale)

    from emotive_core.events import EVENT_DTYPE

    ev = np.zeros(100, EVENT_DTYPE)
    ev["t"] = np.arange(100) * 3000
    ev["x"], ev["y"] = 5, 7
    for scale, want in (("auto", 0.2), (0.5, 0.5)):
        pipe = Pipeline(
            Spy(), PipelineConfig(input_scale=scale, model_input_size=(96, 128), sensor_size=(480, 640))
        )
        pipe.decoder.to_ros_time_ns = lambda t: int(t) * 1000  # type: ignore[method-assign]
        for job in pipe.feed_events(ev):
            pipe.process(job)
        assert seen and seen[-1] == pytest.approx(want)
    with pytest.raises(SettingError, match="auto"):
        PipelineConfig(input_scale="big")
