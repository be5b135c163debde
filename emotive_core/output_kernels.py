"""Single-pass builders of the node's per-window output arrays (numba; numpy elsewhere is the reference).

At 640 x 480 every window the node turns flow `[2, H, W]` and motion in depth `[H, W]` into a
scene-flow point block, a colour-wheel image and a motion-in-depth colour image. Written as chains
of numpy operations these take 10-20 passes over the image each (~20 ms per window together,
`bench/node_cost.py`); these kernels take one pass (two for the auto-scaled colour wheel). Each has
a numpy reference it is tested against: `emotive_core.scene_flow` (the rule, in torch) and
`msg_adapters.images` (the colour maps).

`available()` is False where numba does not import or `EMOTIVE_NO_NUMBA` is set; callers then take
their numpy path.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from emotive_core.numba_kernels import LazyKernels, jit

__all__ = [
    "KERNELS",
    "available",
    "colour_index_bgr",
    "flow_wheel_bgr",
    "scene_flow_block",
    "scene_flow_block_shape",
]


def _scene_flow_py(
    flow: np.ndarray, mid: np.ndarray, kinv: np.ndarray, depth: np.ndarray, stride: int, out: np.ndarray
) -> None:
    with_depth = depth.shape[0] == mid.shape[0]
    for i in range(out.shape[0]):
        v = i * stride
        for j in range(out.shape[1]):
            u = j * stride
            m = mid[v, u]
            m1 = m - 1.0
            a = m1 * u + m * flow[0, v, u]
            b = m1 * v + m * flow[1, v, u]
            z = depth[v, u] if with_depth else 1.0
            for c in range(3):
                out[i, j, c] = z * (kinv[c, 0] * u + kinv[c, 1] * v + kinv[c, 2])
                out[i, j, 3 + c] = z * (kinv[c, 0] * a + kinv[c, 1] * b + kinv[c, 2] * m1)


def _max_radius_py(flow: np.ndarray) -> float:
    best = 0.0
    for v in range(flow.shape[1]):
        for u in range(flow.shape[2]):
            fu, fv = flow[0, v, u], flow[1, v, u]
            r = fu * fu + fv * fv
            if r > best:  # NaN compares false: non-finite flow never sets the scale
                best = r
    return math.sqrt(best) if math.isfinite(best) else 0.0


def _flow_wheel_py(flow: np.ndarray, radius: float, lut: np.ndarray, cells: int, out: np.ndarray) -> None:
    half = np.float32((cells - 1) / 2.0)
    rad_min = np.float32(radius)
    inside = half / rad_min  # the scale of every vector shorter than the radius (no sqrt, no division)
    for v in range(flow.shape[1]):
        for u in range(flow.shape[2]):
            fu = np.float32(flow[0, v, u])
            fv = np.float32(flow[1, v, u])
            if not (math.isfinite(fu) and math.isfinite(fv)):
                out[v, u, 0] = out[v, u, 1] = out[v, u, 2] = 0
                continue
            r2 = fu * fu + fv * fv
            scale = inside if r2 <= rad_min * rad_min else half / np.float32(math.sqrt(r2))
            iu = int(math.floor(np.float32(fu * scale) + half + np.float32(0.5)))  # rint but at exact ties
            iv = int(math.floor(np.float32(fv * scale) + half + np.float32(0.5)))
            word = lut[iv * cells + iu]
            out[v, u, 0] = word & 0xFF
            out[v, u, 1] = (word >> 8) & 0xFF
            out[v, u, 2] = (word >> 16) & 0xFF


def _colour_index_py(mid: np.ndarray, inv_span: float, lut: np.ndarray, out: np.ndarray) -> None:
    n = lut.shape[0]
    k = np.float32(inv_span)
    for v in range(mid.shape[0]):
        for u in range(mid.shape[1]):
            m = np.float32(mid[v, u])
            if not (math.isfinite(m) and m > 0):
                out[v, u, 0] = out[v, u, 1] = out[v, u, 2] = 0
                continue
            level = (np.float32(0.5) + np.float32(math.log(m)) * k) * np.float32(n)
            i = int(min(max(level, np.float32(0.0)), np.float32(n - 1)))
            word = lut[i]
            out[v, u, 0] = word & 0xFF
            out[v, u, 1] = (word >> 8) & 0xFF
            out[v, u, 2] = (word >> 16) & 0xFF


class _Compiled:
    def __init__(self) -> None:
        self.scene_flow: Callable = jit(_scene_flow_py)
        self.max_radius: Callable = jit(_max_radius_py)
        self.flow_wheel: Callable = jit(_flow_wheel_py)
        self.colour_index: Callable = jit(_colour_index_py)


def _build() -> _Compiled:
    """Compile (or load) the one signature of each kernel the builders below use, so that a numba
    failure shows here (numpy path) and not on the node's first window."""
    k = _Compiled()
    f32 = np.zeros((2, 1, 1), np.float32)
    m32 = np.ones((1, 1), np.float32)
    k.scene_flow(f32, m32, np.eye(3), np.zeros((0, 0), np.float32), 1, np.empty((1, 1, 6), np.float32))
    k.max_radius(f32)
    lut = np.zeros(4, np.uint32)
    k.flow_wheel(f32, 1.0, lut, 2, np.empty((1, 1, 3), np.uint8))
    k.colour_index(m32, 0.5, lut, np.empty((1, 1, 3), np.uint8))
    return k


#: The compiled kernels (built on first use; `KERNELS.compile_s`).
KERNELS: LazyKernels[_Compiled] = LazyKernels("the output kernels", _build)


def available() -> bool:
    """True where the numba kernels are used ("auto": numba imports, `EMOTIVE_NO_NUMBA` unset)."""
    return KERNELS.select("auto") is not None


def _need() -> _Compiled:
    k = KERNELS.select("auto")
    if k is None:
        raise RuntimeError("output kernels: numba is unavailable or disabled (check available() first)")
    return k


def _out(out: np.ndarray | None, shape: tuple[int, ...], dtype: type) -> np.ndarray:
    """`out` checked against `shape` / `dtype` (C-contiguous), or a new array."""
    if out is None:
        return np.empty(shape, dtype)
    if out.shape != shape or out.dtype != dtype or not out.flags.c_contiguous or not out.flags.writeable:
        raise ValueError(f"output kernels: out must be writable C-contiguous {np.dtype(dtype)} {shape}")
    return out


def scene_flow_block_shape(size: tuple[int, int], stride: int) -> tuple[int, int, int]:
    """`scene_flow_block`'s shape for a sensor `size` (H, W) and `stride`: [ceil(H / s), ceil(W / s), 6]."""
    return -(-size[0] // stride), -(-size[1] // stride), 6


def scene_flow_block(
    flow: np.ndarray,
    mid: np.ndarray,
    K: np.ndarray,
    depth: np.ndarray | None,
    stride: int = 1,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """float32 `[ceil(H / stride), ceil(W / stride), 6]`: point `Z0 K^-1 u~` and displacement
    `Z0 K^-1((M - 1) u~ + M [O, 0])` at pixels (stride i, stride j), computed only there.

    flow `[2, H, W]` px, mid `[H, W]`, K `[3, 3]`, depth `[H, W]` m (NaN = unknown) or None (`Z0 = 1`);
    `out`: the float32 C-contiguous block to write into (returned), e.g. a message payload.
    """
    H, W = mid.shape
    out = _out(out, scene_flow_block_shape((H, W), stride), np.float32)
    d = np.zeros((0, 0), np.float32) if depth is None else np.ascontiguousarray(depth, np.float32)
    kinv = np.ascontiguousarray(np.linalg.inv(np.asarray(K, np.float64)))
    f, m = np.ascontiguousarray(flow, np.float32), np.ascontiguousarray(mid, np.float32)
    _need().scene_flow(f, m, kinv, d, int(stride), out)
    return out


def flow_wheel_bgr(
    flow: np.ndarray, max_flow: float | None, lut: np.ndarray, cells: int, out: np.ndarray | None = None
) -> np.ndarray:
    """uint8 `[H, W, 3]` BGR: `msg_adapters.images.flow_to_bgr` in one pass (`lut`: its `_wheel_lut`),
    into `out` where given."""
    f = np.ascontiguousarray(flow, np.float32)
    k = _need()
    radius = float(max_flow) if max_flow is not None else k.max_radius(f) + 1e-5
    out = _out(out, (f.shape[1], f.shape[2], 3), np.uint8)
    k.flow_wheel(f, radius, lut, cells, out)
    return out


def colour_index_bgr(
    mid: np.ndarray, log_range: float, lut: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """uint8 `[H, W, 3]` BGR: `msg_adapters.images.motion_in_depth_to_bgr` in one pass, into `out`
    where given."""
    m = np.ascontiguousarray(mid, np.float32)
    out = _out(out, (m.shape[0], m.shape[1], 3), np.uint8)
    _need().colour_index(m, 1.0 / (2.0 * log_range), lut, out)
    return out
