"""Procedural textures of the driving family: ground (with a dashed lane line), facade, object, far."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from emotive_core.data.synthetic.config import SyntheticError


def _noise(
    rng: np.random.Generator, size: int, sigmas: tuple[float, ...], weights: tuple[float, ...]
) -> np.ndarray:
    out = np.zeros((size, size))
    for s, w in zip(sigmas, weights, strict=True):
        layer = ndimage.gaussian_filter(rng.standard_normal((size, size)), s, mode="wrap")
        out += w * layer / (layer.std() + 1e-12)
    return out


def _blocks(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    grid = rng.uniform(-1.0, 1.0, (cells, cells))
    return np.kron(grid, np.ones((size // cells, size // cells)))


def make_texture(rng: np.random.Generator, size: int, kind: str) -> np.ndarray:
    """A tileable texture [size, size] in [-1, 1]: kind in ground, facade, object, far."""
    if kind == "ground":
        t = _noise(rng, size, (1.0, 3.0, 10.0), (0.6, 0.5, 0.5))
        dash = (np.arange(size) % (size // 2)) < size // 4  # dashed lane line along v (the z axis)
        col = size // 2 + rng.integers(-size // 8, size // 8)
        t[:, col - 2 : col + 2] += np.where(dash[:, None], 3.0, 0.0)
    elif kind == "facade":
        t = 1.2 * _blocks(rng, size, int(rng.choice([8, 16]))) + 0.5 * _noise(
            rng, size, (1.0, 4.0), (0.5, 0.5)
        )
        t = ndimage.gaussian_filter(t, 0.7, mode="wrap")
    elif kind == "object":
        t = 1.0 * _blocks(rng, size, int(rng.choice([4, 8, 16]))) + 0.7 * _noise(
            rng, size, (1.0, 3.0), (0.6, 0.4)
        )
        t = ndimage.gaussian_filter(t, 0.7, mode="wrap")
    elif kind == "far":
        t = _noise(rng, size, (2.0, 8.0, 24.0), (0.3, 0.5, 0.6))
    else:
        raise SyntheticError(f"make_texture: unknown kind {kind!r} (ground, facade, object, far)")
    t = t / (np.abs(t).max() + 1e-12)
    return np.tanh(2.0 * t).astype(np.float32) / np.float32(np.tanh(2.0))
