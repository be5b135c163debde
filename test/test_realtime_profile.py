"""config/emotive_node_realtime.yaml holds only known node parameters, with values the schema accepts."""

from __future__ import annotations

from pathlib import Path

import yaml

from emotive_stream import settings


def test_realtime_profile_is_valid_node_parameters() -> None:
    path = Path(__file__).resolve().parents[1] / "config" / "emotive_node_realtime.yaml"
    values = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    declared = settings.defaults("node")
    assert set(values) <= set(declared), set(values) - set(declared)
    settings.validate(values)  # raises SettingError naming a bad value
    assert values["streaming"] is True and values["input_scale"] < 1.0
    assert settings.pipeline_config(values).iterations == values["iterations"]
