"""Procedural textures with natural-image statistics, made on the fly (nothing downloaded).

All textures are square, power-of-two sized, tileable (wrap-around) float32 arrays in [-1, 1],
ready for `synthetic.TextureAtlas`:

- `fractal_noise`: Gaussian noise with a 1 / f^beta amplitude spectrum (natural images: beta ~ 1).
- `dead_leaves`: occluding disks with radii drawn from p(r) ~ r^-3 (scale invariant; Lee, Mumford
  and Huang 2001), each a flat grey with a little fractal shading.
- `edges`: piecewise-constant regions with sharp boundaries (quantised fractal noise) plus
  straight bars at random orientations (man-made edges).
"""

from __future__ import annotations

import numpy as np

from emotive_core.errors import EmotiveError

TEXTURE_KINDS: tuple[str, ...] = ("dead_leaves", "fractal", "edges")


class TextureError(EmotiveError):
    """Bad texture parameters."""


def _check_size(size: int) -> int:
    if size < 16 or size & (size - 1):
        raise TextureError(f"texture size must be a power of two >= 16, got {size}")
    return int(size)


def _normalise(t: np.ndarray) -> np.ndarray:
    t = t - t.mean()
    return (t / (np.abs(t).max() + 1e-12)).astype(np.float32)


def fractal_noise(rng: np.random.Generator, size: int, beta: float = 1.0) -> np.ndarray:
    """Tileable noise [size, size] in [-1, 1] with amplitude spectrum ~ 1 / f^beta (f in cycles/texture)."""
    size = _check_size(size)
    if not 0.0 <= beta <= 4.0:
        raise TextureError(f"fractal_noise: beta must be in [0, 4], got {beta}")
    f = np.fft.fftfreq(size) * size
    fr = np.hypot(f[:, None], f[None, :])
    fr[0, 0] = 1.0
    spec = (rng.standard_normal((size, size)) + 1j * rng.standard_normal((size, size))) / fr**beta
    spec[0, 0] = 0.0
    return _normalise(np.fft.ifft2(spec).real)


def dead_leaves(
    rng: np.random.Generator, size: int, r_min: float = 1.5, r_max: float | None = None
) -> np.ndarray:
    """Tileable dead-leaves image [size, size] in [-1, 1]: disks (radius px, p(r) ~ r^-3 on
    [r_min, r_max]) painted back to front until the texture is covered."""
    size = _check_size(size)
    r_max = size / 4.0 if r_max is None else float(r_max)
    if not 0.5 <= r_min < r_max:
        raise TextureError(f"dead_leaves: need 0.5 <= r_min < r_max, got {r_min}, {r_max}")
    img = np.zeros((size, size), np.float32)
    covered = np.zeros((size, size), bool)
    shade = 0.15 * fractal_noise(rng, size, 1.0)
    # inverse-CDF draw of p(r) ~ r^-3: 1/r^2 uniform between 1/r_max^2 and 1/r_min^2
    lo, hi = r_max**-2.0, r_min**-2.0
    painted = 0
    while painted < 20_000:
        r = float(rng.uniform(lo, hi) ** -0.5)
        cx, cy = rng.uniform(0.0, size, 2)
        span = np.arange(int(np.floor(-r)), int(np.ceil(r)) + 1)
        xs, ys = (np.floor(cx).astype(int) + span) % size, (np.floor(cy).astype(int) + span) % size
        dx = (np.floor(cx) + span - cx)[None, :]
        dy = (np.floor(cy) + span - cy)[:, None]
        disk = dx**2 + dy**2 <= r * r
        rr = np.broadcast_to(ys[:, None], disk.shape)
        cc = np.broadcast_to(xs[None, :], disk.shape)
        free = disk & ~covered[rr, cc]  # back to front: earlier disks stay on top
        img[rr[free], cc[free]] = rng.uniform(-1.0, 1.0)
        covered[rr[free], cc[free]] = True
        painted += 1
        if painted % 64 == 0 and covered.all():
            break
    return _normalise(img + shade * covered)


def edges(rng: np.random.Generator, size: int, levels: int = 4, bars: int = 6) -> np.ndarray:
    """Tileable sharp-edged texture [size, size] in [-1, 1]: fractal noise quantised to `levels`
    grey levels, plus `bars` straight bars (random angle, width, grey) wrapped around the tile."""
    size = _check_size(size)
    if levels < 2 or bars < 0:
        raise TextureError(f"edges: need levels >= 2 and bars >= 0, got {levels}, {bars}")
    base = fractal_noise(rng, size, 1.6)
    cuts = np.quantile(base, np.linspace(0.0, 1.0, levels + 1)[1:-1])
    grey = rng.uniform(-1.0, 1.0, levels)
    img = grey[np.searchsorted(cuts, base)].astype(np.float32)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    for _ in range(bars):
        # integer wave vectors keep a bar tileable: phase = 2 pi (a x + b y) / size
        a, b = rng.integers(-3, 4, 2)
        if a == 0 and b == 0:
            a = 1
        phase = (a * xx + b * yy) / size + rng.uniform()
        width = rng.uniform(0.03, 0.2)
        img = np.where((phase % 1.0) < width, np.float32(rng.uniform(-1.0, 1.0)), img)
    return _normalise(img)


def make_natural_texture(rng: np.random.Generator, size: int, kind: str | None = None) -> np.ndarray:
    """One texture of `kind` (TEXTURE_KINDS; None draws one uniformly), with random parameters."""
    if kind is None:
        kind = str(rng.choice(TEXTURE_KINDS))
    if kind == "dead_leaves":
        r_max = size / float(rng.uniform(3.0, 8.0))
        return dead_leaves(rng, size, r_min=min(float(rng.uniform(1.0, 3.0)), r_max / 2.0), r_max=r_max)
    if kind == "fractal":
        return fractal_noise(rng, size, float(rng.uniform(0.8, 2.0)))
    if kind == "edges":
        return edges(rng, size, int(rng.integers(2, 6)), int(rng.integers(0, 10)))
    raise TextureError(f"texture kind {kind!r} unknown; known: {', '.join(TEXTURE_KINDS)}")
