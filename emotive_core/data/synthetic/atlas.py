"""`TextureAtlas`: mip-mapped, wrap-addressed textures with a trilinear lookup (both scene families)."""

from __future__ import annotations

import numpy as np

from emotive_core.data.synthetic.config import SyntheticError


class TextureAtlas:
    """Square power-of-two textures [n, S, S] with box-filtered mip levels, wrap addressing and
    trilinear lookup (mip level from the pixel footprint, so distant texture does not alias)."""

    def __init__(self, textures: np.ndarray) -> None:
        tex = np.asarray(textures, dtype=np.float32)
        if tex.ndim != 3 or tex.shape[1] != tex.shape[2] or tex.shape[1] & (tex.shape[1] - 1):
            raise SyntheticError(f"TextureAtlas: expected [n, S, S] with S a power of two, got {tex.shape}")
        self.n_tex, self.size = tex.shape[0], tex.shape[1]
        levels = [tex]
        while levels[-1].shape[1] > 4:
            t = levels[-1]
            n, s = t.shape[0], t.shape[1] // 2
            levels.append(t.reshape(n, s, 2, s, 2).mean(axis=(2, 4)))
        self.n_levels = len(levels)
        self.level_offset = np.cumsum([0] + [lv.size for lv in levels[:-1]]).astype(np.int64)
        self.flat = np.concatenate([lv.ravel() for lv in levels])
        if self.flat.size >= 2**31:
            raise SyntheticError(f"TextureAtlas: {self.flat.size} texels is too many (int32 indices)")
        self._level_offset32 = self.level_offset.astype(np.int32)
        # each texel stored with its right, lower and lower-right neighbours (wrapped), so a
        # bilinear lookup is a single gather of 16 bytes
        quads = [
            np.stack(
                [lv, np.roll(lv, -1, 2), np.roll(lv, -1, 1), np.roll(lv, (-1, -1), (1, 2))], axis=-1
            ).reshape(-1, 4)
            for lv in levels
        ]
        self._quads = np.ascontiguousarray(np.concatenate(quads)).view(np.complex128).ravel()

    def _bilinear(self, tid: np.ndarray, u: np.ndarray, v: np.ndarray, lev: np.ndarray) -> np.ndarray:
        size = np.right_shift(np.int32(self.size), lev)
        scale = np.ldexp(np.float32(1.0), -lev)
        uu = u * scale - np.float32(0.5)
        vv = v * scale - np.float32(0.5)
        iu = np.floor(uu)
        iv = np.floor(vv)
        fu = uu - iu
        fv = vv - iv
        mask = size - 1
        idx = self._level_offset32[lev] + tid * (size * size) + (iv.astype(np.int32) & mask) * size
        idx += iu.astype(np.int32) & mask
        q = self._quads[idx].view(np.float32).reshape(-1, 4)  # one 16-byte gather: the 2 x 2 texels
        top = q[:, 0] + fu * (q[:, 1] - q[:, 0])
        bot = q[:, 2] + fu * (q[:, 3] - q[:, 2])
        return top + fv * (bot - top)

    def sample(self, tid: np.ndarray, u: np.ndarray, v: np.ndarray, level: np.ndarray) -> np.ndarray:
        """float32 values [M] at level-0 texel coordinates (u, v) [M] of textures `tid` [M] (int32),
        trilinear between mip levels `level` [M] (0 = full resolution, clipped to the range)."""
        u = np.asarray(u, dtype=np.float32)
        v = np.asarray(v, dtype=np.float32)
        tid = np.asarray(tid, dtype=np.int32)
        lev = np.clip(np.asarray(level, dtype=np.float32), 0.0, self.n_levels - 1.0)
        if self.n_levels == 1:
            return self._bilinear(tid, u, v, np.zeros(u.shape, np.int32))
        l0 = np.minimum(lev.astype(np.int32), self.n_levels - 2)
        w = lev - l0
        a = self._bilinear(tid, u, v, l0)
        b = self._bilinear(tid, u, v, l0 + 1)
        return a + w * (b - a)
