"""`emotive-generate --family / --noise / --sensor-size` in the CarlaEvent3D layout, and training
crops of larger, mixed-size frames (shapes and labels consistent with the full frame)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from emotive_core.data import sensor
from emotive_core.data.carla import CarlaEvent3D
from emotive_core.data.families import make_sequence
from emotive_core.data.generate import main as generate_main
from emotive_core.data.loader import AugmentConfig, LoaderError, SampleDataset, augment_sample, collate_items
from emotive_core.data.synthetic import SceneConfig
from emotive_core.model.config import ModelConfig

SIZES = ((24, 32), (32, 40))


@pytest.fixture(scope="module")
def mixed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mixed")
    mp = pytest.MonkeyPatch()
    mp.setattr(sensor, "SENSOR_SIZES", SIZES)  # small stand-ins for the real sensor sizes
    try:
        args = [
            str(out),
            "--sequences",
            "4",
            "--samples-per-seq",
            "2",
            "--family",
            "mix",
            "--noise",
            "sensor",
            "--sensor-size",
            "random",
            "--render-hz",
            "1000",
            "--seed",
            "3",
            "--quiet",
        ]
        assert generate_main(args) == 0
        assert generate_main(args) == 0  # resumes: every sequence kept
    finally:
        mp.undo()
    return out


def test_mix_alternates_families_with_drawn_sensors(mixed: Path) -> None:
    metas = [yaml.safe_load((mixed / f"seq_{i:04d}" / "metadata.yaml").read_text()) for i in range(4)]
    assert [m["family"] for m in metas] == ["driving", "layered", "driving", "layered"]
    assert {m["condition"] for m in metas[1::2]} == {"layered"}
    for m in metas:
        assert (m["height"], m["width"]) in SIZES and m["sensor"]["size"] == [m["height"], m["width"]]
        assert m["generator"]["family"] == "mix" and m["generator"]["noise"] == "sensor"
        assert m["event_rate_evs"] == pytest.approx(m["num_events"] / (m["duration_us"] * 1e-6))
        assert 0.05e6 <= m["sensor"]["event_rate_evs"] <= 5e6


def test_loader_returns_what_the_generator_made(mixed: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sensor, "SENSOR_SIZES", SIZES)
    s = CarlaEvent3D(mixed, "train")[2]  # seq_0001 (layered), sample 0
    assert s.sequence == "seq_0001" and s.condition == "layered"
    ref = make_sequence(
        "mix",
        SceneConfig(height=96, width=128),
        "day",
        2,
        np.random.SeedSequence([3, 1]),
        "seq_0001",
        1,
        noise="sensor",
        sensor_size="random",
    ).sample(0)
    np.testing.assert_array_equal(s.events_curr, ref.events_curr)
    for name in ("flow", "flow_valid", "mid", "mid_valid", "depth", "instance", "K"):
        np.testing.assert_array_equal(getattr(s, name), getattr(ref, name))


def test_other_settings_are_refused_and_bad_family_rejected(
    mixed: Path, capsys: pytest.CaptureFixture
) -> None:
    args = [
        str(mixed),
        "--sequences",
        "4",
        "--samples-per-seq",
        "2",
        "--family",
        "layered",
        "--noise",
        "sensor",
        "--sensor-size",
        "random",
        "--seed",
        "3",
        "--quiet",
    ]
    assert generate_main(args) == 2
    assert "other settings" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        generate_main([str(mixed), "--family", "forest"])


def test_layered_family_with_condition_noise_and_fixed_size(tmp_path: Path) -> None:
    args = [
        str(tmp_path),
        "--sequences",
        "1",
        "--samples-per-seq",
        "1",
        "--family",
        "layered",
        "--height",
        "20",
        "--width",
        "28",
        "--quiet",
    ]
    assert generate_main(args) == 0
    meta = yaml.safe_load((tmp_path / "seq_0000" / "metadata.yaml").read_text())
    assert (meta["height"], meta["width"], meta["family"]) == (20, 28, "layered")
    assert "sensor" not in meta


def test_crops_of_mixed_size_frames_batch_and_keep_their_labels(mixed: Path) -> None:
    samples = [s for split in ("train", "val", "test") for s in CarlaEvent3D(mixed, split)]
    assert len({tuple(s.sensor_size) for s in samples}) == 2
    aug = AugmentConfig(crop=(16, 24), crop_min_events=1)
    rng = np.random.default_rng(0)
    for s in samples:
        c = augment_sample(s, aug, rng).check()
        assert c.sensor_size == (16, 24) and c.flow.shape == (2, 16, 24)
        # locate the crop through the principal point, then compare with the full frame
        x0 = int(round(s.K[0, 2] - c.K[0, 2]))
        y0 = int(round(s.K[1, 2] - c.K[1, 2]))
        assert np.array_equal(c.flow, s.flow[:, y0 : y0 + 16, x0 : x0 + 24])
        assert np.array_equal(c.mid_valid, s.mid_valid[y0 : y0 + 16, x0 : x0 + 24])
        for tau, (f, _v) in c.flow_at.items():
            assert np.array_equal(f, s.flow_at[tau][0][:, y0 : y0 + 16, x0 : x0 + 24])
        ev = s.events_curr
        inside = (ev["x"] >= x0) & (ev["x"] < x0 + 24) & (ev["y"] >= y0) & (ev["y"] < y0 + 16)
        assert c.events_curr.size == inside.sum()
        assert np.array_equal(c.events_curr["x"], ev["x"][inside] - x0)
    cfg = ModelConfig(variant="uniform")
    samples = samples[:2] + samples[-2:]  # both sizes
    assert len({tuple(s.sensor_size) for s in samples}) == 2
    items = [SampleDataset(samples, cfg, aug, seed=1)[i] for i in range(len(samples))]
    batch = collate_items(items)
    assert batch["flow"].shape == (len(samples), 2, 16, 24)
    with pytest.raises(LoaderError, match="cannot batch"):
        collate_items([SampleDataset(samples, cfg)[i] for i in range(len(samples))])
    with pytest.raises(LoaderError, match="crop_min_events"):
        AugmentConfig(crop=(16, 24), crop_min_events=-1)


def test_crop_min_events_prefers_crops_with_events() -> None:
    from emotive_core.data.sample import Sample
    from emotive_core.events import EVENT_DTYPE

    h, w = 40, 60
    ev = np.zeros(400, EVENT_DTYPE)
    rng = np.random.default_rng(0)
    ev["x"], ev["y"], ev["t"] = rng.integers(46, 60, 400), rng.integers(0, 40, 400), np.arange(400)
    s = Sample(
        np.zeros(0, EVENT_DTYPE), ev, (h, w), 0, 400, np.zeros((2, h, w), np.float32), np.ones((h, w), bool)
    )
    n = 300

    def hits(aug: AugmentConfig) -> float:
        return float(
            np.mean([augment_sample(s, aug, np.random.default_rng(i)).events_curr.size > 0 for i in range(n)])
        )

    # events only in columns >= 46: a 10 x 10 crop (x0 uniform in 0..50) holds some when x0 >= 37
    p = 14 / 51
    assert hits(AugmentConfig(crop=(10, 10))) == pytest.approx(p, abs=0.08)
    assert hits(AugmentConfig(crop=(10, 10), crop_min_events=1)) == pytest.approx(1 - (1 - p) ** 8, abs=0.05)


def test_mix_training_config_differs_from_the_default_recipe_only_in_its_data() -> None:
    from emotive_core.train import TrainConfig

    mix, small = TrainConfig.from_yaml("train_cpu_mix"), TrainConfig.from_yaml("train_cpu_small")
    assert (mix.model, mix.optim, mix.loss, mix.run) == (small.model, small.optim, small.loss, small.run)
    aug = AugmentConfig.from_dict(mix.data.augment)
    assert aug.crop == (96, 128) and aug.crop_min_events > 0
    assert min(h for h, _ in sensor.SENSOR_SIZES) >= aug.crop[0]  # every sensor size can be cropped
    assert min(w for _, w in sensor.SENSOR_SIZES) >= aug.crop[1]
    # the data: the command the config names in its data section, which parses and asks for the mix
    from emotive_core.data.generate import _parser
    from emotive_core.model.config import CONFIG_DIR

    text = (CONFIG_DIR / "train_cpu_mix.yaml").read_text()
    command = text.split("# data made with: emotive-generate ", 1)[1].splitlines()[0].split()
    args = _parser().parse_args(command)
    assert (args.family, args.noise, args.sensor_size) == ("mix", "sensor", "random")
