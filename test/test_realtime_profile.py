"""config/emotive_node_realtime.yaml holds only known node parameters, of their declared types, accepted."""

from __future__ import annotations

from pathlib import Path

import yaml

from emotive_ros.node import PARAMETERS, EmotiveNode


def test_realtime_profile_is_valid_node_parameters() -> None:
    path = Path(__file__).resolve().parents[1] / "config" / "emotive_node_realtime.yaml"
    values = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    declared = {p.name: p.default for p in PARAMETERS}
    assert set(values) <= set(declared), set(values) - set(declared)
    for name, value in values.items():
        assert type(value) is type(declared[name]), name
    assert EmotiveNode._validate(values) == ""
    assert values["streaming"] is True and values["input_scale"] < 1.0
