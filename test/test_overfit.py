"""Overfit one tiny synthetic sample: a translating and a looming textured patch, events generated
analytically from the moving texture (log-intensity threshold crossings), exact flow and M."""

from __future__ import annotations

import numpy as np
import torch
from scipy.ndimage import gaussian_filter, map_coordinates

from emotive_core.events import make_events
from emotive_core.model import EmotiveNet, ModelConfig
from emotive_core.model.inputs import collate, prepare_inputs
from emotive_core.model.losses import emotive_loss

H, W, DT = 48, 80, 100_000
VEL_A = np.array([8.0, 3.0])  # px per window, patch A (fronto-parallel translation: M = 1)
ORIGIN_A = np.array([6.0, 14.0])  # top-left of A at t = 0
SIZE_A = 18
CENTRE_B = np.array([58.0, 24.0])  # looming patch B, centred on the optical axis of its motion
HALF_B = 9.0  # half size at t = 0
M_B = 0.75  # Z(1) / Z(0): constant velocity towards the camera, Z(tau) = Z0 (1 - (1 - M_B) tau)
THRESHOLD = 0.12  # log-intensity contrast threshold
STEPS = 60  # render steps per window


def _texture(seed: int, size: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    tex = gaussian_filter(rng.normal(size=(size, size)), 1.5)
    return 0.15 + 0.85 * (tex - tex.min()) / (tex.max() - tex.min())


TEX_A, TEX_B = _texture(1, SIZE_A), _texture(2, 2 * int(HALF_B) + 1)


def _scale_b(tau: np.ndarray | float) -> np.ndarray | float:
    """Image magnification of B relative to t = 0: Z0 / Z(tau)."""
    return 1.0 / (1.0 - (1.0 - M_B) * np.asarray(tau))


def render(tau: float) -> np.ndarray:
    """Log intensity [H, W] at time tau (windows of length 1, tau = 0 the current window start)."""
    ys, xs = np.mgrid[0:H, 0:W].astype(float)
    img = np.full((H, W), 0.5)
    u, v = xs - ORIGIN_A[0] - VEL_A[0] * tau, ys - ORIGIN_A[1] - VEL_A[1] * tau
    inside = (u >= 0) & (u <= SIZE_A - 1) & (v >= 0) & (v <= SIZE_A - 1)
    img[inside] = map_coordinates(TEX_A, [v[inside], u[inside]], order=1)
    k = _scale_b(tau)
    u, v = (xs - CENTRE_B[0]) / k + HALF_B, (ys - CENTRE_B[1]) / k + HALF_B
    inside = (u >= 0) & (u <= 2 * HALF_B) & (v >= 0) & (v <= 2 * HALF_B)
    img[inside] = map_coordinates(TEX_B, [v[inside], u[inside]], order=1)
    return np.log(img)


def make_sample() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Events of [-DT, DT) us (prev + current window), GT flow [2, H, W] px, GT M [H, W], moving mask."""
    taus = np.linspace(-1.0, 1.0, 2 * STEPS + 1)
    ref = render(taus[0])
    xs, ys, ts, ps = [], [], [], []
    for tau in taus[1:]:
        cur = render(tau)
        n = np.trunc((cur - ref) / THRESHOLD).astype(int)  # threshold crossings since the last event
        yy, xx = np.nonzero(n)
        for y, x in zip(yy, xx, strict=True):
            cnt = n[y, x]
            xs += [x] * abs(cnt)
            ys += [y] * abs(cnt)
            ts += [int(round(tau * DT)) - 1] * abs(cnt)
            ps += [1 if cnt > 0 else 0] * abs(cnt)
        ref = ref + n * THRESHOLD
    order = np.argsort(ts, kind="stable")
    ev = make_events(np.array(xs)[order], np.array(ys)[order], np.array(ts)[order], np.array(ps)[order])
    ys_, xs_ = np.mgrid[0:H, 0:W].astype(float)
    flow = np.zeros((2, H, W))
    mid = np.ones((H, W))
    in_a = (
        (xs_ >= ORIGIN_A[0])
        & (xs_ <= ORIGIN_A[0] + SIZE_A - 1)
        & (ys_ >= ORIGIN_A[1])
        & (ys_ <= ORIGIN_A[1] + SIZE_A - 1)
    )
    flow[:, in_a] = VEL_A[:, None]
    in_b = (np.abs(xs_ - CENTRE_B[0]) <= HALF_B) & (np.abs(ys_ - CENTRE_B[1]) <= HALF_B)
    k1 = _scale_b(1.0)
    flow[0, in_b] = (xs_[in_b] - CENTRE_B[0]) * (k1 - 1)
    flow[1, in_b] = (ys_[in_b] - CENTRE_B[1]) * (k1 - 1)
    mid[in_b] = M_B
    return ev, flow.astype(np.float32), mid.astype(np.float32), in_a | in_b


SMALL = ModelConfig(
    encoder_dims=(12, 16, 24),
    feature_dim=24,
    hidden_dim=24,
    context_dim=24,
    temporal_encoder_dims=(8, 12, 16),
    temporal_dim=16,
    corr_dims=(24, 24),
    temporal_corr_dims=(24, 16),
    ctrl_dims=(16, 16),
    head_dim=24,
    iters=3,
    context_norm="instance",
)


def epe_and_logmid(out, flow_gt: np.ndarray, mid_gt: np.ndarray, moving: np.ndarray) -> tuple[float, float]:
    """EPE (px, all pixels) and log-mid (1e4 mean |ln M - ln M_gt| over the moving patches)."""
    f = out.flow[0].detach().numpy()
    m = np.clip(out.motion_in_depth[0, 0].detach().numpy(), 1e-3, None)
    epe = float(np.sqrt(((f - flow_gt) ** 2).sum(0)).mean())
    logmid = float(1e4 * np.abs(np.log(m) - np.log(mid_gt))[moving].mean())
    return epe, logmid


def train(steps: int = 150, seed: int = 0, lr: float = 3e-3, log: bool = False):
    torch.manual_seed(seed)
    # one thread: two threads collapse ~15x when another process keeps a core busy (issue 14)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _train(steps, lr, log)
    finally:
        torch.set_num_threads(threads)


def _train(steps: int, lr: float, log: bool):
    ev, flow_gt, mid_gt, moving = make_sample()
    inputs = prepare_inputs(ev[ev["t"] < 0], ev[ev["t"] >= 0], (H, W), 0, DT, SMALL)
    batch = collate([inputs])
    gt_f = torch.from_numpy(flow_gt)[None]
    gt_m = torch.from_numpy(mid_gt)[None, None]
    net = EmotiveNet(SMALL)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    with torch.no_grad():
        start = epe_and_logmid(net(batch)[-1], flow_gt, mid_gt, moving)
    for step in range(steps):
        outs = net(batch)
        loss, parts = emotive_loss(outs, gt_f, None, gt_m, None)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        sched.step()
        if log and step % 25 == 0:
            print(step, float(loss.detach()), epe_and_logmid(outs[-1], flow_gt, mid_gt, moving))
    with torch.no_grad():
        end = epe_and_logmid(net.eval()(batch)[-1], flow_gt, mid_gt, moving)
    return start, end, len(ev)


def test_overfit_translating_and_looming_patches() -> None:
    (epe0, lm0), (epe1, lm1), n_events = train()
    _, _, mid_gt, moving = make_sample()
    lm_const = float(1e4 * np.abs(np.log(mid_gt))[moving].mean())  # log-mid of predicting M = 1
    print(f"events {n_events}; EPE {epe0:.3f} -> {epe1:.3f} px; log-mid {lm0:.1f} -> {lm1:.1f} "
          f"(M = 1 everywhere: {lm_const:.1f})")
    assert n_events > 1000
    assert epe1 < 0.3 * epe0
    assert lm1 < 0.3 * lm0
