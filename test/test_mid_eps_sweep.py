"""scripts/mid_eps_sweep.py: the table's numbers by hand, and what eps does to Algorithm 1's ratio."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from script_module import load_script

from emotive_core.motion_in_depth import motion_in_depth_from_values


def _load():
    return load_script("mid_eps_sweep")


def test_table_by_hand() -> None:
    mod = _load()
    mags = np.array([0.5, 0.5, 3.0, 30.0])  # bins 0-1 (two pixels), 2-5, >= 20
    errs = {1.0: np.array([0.01, 0.03, 0.02, 0.04])}
    zero = np.array([0.0, 0.0, 0.1, 0.3])
    lines = mod.table(errs, zero, mags).splitlines()
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells[:3] == ["1", "250", "100"]  # mean 0.025 -> 250; bin 0-1: (0.01 + 0.03) / 4 -> 100
    assert cells[3:] == ["0", "50", "0", "0", "100"]
    assert [c.strip() for c in lines[3].strip("|").split("|")][:2] == ["M = 1", "1000"]
    assert "50 %" in lines[4] and "25 %" in lines[4]


def test_eps_pulls_only_still_pixels_to_one() -> None:
    """A point at x0 = 40 px approaching with Z1/Z0 = 0.8, seen at scale s: Algorithm 1 at tau = 1 with
    eps = 3 px^2 is exact for a fast pixel and M = 1 for a still one (exact: a = M b)."""
    for s, expect, tol in ((1.0, 0.8, 5e-3), (1e-3, 1.0, 1e-4)):
        z0, z1 = 1.0, 0.8  # Z(tau) / Z(0) at tau = 0 and 1; Z linear in tau
        x1 = 40.0 * s * (1 / z1 - 1)  # displacement px at tau = 1
        v0, v1 = 40.0 * s * 0.2 / z0**2, 40.0 * s * 0.2 / z1**2  # dx / dtau
        disp, vel0, vel1 = (torch.tensor([c, 0.0], dtype=torch.float64) for c in (x1, v0, v1))
        m = motion_in_depth_from_values(disp, vel0, vel1, 1.0, eps=3.0)
        assert float(m) == pytest.approx(expect, abs=tol)
