"""Label-free scores and the self-supervised loss on synthetic events with known motion (and adapt)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import ndimage

from emotive_core.events import EVENT_DTYPE
from emotive_core.model.emotive import EmotiveOutput
from emotive_core.nurbs import clamped_knot_vector, uniform_interior_knots
from emotive_core.recordings import MissingSensorSizeError
from emotive_core.unsupervised.baseline import global_translation, translation_flow
from emotive_core.unsupervised.fwl import flow_warp_loss
from emotive_core.unsupervised.iwe import gaussian_blur, image_of_warped_events
from emotive_core.unsupervised.loss import cmax_loss
from emotive_core.unsupervised.warp import event_trajectories, warp_by_flow, warp_by_trajectory

H, W = 60, 80
V = torch.tensor([7.3, -4.6])  # px per window


def _moving_dots(
    v: torch.Tensor = V, n_dots: int = 120, n: int = 12_000, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Events of dots translating by `v` over the window, at integer pixels: `(xy [N, 2], tau [N])`."""
    g = torch.Generator().manual_seed(seed)
    dots = torch.rand(n_dots, 2, generator=g) * torch.tensor([W - 1.0, H - 1.0])
    idx = torch.randint(0, n_dots, (n,), generator=g)
    tau = torch.rand(n, generator=g).sort().values
    xy = torch.round(dots[idx] + tau[:, None] * v)
    keep = (xy[:, 0] >= 0) & (xy[:, 0] < W) & (xy[:, 1] >= 0) & (xy[:, 1] < H)
    return xy[keep], tau[keep]


def _linear_output(v: torch.Tensor, c: torch.Tensor, n_ctrl: int = 5, degree: int = 3) -> EmotiveOutput:
    """A uniform cubic NURBS whose control points sit at `c * greville_i * v`: `T(tau) = c tau v` exactly."""
    knots = clamped_knot_vector(uniform_interior_knots(n_ctrl, degree), degree)  # [m]
    greville = torch.stack([knots[i + 1 : i + 1 + degree].mean() for i in range(n_ctrl)])  # [n_ctrl]
    ctrl = (c * greville[:, None] * v[None, :])[None, :, :, None, None].expand(1, n_ctrl, 2, H, W)
    return EmotiveOutput(
        ctrl,
        knots[None, :, None, None].expand(1, -1, H, W).contiguous(),
        torch.ones(1, n_ctrl, H, W),
        torch.ones(1, n_ctrl, H, W),
        ctrl[:, -1],
        torch.ones(1, 1, H, W),
        degree,
    )


def test_iwe_bilinear_splat_matches_hand_values_and_keeps_mass() -> None:
    img = image_of_warped_events(torch.tensor([[2.25, 1.5], [0.0, 0.0]]), (4, 5))
    want = np.zeros((4, 5))
    want[1, 2], want[1, 3], want[2, 2], want[2, 3] = 0.75 * 0.5, 0.25 * 0.5, 0.75 * 0.5, 0.25 * 0.5
    want[0, 0] = 1.0
    np.testing.assert_allclose(img.numpy(), want, atol=1e-7)


def test_gaussian_blur_matches_scipy() -> None:
    img = torch.rand(2, 30, 40, dtype=torch.float64)
    ref = ndimage.gaussian_filter(img[1].numpy(), 1.0, mode="constant", truncate=3.0)
    np.testing.assert_allclose(gaussian_blur(img, 1.0)[1].numpy(), ref, atol=1e-12)


def test_fwl_is_one_for_zero_flow_and_highest_for_the_true_flow() -> None:
    xy, tau = _moving_dots()
    zero = flow_warp_loss(xy, warp_by_flow(xy, tau, torch.zeros(2, H, W)), (H, W))
    assert zero.plain == 1.0 and zero.blurred == 1.0
    scores = {
        name: flow_warp_loss(xy, warp_by_flow(xy, tau, translation_flow(v, (H, W))), (H, W))
        for name, v in {
            "true": V,
            "half": 0.5 * V,
            "more": 1.4 * V,
            "reverse": -V,
            "perpendicular": torch.tensor([4.6, 7.3]),
        }.items()
    }
    for kind in ("plain", "blurred"):
        best = max(scores, key=lambda k: getattr(scores[k], kind))
        assert best == "true", (kind, scores)
        assert getattr(scores["true"], kind) > 2.0


def test_trajectory_warp_of_a_linear_nurbs_equals_the_flow_warp() -> None:
    xy, tau = _moving_dots()
    out = _linear_output(V, torch.tensor(1.0))
    traj = event_trajectories(out.control_points[0], out.weights[0], out.knots[0], out.degree, xy)
    for ref in (0.0, 0.5, 1.0):
        np.testing.assert_allclose(
            warp_by_trajectory(xy, tau, traj, ref).numpy(),
            warp_by_flow(xy, tau, translation_flow(V, (H, W)), ref).numpy(),
            atol=1e-4,
        )


def test_global_translation_baseline_recovers_a_known_translation() -> None:
    xy, tau = _moving_dots()
    v = global_translation(xy, tau, (H, W))
    assert torch.allclose(v, V, atol=0.3), v


def test_cmax_loss_gradient_points_towards_the_true_motion() -> None:
    xy, tau = _moving_dots()
    grads = {}
    for c0 in (0.5, 1.5):
        c = torch.tensor(c0, requires_grad=True)
        loss, parts = cmax_loss(_linear_output(V, c), [(xy, tau)], tv_weight=0.0, bend_weight=0.0)
        loss.backward()
        grads[c0] = float(c.grad)
    assert grads[0.5] < 0.0 < grads[1.5], grads  # descent moves c towards 1 from both sides
    with torch.no_grad():
        at_true = cmax_loss(
            _linear_output(V, torch.tensor(1.0)), [(xy, tau)], tv_weight=0.0, bend_weight=0.0
        )[0]
        at_zero = cmax_loss(
            _linear_output(V, torch.tensor(0.0)), [(xy, tau)], tv_weight=0.0, bend_weight=0.0
        )[0]
    assert float(at_zero) == pytest.approx(1.0) and float(at_true) < 0.5


def test_the_linear_warp_alone_trains_the_flow_and_leaves_the_curve_to_the_labels() -> None:
    """`warps=("linear",)` (`emotive-train --unlabelled-warp linear`): the focus term's gradient reaches
    the flow `T(1)` only, never the interior control points that shape the curve and so M."""
    import dataclasses

    from emotive_core.unsupervised.loss import focus_ratio

    xy, tau = _moving_dots()
    grads = {}
    for warps in (("linear",), ("trajectory", "linear")):
        out = _linear_output(V, torch.tensor(0.7))
        ctrl = out.control_points.detach().clone().requires_grad_(True)
        out = dataclasses.replace(out, control_points=ctrl, flow=ctrl[:, -1])
        focus_ratio(xy, tau, out, 0, warps=warps).backward()
        grads[warps] = ctrl.grad.abs().flatten(2).sum(-1)[0]  # [N_c, 2]
    linear, both = grads[("linear",)], grads[("trajectory", "linear")]
    assert float(linear[:-1].sum()) == 0.0 and float(linear[-1].sum()) > 0.0
    assert float(both[1:-1].sum()) > 0.0  # the trajectory warp moves the interior points too
    with pytest.raises(ValueError, match="warps"):
        focus_ratio(xy, tau, out, 0, warps=("bent",))


def _write_recording(path, seconds: float = 1.0, v_px_s: tuple[float, float] = (40.0, 20.0)) -> None:
    """An npz recording of dots translating at `v_px_s` on a 48 x 64 sensor."""
    g = np.random.default_rng(0)
    n = int(20_000 * seconds)
    t = np.sort(g.integers(0, int(seconds * 1e6), n))
    dots = g.uniform(0, [64, 48], (60, 2))
    idx = g.integers(0, 60, n)
    x = np.mod(dots[idx, 0] + t * 1e-6 * v_px_s[0], 64).astype(int)
    y = np.mod(dots[idx, 1] + t * 1e-6 * v_px_s[1], 48).astype(int)
    ev = np.empty(n, EVENT_DTYPE)
    ev["x"], ev["y"], ev["t"], ev["p"] = x, y, t, g.integers(0, 2, n)
    np.savez(path, x=ev["x"], y=ev["y"], t=ev["t"], p=ev["p"], sensor_size=np.array([48, 64]))


def _sizeless_copy(rec):
    """The events of the npz recording `rec` in an .npy file beside it, which holds no sensor size."""
    data = np.load(rec)
    ev = np.empty(len(data["t"]), EVENT_DTYPE)
    for k in ("x", "y", "t", "p"):
        ev[k] = data[k]
    out = rec.with_name(rec.stem + "_sizeless.npy")
    np.save(out, ev)
    return out


def test_adapt_writes_a_checkpoint_that_loads_like_any_other(tmp_path) -> None:
    from tiny_model import TINY

    from emotive_core.model.inference import Emotive
    from emotive_core.unsupervised import adapt as adapt_mod

    src = tmp_path / "tiny.pt"
    Emotive.from_config({"variant": "emotive", **TINY}, seed=0).save_checkpoint(src)
    rec = tmp_path / "rec.npz"
    _write_recording(rec)
    out = tmp_path / "adapted.pt"
    rc = adapt_mod.main(
        [
            "--checkpoint",
            str(src),
            "--data",
            str(rec),
            "--out",
            str(out),
            "--steps",
            "2",
            "--report",
            str(tmp_path / "r.json"),
            "--no-progress",
        ]
    )
    assert rc == 0
    before, after = Emotive.from_checkpoint(src), Emotive.from_checkpoint(out)
    assert after.meta["extra"]["adapted"]["steps"] == 2
    diff = [
        float((a - b).detach().abs().max())
        for a, b in zip(after.net.parameters(), before.net.parameters(), strict=True)
    ]
    assert max(diff) > 0.0  # the weights moved
    import json

    report = json.loads((tmp_path / "r.json").read_text())
    r = report["recordings"]["rec"]
    assert r["held_back_windows"] == 2 and r["median"]["zero_blurred"] == 1.0
    assert r["median"]["global_translation_blurred"] > 1.0
    assert isinstance(report["warnings"], list)


def test_adapt_refuses_a_recording_too_short(tmp_path) -> None:
    from emotive_core.unsupervised.training import UnlabelledDataError as AdaptError
    from emotive_core.unsupervised.training import open_recording

    rec = tmp_path / "short.npz"
    _write_recording(rec, seconds=0.25)
    with pytest.raises(AdaptError, match="too short"):
        open_recording(rec)


def test_adapt_refuses_an_augmentation_that_is_no_probability(tmp_path) -> None:
    from emotive_core.unsupervised import adapt as adapt_mod

    rec = tmp_path / "rec.npz"
    _write_recording(rec)
    with pytest.raises(adapt_mod.AdaptError, match="augment 1.5"):
        adapt_mod.adapt("unused.pt", [rec], tmp_path / "out.pt", steps=1, augment=1.5)


def test_sampled_windows_are_transformed_at_the_asked_rate(tmp_path) -> None:
    """At augment 0 every sampled window is the recording's own (the sensor keeps its shape and the
    dots move as recorded); at 1 about half are transposed (a 48 x 64 sensor becomes 64 x 48)."""
    from emotive_core.model.config import ModelConfig
    from emotive_core.unsupervised.training import WindowSampler, open_recording

    rec_path = tmp_path / "rec.npz"
    _write_recording(rec_path)
    rec = open_recording(rec_path)
    cfg = ModelConfig()
    for augment, lo, hi in ((0.0, 0, 0), (1.0, 8, 32)):
        sampler = WindowSampler([rec], seed=0, augment=augment)
        transposed = sum(int(sampler.sample(cfg)[0]["voxel_curr"].shape[-1] == 48) for _ in range(40))
        assert lo <= transposed <= hi, (augment, transposed)


def test_eval_unlabelled_writes_the_report_and_pictures(tmp_path) -> None:
    import json

    from tiny_model import TINY

    from emotive_core.evaluate import main as eval_main
    from emotive_core.model.inference import Emotive

    ckpt = tmp_path / "tiny.pt"
    Emotive.from_config({"variant": "emotive", **TINY}, seed=0).save_checkpoint(ckpt)
    rec = tmp_path / "rec.npz"
    _write_recording(rec, seconds=0.5)
    out = tmp_path / "eval"
    assert (
        eval_main(["--unlabelled", str(rec), "--checkpoint", str(ckpt), "--out", str(out), "--no-progress"])
        == 0
    )
    report = json.loads((out / "unlabelled.json").read_text())
    r = report["recordings"]["rec"]
    assert len(r["windows"]) == 3 and report["window_us"] == 100_000
    for w in r["windows"]:
        assert w["zero_plain"] == 1.0 and w["zero_blurred"] == 1.0
        # dots move (4, 2) px per window: the baseline finds it (a translation by construction)
        assert abs(w["baseline_vx"] - 4.0) < 0.5 and abs(w["baseline_vy"] - 2.0) < 0.5
        assert w["global_translation_blurred"] > 1.2
    assert {p.name for p in out.iterdir()} == {
        "unlabelled.json",
        "unlabelled.md",
        "rec_iwe.png",
        "rec_fwl.png",
    }
    assert "global translation" in (out / "unlabelled.md").read_text()
    # a file without a sensor size takes it from REC:HxW, and scores as the same events with one
    out2 = tmp_path / "eval2"
    recs = [str(rec), f"{_sizeless_copy(rec)}:48x64"]
    argv = ["--unlabelled", *recs, "--checkpoint", str(ckpt), "--out", str(out2), "--no-progress"]
    assert eval_main(argv) == 0
    both = json.loads((out2 / "unlabelled.json").read_text())["recordings"]
    assert both["rec_sizeless"]["windows"] == both["rec"]["windows"] == r["windows"]


def test_train_mixes_the_unlabelled_loss_into_the_supervised_one(tmp_path) -> None:
    from emotive_core.data.synthetic import SceneConfig, generate_sequence
    from emotive_core.train import TrainConfig, train

    torch.set_num_threads(1)
    sc = SceneConfig(height=48, width=64, render_hz=500.0, texture_size=64)
    seq = generate_sequence(sc, "day", 2, seed=0, name="s0")
    samples = [seq.sample(i) for i in range(2)]
    rec = tmp_path / "rec.npz"
    _write_recording(rec, seconds=0.5)
    sizeless = _sizeless_copy(rec)
    tiny = {
        "variant": "emotive",
        "kymo_bins": 24,
        "encoder_dims": [8, 12, 16],
        "feature_dim": 16,
        "hidden_dim": 16,
        "context_dim": 16,
        "temporal_encoder_dims": [8, 8, 8],
        "temporal_dim": 16,
        "corr_dims": [16, 16],
        "temporal_corr_dims": [16, 8],
        "ctrl_dims": [16, 8],
        "head_dim": 16,
        "iters": 2,
        "corr_radius": 2,
    }
    cfg = TrainConfig.from_dict(
        {
            "model": tiny,
            "optim": {"steps": 2, "lr": 1e-3},
            "data": {"batch_size": 1, "val_samples": 0},
            "run": {"seed": 0, "log_every": 1},
        }
    )
    with pytest.raises(MissingSensorSizeError, match="FILE:HxW"):
        train(cfg, tmp_path / "run", train_set=samples, progress=False, unlabelled=[str(sizeless)])
    from emotive_core.train.config import TrainError

    with pytest.raises(TrainError, match="--unlabelled-warp"):
        train(cfg, tmp_path / "run", train_set=samples, progress=False, unlabelled=[str(rec)],
              unlabelled_warps=["bent"])
    res = train(cfg, tmp_path / "run", train_set=samples, progress=False,
                unlabelled=[str(rec), f"{sizeless}:48x64"], unlabelled_warps=["linear"])
    assert res.step == 2
    import csv

    rows = list(csv.DictReader(open(tmp_path / "run" / "train_log.csv")))
    focus = [float(r["loss_cmax_focus"]) for r in rows]
    assert len(focus) == 2 and all(0.0 < f < 2.0 for f in focus)
    assert all(float(r["loss_grad_supervised"]) > 0 and float(r["loss_grad_cmax"]) > 0 for r in rows)


REAL = __import__("pathlib").Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real"


@pytest.mark.skipif(not (REAL / "evbench" / "seq_0001_e.mat").is_file(), reason="real recordings absent")
def test_the_baseline_sharpens_a_real_panning_camera() -> None:
    """evbench seq 1: a camera on a pan-tilt unit; one global translation explains much of each window."""
    from emotive_core.unsupervised.score import score_window
    from emotive_core.unsupervised.windows import load_events, window_starts

    events, size = load_events(REAL / "evbench" / "seq_0001_e.mat", (180, 240))
    starts = window_starts(int(events["t"][0]) + 100_000, int(events["t"][-1]))
    for t0 in starts[2:4]:
        s = score_window(None, events, size, t0)
        assert s.fwl["zero"].blurred == 1.0
        assert s.fwl["global_translation"].blurred > 1.02, s.row()


def test_bag_process_prints_the_same_unlabelled_summary_as_eval(tmp_path, capsys) -> None:
    from tiny_model import TINY

    from emotive_core.data.carla import write_sequence, write_splits
    from emotive_core.data.synthetic import SceneConfig, generate_sequence
    from emotive_core.evaluate import main as eval_main
    from emotive_core.model.inference import Emotive
    from emotive_ros.bag_convert import convert_carla
    from emotive_ros.bag_tool import main as bag_main

    torch.set_num_threads(1)
    seq = generate_sequence(SceneConfig(height=32, width=48), "day", 4, np.random.SeedSequence([5, 0]), "s0")
    write_sequence(tmp_path / "carla", seq)
    write_splits(tmp_path / "carla", {"train": [], "val": [], "test": ["s0"]}, {})
    bag = tmp_path / "bag"
    convert_carla(tmp_path / "carla" / "s0", bag, progress=False)
    ckpt = tmp_path / "tiny.pt"
    Emotive.from_config({"variant": "emotive", **TINY}, seed=0).save_checkpoint(ckpt)
    assert (
        bag_main(
            [
                "process",
                str(bag),
                str(tmp_path / "out"),
                "--checkpoint",
                str(ckpt),
                "--outputs",
                "flow",
                "--unlabelled-summary",
                "--no-progress",
            ]
        )
        == 0
    )
    printed = [
        ln.removeprefix("unlabelled ")
        for ln in capsys.readouterr().out.splitlines()
        if ln.startswith("unlabelled ") and "report in" not in ln
    ]
    assert len(printed) == 1 and "zero flow 1.000" in printed[0]
    assert bag_main(["export-events", str(bag), str(tmp_path / "bag.npz"), "--no-progress"]) == 0
    capsys.readouterr()
    assert (
        eval_main(
            [
                "--unlabelled",
                str(tmp_path / "bag.npz"),
                "--checkpoint",
                str(ckpt),
                "--out",
                str(tmp_path / "eval"),
                "--no-progress",
            ]
        )
        == 0
    )
    from_eval = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("bag:")]
    assert from_eval == printed


def test_the_bend_prior_is_zero_on_a_straight_path_and_grows_with_the_bend() -> None:
    from emotive_core.unsupervised.loss import trajectory_bend

    straight = float(trajectory_bend(_linear_output(V, torch.tensor(1.0))))
    out = _linear_output(V, torch.tensor(1.0))
    bent = out.control_points.clone()
    bent[:, 1:-1] = bent[:, -1:]  # jump to the end point at once: T(tau) is about T(1) for tau > 0
    out.control_points = bent
    assert straight < 1e-2 and float(trajectory_bend(out)) > 0.3 * float(V.norm())


def test_balanced_grads_give_the_second_loss_its_share_of_the_supervised_norm() -> None:
    """g = g_sup + share |g_sup| / |g_2| g_2, by hand: g_sup = (3, 4) (norm 5), g_2 = (0, 0.01)."""
    from emotive_core.train.step import add_balanced_grads

    a, b = torch.zeros(1, requires_grad=True), torch.zeros(1, requires_grad=True)
    a.grad, b.grad = torch.tensor([0.0]), torch.tensor([0.01])
    n_sup, n_2 = add_balanced_grads([a, b], [torch.tensor([3.0]), torch.tensor([4.0])], share=2.0)
    assert (n_sup, round(n_2, 6)) == (5.0, 0.01)
    assert torch.allclose(a.grad, torch.tensor([3.0])) and torch.allclose(b.grad, torch.tensor([14.0]))
    c = torch.zeros(1, requires_grad=True)  # no gradient of the second loss: the supervised one alone
    add_balanced_grads([c], [torch.tensor([1.5])], share=1.0)
    assert torch.equal(c.grad, torch.tensor([1.5]))


def test_the_deformation_term_is_zero_for_a_translation_and_one_for_a_collapse() -> None:
    """det(I + dT/dx) - 1 by hand: a translation keeps every area (0); T(tau) = -tau (x - c) shrinks the
    window's area by (1 - tau)^2, i.e. to a point at tau = 1: mean over DEFORM_TAUS of ((1-tau)^2 - 1)^2."""
    from emotive_core.unsupervised.loss import DEFORM_TAUS, warp_deformation

    xy, tau = _moving_dots()
    assert float(warp_deformation(_linear_output(V, torch.tensor(1.0)), [(xy, tau)])) < 1e-10
    out = _linear_output(V, torch.tensor(1.0))
    grid = torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32)
    ys, xs = torch.meshgrid(*grid, indexing="ij")
    towards = torch.stack([(W - 1) / 2 - xs, (H - 1) / 2 - ys])  # c - x, [2, H, W]
    knots = out.knots[0, :, 0, 0]
    greville = torch.stack([knots[i + 1 : i + 4].mean() for i in range(out.control_points.shape[1])])
    out.control_points = (greville[:, None, None, None] * towards[None])[None]  # T(tau) = tau (c - x)
    want = sum(((1 - t) ** 2 - 1) ** 2 for t in DEFORM_TAUS) / len(DEFORM_TAUS)
    assert float(warp_deformation(out, [(xy, tau)])) == pytest.approx(want, rel=1e-4)


@pytest.mark.parametrize(
    ("flips", "reverse", "want"),
    [
        ((False, False, False), False, (7.3, -4.6)),
        ((True, False, False), False, (-7.3, -4.6)),
        ((False, True, False), False, (7.3, 4.6)),
        ((False, False, True), False, (-4.6, 7.3)),
        ((True, True, True), False, (4.6, -7.3)),
        ((False, False, False), True, (-7.3, 4.6)),
        ((True, False, True), True, (4.6, 7.3)),
    ],
)
def test_augmented_windows_move_as_the_symmetry_says(flips, reverse, want) -> None:
    """The baseline's grid search (an independent estimate) finds the transformed motion in both
    windows of the augmented pair; no event is lost; reversal flips polarity."""
    from emotive_core.unsupervised.training import augment_window
    from emotive_core.unsupervised.warp import event_coordinates
    from emotive_core.unsupervised.windows import window_events

    dt, t0 = 100_000, 100_000
    xy0, tau0 = _moving_dots(n=12_000, seed=1)
    xy1, tau1 = _moving_dots(n=12_000, seed=1)
    xy1 = torch.round(xy1 + V)  # the same dots, one window later
    keep = (xy1[:, 0] >= 0) & (xy1[:, 0] < W) & (xy1[:, 1] >= 0) & (xy1[:, 1] < H)
    xy1, tau1 = xy1[keep], tau1[keep]
    xy, tau = torch.cat([xy0, xy1]), torch.cat([tau0, tau1 + 1.0])
    ev = np.empty(len(xy), EVENT_DTYPE)
    ev["x"], ev["y"] = xy[:, 0].numpy(), xy[:, 1].numpy()
    ev["t"] = (t0 - dt + np.floor(tau.numpy().astype(np.float64) * dt)).astype(np.int64)
    ev["p"] = np.arange(len(ev)) % 3 == 0
    ev = ev[np.argsort(ev["t"], kind="stable")]
    out, size = augment_window(ev, (H, W), t0, dt, flips, reverse)
    assert size == ((W, H) if flips[2] else (H, W))
    assert len(out) == len(ev) and bool((np.diff(out["t"]) >= 0).all())
    assert int(out["p"].sum()) == (len(ev) - int(ev["p"].sum()) if reverse else int(ev["p"].sum()))
    for window in window_events(out, t0, dt):
        wxy, wtau = event_coordinates(window, int(window["t"].min()) // dt * dt, dt)
        v = global_translation(wxy, wtau, size)
        assert torch.allclose(v, torch.tensor(want), atol=0.5), (v, want)


def test_adapt_warns_of_implausible_motion_in_depth() -> None:
    from emotive_core.unsupervised.adapt import MAX_PLAUSIBLE_ABS_LOG_MID, implausible_motion_in_depth

    def rec(after: float | None) -> dict:
        return {"median": {"before_median_abs_log_mid": 0.03, "after_median_abs_log_mid": after}}

    report = {
        "recordings": {
            "ok": rec(0.05),
            "edge": rec(MAX_PLAUSIBLE_ABS_LOG_MID),
            "bad": rec(7.3),
            "none": rec(None),
        }
    }
    (line,) = implausible_motion_in_depth(report)
    assert line.startswith("bad: median |ln M| after adaptation is 7.30") and "1.48e+03" in line


def test_adapt_sums_the_gradients_of_k_windows_per_step(tmp_path, monkeypatch) -> None:
    from tiny_model import TINY

    from emotive_core.model.inference import Emotive
    from emotive_core.unsupervised import adapt as adapt_mod
    from emotive_core.unsupervised.training import WindowSampler

    src = tmp_path / "tiny.pt"
    Emotive.from_config({"variant": "emotive", **TINY}, seed=0).save_checkpoint(src)
    rec = tmp_path / "rec.npz"
    _write_recording(rec)
    with pytest.raises(adapt_mod.AdaptError, match="windows_per_step 0"):
        adapt_mod.adapt(src, [rec], tmp_path / "out.pt", steps=1, windows_per_step=0)
    sampled = []
    sample = WindowSampler.sample

    def counting(self, cfg, device="cpu"):
        sampled.append(1)
        return sample(self, cfg, device)

    monkeypatch.setattr(WindowSampler, "sample", counting)
    steps = []
    step = torch.optim.Adam.step

    def counting_step(self, *a, **k):
        steps.append(1)
        return step(self, *a, **k)

    monkeypatch.setattr(torch.optim.Adam, "step", counting_step)
    report = adapt_mod.adapt(
        src, [rec], tmp_path / "out.pt", minutes=None, steps=2, windows_per_step=3, progress=False,
        input_scale=0.5,
    )  # fmt: skip
    assert (len(sampled), len(steps), report["steps"], report["windows_per_step"]) == (6, 2, 2, 3)
    assert report["recordings"]["rec"]["input_scale"] == 0.5  # auto would be 1 on this 48 x 64 sensor
