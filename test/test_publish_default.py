"""scripts/publish_default.py: the published default keeps its weights, carries the input-size stamp that
`input_scale: auto` reads, and its `sha256sum` line matches the file."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import torch
from script_module import load_script
from tiny_model import TINY

from emotive_core.model.config import ModelConfig
from emotive_core.model.inference import CheckpointError, Emotive
from emotive_core.model.weights import training_input_size


def _load():
    return load_script("publish_default")


def test_publish_stamps_the_input_size_and_keeps_the_weights(tmp_path: Path) -> None:
    crop_cfg = {"data": {"root": "/d", "augment": {"crop": [96, 128]}}}
    src = Emotive.from_config(ModelConfig(**TINY)).save_checkpoint(
        tmp_path / "trained.pt", extra={"step": 3, "train_config": crop_cfg, "train_size": [96, 128]}
    )
    assert training_input_size(Emotive.from_checkpoint(src).meta["extra"]) is None  # crops: scale 1
    out = _load().main([str(src), "--input-size", "60x80", "--out-dir", str(tmp_path / "w")])
    assert out == 0
    pub = tmp_path / "w" / "default.pt"
    line = (tmp_path / "w" / "default.pt.sha256").read_text().split()
    assert line == [hashlib.sha256(pub.read_bytes()).hexdigest(), "default.pt"]
    a, b = torch.load(src, weights_only=True), torch.load(pub, weights_only=True)
    assert a["state_dict_sha256"] == b["state_dict_sha256"]
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    extra = Emotive.from_checkpoint(pub).meta["extra"]
    assert extra["step"] == 3 and extra["published_from"] == hashlib.sha256(src.read_bytes()).hexdigest()
    assert training_input_size(extra) == (60, 80)


def test_publish_refuses_a_damaged_checkpoint_and_writes_nothing(tmp_path: Path) -> None:
    src = Emotive.from_config(ModelConfig(**TINY)).save_checkpoint(tmp_path / "trained.pt")
    data = torch.load(src, weights_only=True)
    next(iter(data["state_dict"].values())).add_(1.0)  # weights no longer match their stored SHA-256
    torch.save(data, src)
    with pytest.raises(CheckpointError, match="SHA-256"):
        _load().main([str(src), "--input-size", "96x128", "--out-dir", str(tmp_path / "w")])
    assert not (tmp_path / "w").exists() or not list((tmp_path / "w").iterdir())
