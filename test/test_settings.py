"""The settings schema (`emotive_stream.settings`): the node's parameters, `emotive-bag process`'s
flags and the pipeline's config all come from it, with one validation. No rclpy here."""

from __future__ import annotations

import argparse
import inspect
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from emotive_stream import settings
from emotive_stream.pipeline import PipelineConfig
from emotive_stream.settings import SettingError

ROOT = Path(__file__).resolve().parents[1]


def _process_parser() -> argparse.ArgumentParser:
    from emotive_ros.bag_tool import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices["process"]


def test_params_file_equals_the_node_settings() -> None:
    values = yaml.safe_load((ROOT / "config" / "emotive_node.yaml").read_text())["/**"]["ros__parameters"]
    assert values == settings.defaults("node")


def test_import_needs_no_torch_rclpy_or_argparse() -> None:
    code = (
        "import sys, emotive_stream.settings; "
        "print(sorted(m for m in ('torch', 'rclpy', 'argparse') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_bounds_are_the_cores() -> None:
    from emotive_core.model.emotive import PRECISIONS
    from emotive_core.model.weights import MIN_INPUT_SCALE

    assert settings.MIN_INPUT_SCALE == MIN_INPUT_SCALE == settings.by_name()["input_scale"].lo
    assert settings.by_name()["precision"].choices == PRECISIONS


def test_process_flags_are_the_schema() -> None:
    parser = _process_parser()
    # bag topics are absolute names, read from the bag: process's own flags, not the node's relative
    # topic parameters (docs/design-choices.md)
    bag_topics = {"camera_info_topic", "depth_topic"}
    shared = {a.dest: a for a in parser._actions if a.dest in settings.by_name().keys() - bag_topics}
    want = settings.for_front_end("process")
    assert not bag_topics & {s.name for s in want}
    assert set(shared) == {s.name for s in want}
    for s in want:
        a = shared[s.name]
        expected = {settings.flag(s), *s.aliases}
        if s.kind == "bool":
            expected.add("--no-" + s.name.replace("_", "-"))
        assert set(a.option_strings) == expected, s.name
        assert a.default == s.default, s.name
    assert settings.flag(settings.by_name()["num_threads"]) == "--num-threads"
    # the process-only arguments stay local and declare no setting twice
    local = [a for a in parser._actions if a.dest not in shared]
    assert not {o for a in local for o in a.option_strings} & {settings.flag(s) for s in want}


def test_process_help_shows_defaults_and_allowed_values() -> None:
    text = " ".join(_process_parser().format_help().split())  # argparse wraps lines
    for s in settings.for_front_end("process"):
        assert settings.flag(s) in text, s.name
        assert f"default {s.default!r}; allowed: {settings.allowed(s)}" in text, s.name
    assert "'auto' or a number in [0.125, 1]" in text and "'fp32', 'bf16'" in text


def test_live_and_offline_defaults_are_equal() -> None:
    from emotive_ros.bag_process import process_bag

    args = _process_parser().parse_args(["in", "out"])
    offline = settings.values_from_args(args, "process")
    node = settings.defaults("node")
    assert offline == {k: node[k] for k in offline}
    assert settings.pipeline_config(offline) == settings.pipeline_config(node) == PipelineConfig()
    assert settings.model_args(offline) == settings.model_args(node)
    process_bag_device = inspect.signature(process_bag).parameters["device"].default
    assert settings.model_args(offline).device == "auto" == process_bag_device
    assert PipelineConfig().input_scale == settings.AUTO and PipelineConfig().iterations == 0


def test_flags_parse_into_the_pipeline_config() -> None:
    argv = ["in", "out", "--window-ms", "50", "--hop-ms", "25", "--iterations", "3", "--input-scale", "0.5"]
    argv += ["--sensor-width", "640", "--sensor-height", "480", "--publish-empty", "--threads", "2"]
    values = settings.values_from_args(_process_parser().parse_args(argv), "process")
    cfg = settings.pipeline_config(values, model_input_size=(96, 128))
    assert (cfg.window_us, cfg.hop_us, cfg.iterations, cfg.input_scale) == (50_000, 25_000, 3, 0.5)
    assert (cfg.sensor_size, cfg.publish_empty, cfg.model_input_size) == ((480, 640), True, (96, 128))
    assert cfg.predictor_iters == 3 and settings.pipeline_config({}).predictor_iters is None  # 0: model's
    assert settings.model_args(values).num_threads == 2  # --threads: the old spelling of --num-threads
    assert settings.pipeline_config({"hop_ms": 0}).hop_us is None
    auto = settings.values_from_args(_process_parser().parse_args(["in", "out", "--input-scale", "auto"]))
    assert settings.pipeline_config(auto).input_scale == "auto"


@pytest.mark.parametrize(
    ("name", "value", "allowed"),
    [
        ("publish_empty", "yes", "true, false"),  # bool
        ("window_ms", 0, "int in [1, 1000]"),  # int
        ("iterations", 1.5, "int in [0, 64]"),
        ("max_output_rate_hz", float("nan"), "float in [0, 1000]"),  # float
        ("precision", "fp16", "'fp32', 'bf16'"),  # str with choices
        ("device", "tpu", "'auto', 'cpu', 'cuda', 'cuda:N'"),
        ("frame_id", " cam", "any str"),
        ("input_scale", 0.1, "'auto' or a number in [0.125, 1]"),  # scale
        ("input_scale", "big", "'auto' or a number in [0.125, 1]"),
    ],
)
def test_one_bad_value_per_kind_names_the_setting(name: str, value: Any, allowed: str) -> None:
    with pytest.raises(SettingError) as err:
        settings.validate({name: value})
    assert err.value.name == name
    msg = str(err.value)
    assert f"'{name}'" in msg and allowed in msg and "\n" not in msg
    assert settings.problem({name: value}) == msg


def test_rules_over_several_settings() -> None:
    with pytest.raises(SettingError, match="'sensor_width' and 'sensor_height' = 640, 0: both 0"):
        settings.validate({"sensor_width": 640})
    hop = r"'hop_ms' = 600 is more than 10 x window_ms = 50; allowed: 0..500"
    with pytest.raises(SettingError, match=hop):
        settings.pipeline_config({"window_ms": 50, "hop_ms": 600})
    with pytest.raises(SettingError, match="unknown setting 'iters'"):
        settings.validate({"iters": 2})
    settings.validate({"sensor_width": 640, "sensor_height": 480, "window_ms": 50, "hop_ms": 500})


def test_pipeline_config_keeps_the_schema_bounds() -> None:
    with pytest.raises(SettingError, match="'input_scale' = 1.5"):
        PipelineConfig(input_scale=1.5)
    with pytest.raises(SettingError, match="'iterations' = 65"):
        PipelineConfig(iterations=65)
    assert PipelineConfig(input_scale=0.125).input_scale == 0.125


def test_cuda_without_cuda_is_refused_offline_as_live() -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(SettingError, match="'device' = 'cuda': CUDA is not available"):
        settings.model_args({"device": "cuda"})


def test_process_bad_flag_is_one_line_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from emotive_ros.bag_tool import main as bag_main

    paths = [str(tmp_path / "in"), str(tmp_path / "out")]
    assert bag_main(["process", *paths, "--input-scale", "2", "--no-progress"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "'input_scale' = 2.0" in err[0] and "[0.125, 1]" in err[0]


def test_descriptor_data() -> None:
    table = settings.by_name()
    d = settings.descriptor(table["window_ms"])
    assert d.integer_range == (1, 1000) and d.floating_point_range is None and not d.read_only
    d = settings.descriptor(table["flow_vis_max_flow"])
    assert d.floating_point_range == (0.0, 10000.0) and d.integer_range is None
    d = settings.descriptor(table["input_scale"])
    assert d.dynamic_typing and d.integer_range is None and d.floating_point_range is None
    d = settings.descriptor(table["checkpoint"])
    assert d.read_only and d.additional_constraints == "allowed: any str (no surrounding spaces)"


def test_node_help_lists_every_node_setting() -> None:
    text = settings.help_text("emotive_node")
    for s in settings.for_front_end("node"):
        assert f"  {s.name} " in text
    assert text.count("allowed ") == len(settings.for_front_end("node"))
