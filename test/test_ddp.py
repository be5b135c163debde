"""Two gloo processes on the loopback: DDP gradients agree across ranks and equal the single-process
gradient of the concatenated batch; `train()` under two ranks keeps them in sync, rank 0 writes."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from emotive_core.data.loader import SampleDataset, collate_items
from emotive_core.data.synthetic import SceneConfig, generate_sequence
from emotive_core.model.config import ModelConfig
from emotive_core.model.emotive import EmotiveNet
from emotive_core.train import LossConfig, TrainConfig, compute_loss, init_distributed, split_batch, train

H, W = 32, 48
# instance norm: batch norm statistics of a half batch differ from the full batch's by design
TINY = dict(variant="emotive", kymo_bins=24, encoder_dims=[8, 12, 16], feature_dim=16, hidden_dim=16,
            context_dim=16, temporal_encoder_dims=[8, 8, 8], temporal_dim=16, corr_dims=[16, 16],
            temporal_corr_dims=[16, 8], ctrl_dims=[16, 8], head_dim=16, iters=2, corr_radius=2,
            context_norm="instance")
LOSS = LossConfig(lambda_t=1e-7)

pytestmark = pytest.mark.timeout(240)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _dist_env(rank: int, world: int, port: int) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank), GLOO_SOCKET_IFNAME="lo")
    torch.set_num_threads(1)


def _worker(rank: int, world: int, port: int, folder: str, samples: list, cfg: dict) -> None:
    """One rank: the DDP gradient of its half of batch.pt, then `train()` on the same process group."""
    _dist_env(rank, world, port)
    env = init_distributed("cpu")
    assert env.distributed and dist.get_backend() == "gloo"
    batch = torch.load(Path(folder) / "batch.pt", weights_only=True)
    per = batch["flow"].shape[0] // world
    part = {k: v[rank * per:(rank + 1) * per] for k, v in batch.items()}
    torch.manual_seed(0)
    net = EmotiveNet(ModelConfig.from_dict(TINY))
    ddp = torch.nn.parallel.DistributedDataParallel(net)
    inputs, targets = split_batch(part, env.device)
    loss, _ = compute_loss(ddp(inputs), targets, LOSS)
    loss.backward()
    torch.save({n: p.grad.detach().clone() for n, p in net.named_parameters() if p.grad is not None},
               Path(folder) / f"grads{rank}.pt")
    del ddp
    res = train(TrainConfig.from_dict(cfg), Path(folder) / "run", train_set=samples, progress=False)
    state = torch.load(Path(folder) / "run" / "checkpoint_last.pt", weights_only=True) if rank == 0 else None
    params = {k: v.detach().clone() for k, v in res.net.state_dict().items()}
    torch.save({"step": res.step, "checkpoint": str(res.checkpoint), "ckpt_state": state, "params": params},
               Path(folder) / f"result{rank}.pt")
    dist.destroy_process_group()


def _run(fn, args, world: int = 2) -> None:
    ctx = mp.start_processes(fn, args=(world, _free_port(), *args), nprocs=world, join=False,
                             start_method="spawn")
    while not ctx.join(timeout=200):
        pass


@pytest.fixture(scope="module")
def samples():
    sc = SceneConfig(height=H, width=W, render_hz=500.0, texture_size=64)
    seqs = [generate_sequence(sc, cond, 2, seed=s, name=f"s{s}") for s, cond in enumerate(("day", "rain"))]
    return [seq.sample(i) for seq in seqs for i in range(2)]


@pytest.fixture(scope="module")
def two_ranks(samples, tmp_path_factory):
    """Run the two gloo ranks once; return (folder, batch)."""
    folder = tmp_path_factory.mktemp("ddp")
    ds = SampleDataset(samples, ModelConfig.from_dict(TINY))
    batch = collate_items([ds[i] for i in range(4)])
    # equal valid-pixel counts per half: the loss of the whole batch is then the mean of the halves'
    for key in ("flow_valid", "mid_valid", "flow_at_valid"):
        batch[key] = torch.ones_like(batch[key])
    torch.save(batch, folder / "batch.pt")
    cfg = {"model": TINY, "optim": {"steps": 2, "lr": 1e-3}, "data": {"batch_size": 1, "val_samples": 0},
           "run": {"checkpoint_every": 0, "val_every": 0, "seed": 1}}
    _run(_worker, (str(folder), samples, cfg))
    return folder, batch


def test_ddp_gradients_agree_and_equal_the_full_batch_gradient(two_ranks):
    tmp_path, batch = two_ranks
    torch.set_num_threads(1)
    cfg = ModelConfig.from_dict(TINY)
    g0 = torch.load(tmp_path / "grads0.pt", weights_only=True)
    g1 = torch.load(tmp_path / "grads1.pt", weights_only=True)

    torch.manual_seed(0)
    net = EmotiveNet(cfg)
    inputs, targets = split_batch(batch, torch.device("cpu"))
    loss, _ = compute_loss(net(inputs), targets, LOSS)
    loss.backward()
    ref = {n: p.grad for n, p in net.named_parameters() if p.grad is not None}
    assert g0.keys() == g1.keys() == ref.keys() and len(ref) > 20
    for n in ref:
        assert torch.equal(g0[n], g1[n]), n  # after the all-reduce both ranks hold the same gradient
    flat = torch.cat([ref[n].flatten() for n in ref])
    got = torch.cat([g0[n].flatten() for n in ref])
    scale = float(flat.abs().max())
    assert scale > 0
    torch.testing.assert_close(got, flat, rtol=1e-3, atol=1e-4 * scale)
    # and a half batch alone is a different gradient (the test can fail)
    half = {k: v[:2] for k, v in batch.items()}
    net.zero_grad()
    hi, ht = split_batch(half, torch.device("cpu"))
    compute_loss(net(hi), ht, LOSS)[0].backward()
    alone = torch.cat([net.get_parameter(n).grad.flatten() for n in ref])
    assert not torch.allclose(alone, flat, rtol=1e-3, atol=1e-4 * scale)


def test_train_under_two_ranks_stays_in_sync(two_ranks):
    tmp_path, _ = two_ranks
    r0 = torch.load(tmp_path / "result0.pt", weights_only=True)
    r1 = torch.load(tmp_path / "result1.pt", weights_only=True)
    assert r0["step"] == r1["step"] == 2
    assert r0["checkpoint"].endswith("checkpoint_last.pt")
    assert r1["checkpoint"] == "None"  # rank 1 wrote nothing
    rows = (tmp_path / "run" / "train_log.csv").read_text().strip().splitlines()
    assert len(rows) == 3  # header + one row per step, from rank 0 only
    for k, v in r0["params"].items():
        assert torch.equal(v, r1["params"][k]), k  # the ranks stepped the same model
        assert torch.equal(v, r0["ckpt_state"]["state_dict"][k]), k
    state = r0["ckpt_state"]
    assert state["extra"]["train_state"]["train_config"]["data"]["batch_size"] == 1
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [
        "checkpoint_last.pt", "config.yaml", "log.json", "loss_curve.png", "model.pt", "train_log.csv"]
