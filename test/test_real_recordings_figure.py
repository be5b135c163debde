"""scripts/real_recordings_figure.py: the table reads each run's medians and the first run's baseline."""

from __future__ import annotations

import json
from pathlib import Path

from script_module import load_script


def _load():
    return load_script("real_recordings_figure")


def _write(folder: Path, rec: str, traj: float, lin: float, base: float) -> None:
    med = {"windows": 5.0, "model_trajectory_blurred": traj, "model_linear_blurred": lin,
           "global_translation_blurred": base}
    (folder / rec).mkdir(parents=True)
    (folder / rec / "unlabelled.json").write_text(json.dumps({"recordings": {rec: {"median": med}}}))


def test_table_and_figure(tmp_path: Path) -> None:
    _write(tmp_path / "a", "rec1", 1.1, 1.2, 1.5)
    _write(tmp_path / "b", "rec1", 1.3, 1.25, 9.0)  # the baseline column is the first run's
    mod = _load()
    png = tmp_path / "fig.png"
    runs = ["--run", f"old={tmp_path / 'a'}", "--run", f"new={tmp_path / 'b'}"]
    assert mod.main([*runs, "--out", str(png)]) == 0
    rows = mod.table({"old": mod.read_run(tmp_path / "a"), "new": mod.read_run(tmp_path / "b")}).splitlines()
    assert rows[0] == "| recording | windows | old | new | global translation | zero flow |"
    assert rows[2] == "| rec1 | 5 | 1.100 / 1.200 | 1.300 / 1.250 | 1.500 | 1.000 |"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
