"""config/emotive_node_realtime.yaml holds only known node parameters, with values the table accepts."""

from __future__ import annotations

from pathlib import Path

import yaml

from emotive_ros import node_params


def test_realtime_profile_is_valid_node_parameters() -> None:
    path = Path(__file__).resolve().parents[1] / "config" / "emotive_node_realtime.yaml"
    values = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    declared = node_params.defaults()
    assert set(values) <= set(declared), set(values) - set(declared)
    assert node_params.validate({**declared, **values}) == ""
    assert values["streaming"] is True and values["input_scale"] < 1.0
