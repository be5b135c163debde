"""Issue 15 (no ROS): sensor-size bound in the pipeline, checkpoint integrity."""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from emotive_core.events import EVENT_DTYPE
from emotive_core.model.inference import CheckpointError, load_checkpoint, save_checkpoint
from emotive_core.model.weights import DEFAULT_WEIGHTS, default_checkpoint
from emotive_stream.pipeline import Pipeline, PipelineConfig
from emotive_stream.predictors import MeanDisplacementPredictor
from msg_adapters.mono import encode_mono

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "emotive_core" / "weights" / DEFAULT_WEIGHTS


def mono_msg(k: int, height: int, width: int, x: int = 5) -> SimpleNamespace:
    ev = np.zeros(10, EVENT_DTYPE)
    ev["t"] = 1_000_000 + k * 1000 + np.arange(10)
    ev["x"], ev["y"] = x, np.arange(10)
    data, base = encode_mono(ev)
    stamp = SimpleNamespace(sec=1000 + k, nanosec=0)
    return SimpleNamespace(
        header=SimpleNamespace(stamp=stamp, frame_id="cam"),
        height=height,
        width=width,
        seq=k,
        time_base=base,
        encoding="mono",
        is_bigendian=False,
        events=data.tobytes(),
    )


# -------------------------------------------------------------- 6. declared sensor size
def test_declared_sensor_size_8000x8000_is_refused_in_the_pipeline() -> None:
    from emotive_stream.pipeline import SensorSizeLimitError

    pipe = Pipeline(MeanDisplacementPredictor(), PipelineConfig(window_us=1000))
    with pytest.raises(SensorSizeLimitError, match="8000x8000"):
        pipe.feed(mono_msg(0, 8000, 8000))
    with pytest.raises(SensorSizeLimitError, match="100000x100000"):
        Pipeline(MeanDisplacementPredictor(), PipelineConfig(window_us=1000)).feed(
            mono_msg(0, 100_000, 100_000)
        )


def test_sensor_size_at_the_evt3_range_is_accepted() -> None:
    pipe = Pipeline(MeanDisplacementPredictor(), PipelineConfig(window_us=1000))
    jobs = [j for k in range(4) for j in pipe.feed(mono_msg(k, 2048, 2048))]
    assert jobs and jobs[0].sensor_size == (2048, 2048)


def test_sensor_size_override_wins_and_crops() -> None:
    cfg = PipelineConfig(window_us=1000, sensor_size=(16, 32))
    pipe = Pipeline(MeanDisplacementPredictor(), cfg)
    jobs = [j for k in range(12) for j in pipe.feed(mono_msg(k, 8000, 8000, x=40 if k == 3 else 5))]
    assert jobs and all(j.sensor_size == (16, 32) for j in jobs)
    assert all((j.window.events_curr["x"] < 32).all() for j in jobs)
    assert pipe.stats.extra["outside_sensor_size"] == 10  # packet 3 (x = 40)


# -------------------------------------------------------------- 7. checkpoints
@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tiny_model import TINY  # test helper: a small model

    from emotive_core.model.config import ModelConfig
    from emotive_core.model.emotive import EmotiveNet

    torch.manual_seed(0)
    return save_checkpoint(tmp_path_factory.mktemp("ck") / "tiny.pt", EmotiveNet(ModelConfig(**TINY)))


def _flip_mid_file(src: Path, dst: Path, n: int = 4096) -> None:
    data = bytearray(src.read_bytes())
    mid = len(data) // 2
    data[mid : mid + n] = bytes(b ^ 0xFF for b in data[mid : mid + n])
    dst.write_bytes(bytes(data))


def test_checkpoint_with_4kb_flipped_mid_file_is_refused(tiny_ckpt: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.pt"
    _flip_mid_file(tiny_ckpt, bad)
    with pytest.raises(CheckpointError, match="CRC|corrupt|damaged"):
        load_checkpoint(bad)


def test_checkpoint_state_dict_hash_catches_a_changed_tensor(tiny_ckpt: Path, tmp_path: Path) -> None:
    """Zip CRCs rewritten consistently (a tool re-saved it): the stored SHA-256 still catches it."""
    data = torch.load(tiny_ckpt, weights_only=True)
    key = next(k for k, v in data["state_dict"].items() if v.is_floating_point() and v.numel() > 1)
    data["state_dict"][key] = data["state_dict"][key].clone()
    data["state_dict"][key].view(-1)[0] += 1.0
    torch.save(data, tmp_path / "changed.pt")
    with pytest.raises(CheckpointError, match="SHA-256"):
        load_checkpoint(tmp_path / "changed.pt")


def test_checkpoint_nan_weights_and_malformed_config_are_checkpoint_errors(
    tiny_ckpt: Path, tmp_path: Path
) -> None:
    data = torch.load(tiny_ckpt, weights_only=True)
    data.pop("state_dict_sha256")
    key = next(k for k, v in data["state_dict"].items() if v.is_floating_point())
    nan = dict(
        data, state_dict={**data["state_dict"], key: torch.full_like(data["state_dict"][key], float("nan"))}
    )
    torch.save(nan, tmp_path / "nan.pt")
    with pytest.raises(CheckpointError, match="NaN"):
        load_checkpoint(tmp_path / "nan.pt")
    for bad_cfg in ({**data["config"], "hidden_dim": "wide"}, {**data["config"], "hidden_dim": -3}, [1, 2]):
        torch.save(dict(data, config=bad_cfg), tmp_path / "cfg.pt")
        with pytest.raises(CheckpointError):
            load_checkpoint(tmp_path / "cfg.pt")


def test_shipped_default_checkpoint_hash_is_checked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import hashlib

    if default_checkpoint() is None:
        pytest.skip("no embedded default checkpoint")
    want = (SHIPPED.parent / "default.pt.sha256").read_text().split()[0]
    assert hashlib.sha256(SHIPPED.read_bytes()).hexdigest() == want  # the shipped file is intact
    assert zipfile.ZipFile(SHIPPED).testzip() is None
    # a damaged install: the package's weights folder with a changed default.pt
    fake = tmp_path / "emotive_core"
    (fake / "weights").mkdir(parents=True)
    shutil.copy(SHIPPED.parent / "default.pt.sha256", fake / "weights")
    data = bytearray(SHIPPED.read_bytes())
    data[-100] ^= 0x01  # in the zip's central directory: CRCs of the entries still match
    (fake / "weights" / DEFAULT_WEIGHTS).write_bytes(bytes(data))
    import emotive_core.model.weights as weights

    monkeypatch.setattr(weights.resources, "files", lambda pkg: fake)
    with pytest.raises(CheckpointError, match="shipped"):
        load_checkpoint(fake / "weights" / DEFAULT_WEIGHTS)
