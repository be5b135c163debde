"""`emotive-train` on Ctrl-C before its first checkpoint: it stops after the current step, saves
`checkpoint_last.pt` (resumable) and the logs, and exits 0."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml
from test_train import H, W, _cfg

ROOT = Path(__file__).resolve().parents[1]


def test_ctrl_c_before_the_first_checkpoint_saves(tmp_path: Path) -> None:
    from emotive_core.data.generate import main as generate
    from emotive_core.model.inference import read_checkpoint

    data = tmp_path / "data"
    assert (
        generate(
            [
                str(data),
                "--sequences",
                "3",
                "--samples-per-seq",
                "2",
                "--height",
                str(H),
                "--width",
                str(W),
                "--render-hz",
                "500",
                "--seed",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    cfg = _cfg(steps=100_000, batch_size=1).to_dict()
    cfg["run"].update(checkpoint_every=100_000, val_every=0)
    cfg["data"]["num_workers"] = 0
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    err = tmp_path / "stderr.txt"
    with open(err, "w") as f:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "emotive_core.train",
                "--config",
                str(cfg_path),
                "--data",
                str(data),
                "--out",
                str(out),
                "--threads",
                "1",
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=f,
            text=True,
        )
    try:
        deadline = time.monotonic() + 120
        while " 2/100000" not in err.read_text():  # tqdm: two steps done
            assert proc.poll() is None and time.monotonic() < deadline, err.read_text()
            time.sleep(0.1)
        assert not (out / "checkpoint_last.pt").exists()
        proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err.read_text()
    assert "(interrupted)" in stdout and "Traceback" not in err.read_text()
    log = json.loads((out / "log.json").read_text())
    assert log["stop_reason"] == "interrupted" and log["step"] >= 2
    ckpt = read_checkpoint(out / "checkpoint_last.pt")
    assert ckpt["extra"]["step"] == log["step"] and "optimizer" in ckpt["extra"]["train_state"]
    # the training input size is recorded for the node's `input_scale: auto`
    from emotive_core.model.weights import training_input_size

    assert ckpt["extra"]["train_size"] == [H, W] and training_input_size(ckpt["extra"]) == (H, W)
