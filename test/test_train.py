"""emotive-train and the data glue: exact resume, time budget, outputs, OneCycle, config errors;
crop / flip augmentation against independent references; the resumable sampler."""

from __future__ import annotations

import csv
import inspect
import json
import math

import numpy as np
import pytest
import torch
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from emotive_core.data.loader import (
    AugmentConfig,
    LoaderError,
    ResumableSampler,
    SampleDataset,
    augment_sample,
    collate_items,
    crop_sample,
    flip_sample,
    pan_sample,
)
from emotive_core.data.synthetic import SceneConfig, generate_sequence
from emotive_core.model.config import ModelConfig
from emotive_core.train import (
    LossConfig,
    OptimConfig,
    TrainConfig,
    TrainError,
    apply_overrides,
    build_optimizer,
    main,
    train,
)

H, W = 32, 48
#: a tiny network: a few thousand parameters, 2 refinements
TINY = dict(variant="emotive", kymo_bins=24, encoder_dims=[8, 12, 16], feature_dim=16, hidden_dim=16,
            context_dim=16, temporal_encoder_dims=[8, 8, 8], temporal_dim=16, corr_dims=[16, 16],
            temporal_corr_dims=[16, 8], ctrl_dims=[16, 8], head_dim=16, iters=2, corr_radius=2,
            context_norm="instance")


@pytest.fixture(scope="module")
def samples():
    torch.set_num_threads(1)
    sc = SceneConfig(height=H, width=W, render_hz=500.0, texture_size=64)
    seqs = [generate_sequence(sc, cond, 2, seed=s, name=f"s{s}") for s, cond in enumerate(("day", "fog"))]
    return [seq.sample(i) for seq in seqs for i in range(2)]


def _cfg(steps: int = 6, **data) -> TrainConfig:
    return TrainConfig.from_dict({
        "model": TINY, "optim": {"steps": steps, "lr": 1e-3},
        "data": {"batch_size": 2, "val_samples": 2, **data},
        "run": {"seed": 3, "checkpoint_every": 2, "val_every": 4, "log_every": 1},
    })


def _read_log(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------------------ training
def test_resume_continues_exactly(samples, tmp_path):
    """3 steps + resume 3 steps == 6 steps straight: parameters, optimiser moments, lr, losses.
    With 4 samples and batch 2 an epoch is 2 steps, so the resume starts mid-epoch (epoch 1, batch 2)."""
    cfg = _cfg(augment={"hflip": 0.5, "vflip": 0.5})
    straight = train(cfg, tmp_path / "a", train_set=samples, val_set=samples[:2], progress=False)
    first = train(cfg, tmp_path / "b", train_set=samples, val_set=samples[:2], progress=False, stop_at=3)
    assert (first.step, first.stop_reason) == (3, "stop_at")
    assert not (tmp_path / "b" / "model.pt").exists()  # an interrupted run writes only the resume state
    second = train(cfg, tmp_path / "b", train_set=samples, val_set=samples[:2], progress=False, resume=True)
    assert (straight.step, second.step, second.stop_reason) == (6, 6, "steps")

    a = torch.load(tmp_path / "a" / "checkpoint_last.pt", weights_only=True)
    b = torch.load(tmp_path / "b" / "checkpoint_last.pt", weights_only=True)
    assert a["state_dict"].keys() == b["state_dict"].keys()
    for k in a["state_dict"]:
        torch.testing.assert_close(b["state_dict"][k], a["state_dict"][k], rtol=1e-5, atol=1e-6, msg=k)
    oa, ob = a["extra"]["train_state"]["optimizer"]["state"], b["extra"]["train_state"]["optimizer"]["state"]
    for i in oa:
        assert float(oa[i]["step"]) == float(ob[i]["step"]) == 6.0
        torch.testing.assert_close(ob[i]["exp_avg_sq"], oa[i]["exp_avg_sq"], rtol=1e-4, atol=1e-12)
    la, lb = _read_log(tmp_path / "a" / "train_log.csv"), _read_log(tmp_path / "b" / "train_log.csv")
    assert [int(r["step"]) for r in lb] == [1, 2, 3, 4, 5, 6]
    for ra, rb in zip(la, lb, strict=True):
        assert float(ra["lr"]) == pytest.approx(float(rb["lr"]), rel=1e-12)
        assert float(ra["loss"]) == pytest.approx(float(rb["loss"]), rel=1e-4)
        assert ra["epoch"] == rb["epoch"]
    assert [r["epoch"] for r in lb] == ["0", "0", "1", "1", "2", "2"]


def test_cli_on_disk_data_time_budget_and_outputs(tmp_path):
    """The console entry on a generated CarlaEvent3D folder; --max-minutes 0 stops after one step,
    saves both checkpoints and the logs; the model checkpoint loads for inference."""
    from emotive_core.data.generate import main as generate
    from emotive_core.model.inference import Emotive

    data = tmp_path / "data"
    assert generate([str(data), "--sequences", "3", "--samples-per-seq", "2", "--height", str(H), "--width",
                     str(W), "--render-hz", "500", "--seed", "1", "--quiet"]) == 0
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(_cfg(steps=50, batch_size=1).to_dict()))
    out = tmp_path / "run"
    argv = ["--config", str(cfg_path), "--data", str(data), "--out", str(out), "--max-minutes", "0",
            "--no-progress", "--threads", "1"]
    assert main(argv) == 0
    log = json.loads((out / "log.json").read_text())
    assert (log["step"], log["stop_reason"], log["total_steps"]) == (1, "time_budget", 50)
    rows = _read_log(out / "train_log.csv")
    assert len(rows) == 1 and math.isfinite(float(rows[0]["loss"])) and float(rows[0]["grad_norm"]) > 0
    assert (out / "loss_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    emo = Emotive.from_checkpoint(out / "model.pt")
    assert emo.cfg == ModelConfig.from_dict(TINY)
    assert yaml.safe_load((out / "config.yaml").read_text())["optim"]["steps"] == 50
    # a second call without --resume refuses to overwrite; with --resume it continues from step 1
    assert main(argv) == 2
    assert main([*argv[:6], "--resume", "--stop-at", "2", "--no-progress"]) == 0
    assert json.loads((out / "log.json").read_text())["step"] == 2


def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(TrainError, match="lrr"):
        TrainConfig.from_dict({"optim": {"lrr": 1.0}})
    with pytest.raises(TrainError, match="modle"):
        TrainConfig.from_dict({"modle": {}})
    with pytest.raises(TrainError, match="hidden_dims"):
        TrainConfig.from_dict({"model": {"hidden_dims": 3}})
    with pytest.raises(TrainError, match="pct_start"):
        OptimConfig(pct_start=1.5)
    with pytest.raises(TrainError, match="augment.crop"):
        TrainConfig.from_dict({"data": {"augment": {"crop": [4, 4]}}})
    with pytest.raises(LoaderError, match="hflip"):
        AugmentConfig(hflip=2.0)


def test_stored_configs_of_earlier_versions_load_without_their_removed_keys():
    """model.window_us / model.extra / data.generate (never read) and an untyped loss dict, as
    checkpoints written before they were removed hold them: dropped by the one stored-config rule;
    a new config naming them is refused like any unknown key."""
    old = _cfg().to_dict()
    old["model"].update(window_us=100_000, extra={"note": "x"})
    old["data"]["generate"] = {"sequences": 60, "height": 96, "width": 128}
    old["loss"] = {"lambda_t": 1e-7, "mid_weight": 20}
    cfg = TrainConfig.from_stored(old)
    assert cfg.model == ModelConfig.from_dict(TINY) == ModelConfig.from_stored(old["model"])
    assert cfg.loss == LossConfig(lambda_t=1e-7, mid_weight=20.0) and cfg.data == _cfg().data
    with pytest.raises(TrainError, match="generate"):
        TrainConfig.from_dict({"data": {"generate": {}}})
    with pytest.raises(TrainError, match="window_us"):
        TrainConfig.from_dict({"model": {"window_us": 100_000}})


def test_loss_section_is_typed_with_the_loss_functions_defaults():
    from emotive_core.model.losses import emotive_loss

    defaults = {k: p.default for k, p in inspect.signature(emotive_loss).parameters.items()
                if p.default is not inspect.Parameter.empty and k != "flow_taus"}
    defaults = {k: v for k, v in defaults.items() if k not in ("flow_valid", "mid_gt", "mid_valid")}
    assert LossConfig().keywords() == defaults  # the paper's values, in one place each
    assert LossConfig(mid_weight="20").mid_weight == 20.0  # YAML number spellings
    with pytest.raises(TrainError, match="gama"):
        TrainConfig.from_dict({"loss": {"gama": 0.8}})
    with pytest.raises(TrainError, match="loss.mid_weight"):
        TrainConfig.from_dict({"loss": {"mid_weight": "heavy"}})
    with pytest.raises(TrainError, match="loss.intermediate"):
        LossConfig(intermediate="yes")


def test_run_iters_is_null_for_the_models_or_a_positive_count():
    assert TrainConfig.from_dict({"run": {"iters": None}}).run.iters is None
    assert TrainConfig.from_dict({"run": {"iters": 3}}).run.iters == 3
    for bad in (0, -1, 2.5, True):
        with pytest.raises(TrainError, match="run.iters"):
            TrainConfig.from_dict({"run": {"iters": bad}})


def test_resume_of_a_checkpoint_that_holds_removed_config_keys(samples, tmp_path):
    cfg = _cfg(steps=2)
    train(cfg, tmp_path, train_set=samples, progress=False, stop_at=1)
    path = tmp_path / "checkpoint_last.pt"
    ckpt = torch.load(path, weights_only=True)
    for stored in (ckpt["extra"]["train_state"]["train_config"], ckpt["extra"]["train_config"]):
        stored["model"].update(window_us=100_000, extra={})
        stored["data"]["generate"] = {"height": H, "width": W}
        stored["loss"] = {"lambda_t": 1e-7}
    ckpt["config"].update(window_us=100_000, extra={})
    torch.save(ckpt, path)
    res = train(cfg, tmp_path, train_set=samples, progress=False, resume=True)
    assert (res.step, res.stop_reason) == (2, "steps") and math.isfinite(res.last_loss)


def test_overrides_and_the_bundled_cpu_config():
    cfg = apply_overrides(_cfg(), ["model.variant=uniform", "optim.lr=1e-3", "data.augment.crop=[16, 24]"])
    assert (cfg.model.variant, cfg.optim.lr, cfg.data.augment["crop"]) == ("uniform", 1e-3, [16, 24])
    with pytest.raises(TrainError, match="bogus"):
        apply_overrides(_cfg(), ["model.bogus=1"])
    with pytest.raises(TrainError, match="SECTION.KEY=VALUE"):
        apply_overrides(_cfg(), ["lr=1"])
    small = TrainConfig.from_yaml("train_cpu_small")
    from emotive_core.model.emotive import EmotiveNet, count_parameters

    n = count_parameters(EmotiveNet(small.model))
    assert 0.5e6 < n < 3e6  # a checkpoint of a few MB
    assert small.optim.clip_grad_norm == 1.0 and small.loss.lambda_t == 1e-7


def test_too_few_samples_for_the_batch(samples, tmp_path):
    with pytest.raises(TrainError, match="fewer than batch_size 8"):
        train(_cfg(batch_size=8), tmp_path, train_set=samples, progress=False)


def test_onecycle_matches_the_linear_one_cycle_formula():
    """Peak lr at step pct_start * steps - 1, lr / div_factor at step 0, lr / div / final_div at the end."""
    oc = OptimConfig(steps=40, lr=1e-3, pct_start=0.25, div_factor=10.0, final_div_factor=100.0)
    opt, sched = build_optimizer(torch.nn.Linear(2, 2), oc)
    lrs = []
    for _ in range(oc.steps):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    lo, hi = oc.lr / oc.div_factor, oc.lr
    end = lo / oc.final_div_factor
    peak = oc.pct_start * oc.steps - 1
    ref = [lo + (hi - lo) * s / peak if s <= peak else hi + (end - hi) * (s - peak) / (oc.steps - 1 - peak)
           for s in range(oc.steps)]
    np.testing.assert_allclose(lrs, ref, rtol=1e-9)
    assert opt.param_groups[0]["weight_decay"] == oc.weight_decay


# ------------------------------------------------------------------------------------------ augmentation
def _iwe(events, flow, t0, dt, size):
    """Image of warped events: each event moved by flow(x) * (t0 + dt - t) / dt, bilinear splat."""
    h, w = size
    x = events["x"].astype(np.float64)
    y = events["y"].astype(np.float64)
    s = (t0 + dt - events["t"].astype(np.float64)) / dt
    xi, yi = events["x"].astype(np.int64), events["y"].astype(np.int64)
    xw = x + s * flow[0, yi, xi]
    yw = y + s * flow[1, yi, xi]
    img = np.zeros((h + 2, w + 2))
    for px, py in zip(xw, yw, strict=True):
        fx, fy = math.floor(px), math.floor(py)
        ax, ay = px - fx, py - fy
        for dx, wx in ((0, 1 - ax), (1, ax)):
            for dy, wy in ((0, 1 - ay), (1, ay)):
                cx, cy = fx + dx + 1, fy + dy + 1
                if 0 <= cx < w + 2 and 0 <= cy < h + 2:
                    img[cy, cx] += wx * wy
    return img[1:-1, 1:-1]


@pytest.mark.parametrize("horizontal", [True, False])
def test_flip_mirrors_events_and_negates_the_flipped_flow_component(samples, horizontal):
    s = samples[0]
    f = flip_sample(s, horizontal)
    f.check()
    # per-pixel reference loop
    comp = 0 if horizontal else 1
    for y in range(0, H, 5):
        for x in range(0, W, 7):
            yy, xx = (y, W - 1 - x) if horizontal else (H - 1 - y, x)
            assert f.flow[comp, yy, xx] == -s.flow[comp, y, x]
            assert f.flow[1 - comp, yy, xx] == s.flow[1 - comp, y, x]
            assert f.mid[yy, xx] == s.mid[y, x] and f.flow_valid[yy, xx] == s.flow_valid[y, x]
            for tau, (fa, _) in f.flow_at.items():
                assert fa[comp, yy, xx] == -s.flow_at[tau][0][comp, y, x]
    np.testing.assert_array_equal(f.events_curr["t"], s.events_curr["t"])
    ax = "x" if horizontal else "y"
    size = W if horizontal else H
    np.testing.assert_array_equal(f.events_curr[ax].astype(int), size - 1 - s.events_curr[ax].astype(int))
    assert f.K[comp, 2] == pytest.approx(size - 1 - s.K[comp, 2])
    # the events moved by the flipped flow give the mirrored image of warped events
    ref = _iwe(s.events_curr, s.flow, s.t_start_us, s.window_us, (H, W))
    got = _iwe(f.events_curr, f.flow, f.t_start_us, f.window_us, (H, W))
    mirrored = ref[:, ::-1] if horizontal else ref[::-1]
    np.testing.assert_allclose(got, mirrored, atol=1e-9)
    wrong = f.flow.copy()
    wrong[comp] *= -1  # flipping the maps without negating the component is a different warp
    assert not np.allclose(_iwe(f.events_curr, wrong, f.t_start_us, f.window_us, (H, W)), mirrored, atol=1e-3)
    # flipping twice gives the sample back
    g = flip_sample(f, horizontal)
    np.testing.assert_array_equal(g.flow, s.flow)
    np.testing.assert_array_equal(g.events_curr, s.events_curr)


@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_crop_cuts_labels_and_shifts_events(samples, data):
    s = samples[1]
    ch = data.draw(st.integers(8, H), label="height")
    cw = data.draw(st.integers(8, W), label="width")
    y0 = data.draw(st.integers(0, H - ch), label="y0")
    x0 = data.draw(st.integers(0, W - cw), label="x0")
    c = crop_sample(s, y0, x0, ch, cw).check()
    assert c.sensor_size == (ch, cw)
    np.testing.assert_array_equal(c.flow, s.flow[:, y0:y0 + ch, x0:x0 + cw])
    np.testing.assert_array_equal(c.depth, s.depth[y0:y0 + ch, x0:x0 + cw])
    for tau in s.flow_at:
        np.testing.assert_array_equal(c.flow_at[tau][1], s.flow_at[tau][1][y0:y0 + ch, x0:x0 + cw])
    for name in ("events_prev", "events_curr"):
        e = getattr(s, name)
        ref = {(int(v["x"]) - x0, int(v["y"]) - y0, int(v["t"]), int(v["p"])) for v in e
               if x0 <= v["x"] < x0 + cw and y0 <= v["y"] < y0 + ch}
        got = getattr(c, name)
        assert len(got) == len(ref)
        assert {(int(v["x"]), int(v["y"]), int(v["t"]), int(v["p"])) for v in got} == ref
    assert c.K[0, 2] == pytest.approx(s.K[0, 2] - x0) and c.K[1, 2] == pytest.approx(s.K[1, 2] - y0)
    with pytest.raises(LoaderError, match="leaves the sensor"):
        crop_sample(s, H - ch + 1, x0, ch, cw)


def test_pan_moves_each_event_by_its_time_and_adds_the_pan_to_the_labels(samples):
    s = samples[0]
    vx, vy = 5.3, -2.6
    p = pan_sample(s, vx, vy).check()
    t0, dt = s.t_start_us, s.window_us
    for name in ("events_prev", "events_curr"):
        # per-event reference loop: the pixel nearest to (x, y) + v (t - t0) / dt, on the sensor or dropped
        ref = []
        for e in getattr(s, name):
            tau = (int(e["t"]) - t0) / dt
            x, y = round(int(e["x"]) + vx * tau), round(int(e["y"]) + vy * tau)
            if 0 <= x < W and 0 <= y < H:
                ref.append((x, y, int(e["t"]), int(e["p"])))
        got = [(int(e["x"]), int(e["y"]), int(e["t"]), int(e["p"])) for e in getattr(p, name)]
        assert got == ref
    assert len(p.events_curr) < len(s.events_curr)  # some left the sensor
    np.testing.assert_allclose(p.flow, s.flow + np.array([vx, vy], np.float32)[:, None, None], atol=1e-5)
    for tau, (f, v) in p.flow_at.items():
        np.testing.assert_allclose(f, s.flow_at[tau][0] + tau * np.array([vx, vy], np.float32)[:, None, None],
                                   atol=1e-5)
        np.testing.assert_array_equal(v, s.flow_at[tau][1])
    np.testing.assert_array_equal(p.flow_valid, s.flow_valid)
    np.testing.assert_array_equal(p.mid, s.mid)
    np.testing.assert_array_equal(p.depth, s.depth)
    # a zero pan changes nothing
    z = pan_sample(s, 0.0, 0.0)
    np.testing.assert_array_equal(z.events_curr, s.events_curr)
    np.testing.assert_array_equal(z.flow, s.flow)
    with pytest.raises(LoaderError, match="augment.pan"):
        AugmentConfig(pan=-1.0)
    # the dataset draws a pan per item within +-pan on each axis
    ds = SampleDataset(samples, ModelConfig.from_dict(TINY), AugmentConfig(pan=4.0), seed=1)
    shifts = []
    for epoch in range(8):
        ds.set_epoch(epoch)
        d = ds.sample(0).flow - s.flow
        assert np.allclose(d, d[:, :1, :1], atol=1e-5)  # one global shift
        shifts.append(d[:, 0, 0])
    shifts = np.array(shifts)
    assert (np.abs(shifts) <= 4.0 + 1e-5).all() and shifts.std(axis=0).min() > 0.5


def test_a_pan_on_part_of_the_samples_can_drop_their_motion_in_depth_label(samples):
    s = samples[0]
    assert s.mid_valid is not None and s.mid_valid.any()
    aug = AugmentConfig(pan=4.0, pan_probability=0.5, pan_drops_mid=True)
    panned = 0
    for seed in range(40):
        a = augment_sample(s, aug, np.random.default_rng(seed))
        if np.array_equal(a.flow, s.flow):  # not panned: labels as they were
            np.testing.assert_array_equal(a.mid_valid, s.mid_valid)
            np.testing.assert_array_equal(a.events_curr, s.events_curr)
        else:  # panned: one global shift, and no M label (the curve's M is no longer the label's)
            d = a.flow - s.flow
            assert np.allclose(d, d[:, :1, :1], atol=1e-5)
            assert not a.mid_valid.any()
            panned += 1
    assert 8 <= panned <= 32, panned  # binomial(40, 0.5): outside [8, 32] with p < 1e-4
    # the default keeps the label on panned samples, and pans every one
    for seed in range(5):
        a = augment_sample(s, AugmentConfig(pan=4.0), np.random.default_rng(seed))
        assert not np.array_equal(a.flow, s.flow)
        np.testing.assert_array_equal(a.mid_valid, s.mid_valid)
    with pytest.raises(LoaderError, match="pan_probability"):
        AugmentConfig(pan=4.0, pan_probability=1.5)
    with pytest.raises(LoaderError, match="pan_drops_mid"):
        AugmentConfig(pan=4.0, pan_drops_mid="yes")  # type: ignore[arg-type]


def test_dataset_items_are_deterministic_per_epoch_and_collate(samples):
    cfg = ModelConfig.from_dict(TINY)
    ds = SampleDataset(samples, cfg, AugmentConfig(crop=(24, 32), hflip=0.5), seed=7)
    a, b = ds[1], ds[1]
    for k in a:
        torch.testing.assert_close(a[k], b[k])
    assert a["voxel_curr"].shape == (cfg.num_bins, 24, 32) and a["kymo_x"].shape == (cfg.kymo_bins, 32)
    assert a["flow"].shape == (2, 24, 32) and a["flow_at"].shape == (3, 2, 24, 32)
    seen = set()
    for epoch in range(6):
        ds.set_epoch(epoch)
        seen.add(float(ds[1]["flow"].sum()))
    assert len(seen) > 1  # other epochs draw other crops / flips
    batch = collate_items([ds[0], ds[1]])
    assert batch["voxel_prev"].shape == (2, cfg.num_bins, 24, 32) and batch["index"].tolist() == [0, 1]
    plain = SampleDataset(samples, cfg)
    with pytest.raises(LoaderError, match="cannot batch 'voxel_prev'"):
        collate_items([plain[0], ds[1]])


def test_resumable_sampler_skips_and_shards():
    data = list(range(10))
    full = list(ResumableSampler(data, seed=5))
    assert sorted(full) == data
    s = ResumableSampler(data, seed=5)
    s.set_epoch(0, start=4)
    assert list(s) == full[4:] and len(s) == 6
    s.set_epoch(1)
    assert list(s) != full  # another epoch, another order
    r0, r1 = ResumableSampler(data, 2, 0, seed=5), ResumableSampler(data, 2, 1, seed=5)
    assert set(r0).isdisjoint(set(r1)) and sorted([*r0, *r1]) == data
    with pytest.raises(LoaderError, match="start 6"):
        r0.set_epoch(0, start=6)


def test_init_fine_tunes_a_checkpoint(samples, tmp_path):
    """--init: the checkpoint's model config and weights replace the config's model and the random
    start (a 0-step run returns exactly them); a missing checkpoint is a TrainError."""
    train(_cfg(steps=2), tmp_path / "a", train_set=samples, val_set=samples[:2], progress=False)
    ref = torch.load(tmp_path / "a" / "model.pt", weights_only=True)
    other = apply_overrides(_cfg(steps=4), ["model.hidden_dim=24", "run.seed=9"])
    res = train(other, tmp_path / "b", train_set=samples, val_set=samples[:2], progress=False,
                init=tmp_path / "a" / "model.pt", stop_at=0)
    assert res.net is not None and res.net.cfg.hidden_dim == TINY["hidden_dim"]
    got = res.net.state_dict()
    assert got.keys() == ref["state_dict"].keys()
    for k, v in ref["state_dict"].items():
        assert torch.equal(got[k], v), k
    fine = train(other, tmp_path / "c", train_set=samples, val_set=samples[:2], progress=False,
                 init=tmp_path / "a" / "model.pt")
    assert fine.step == 4 and fine.net is not None
    assert any(not torch.equal(fine.net.state_dict()[k], v) for k, v in ref["state_dict"].items())
    # provenance: the fine-tuned model names the weights it started from (their SHA-256 as stored)
    init = torch.load(tmp_path / "c" / "model.pt", weights_only=True)["extra"]["init"]
    assert init == {"path": str(tmp_path / "a" / "model.pt"), "state_dict_sha256": ref["state_dict_sha256"]}
    assert "init" not in ref["extra"]  # a run from scratch records none
    with pytest.raises(TrainError, match="--init"):
        train(other, tmp_path / "d", train_set=samples, progress=False, init=tmp_path / "missing.pt")
