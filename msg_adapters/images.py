"""Output images and camera info: numpy -> sensor_msgs (rclpy or rosbags) and back.

- Flow `[2, H, W]` float (u, v in pixels over the window) <-> `32FC2` (step = 8 W, row-major).
- Motion in depth `[H, W]` float (Z1 / Z0) <-> `32FC1`.
- Visualisations `bgr8`: flow colour wheel (`emotive_core.colour_wheel`), motion in depth with a diverging
  colour map on `log(M)` centred on `M = 1`.
- `CameraInfo` from `K [3, 3]` and `(height, width)`.
`is_bigendian` follows the array's byte order; decoders honour it. Stamps are int ns in,
builtin_interfaces/Time out. `backend="rclpy"` builds `sensor_msgs.msg` classes,
`backend="rosbags"` the classes of `msg_adapters.typestore.get_typestore()`.
"""

from __future__ import annotations

import array
import functools
import sys
from typing import Any, Literal

import numpy as np

from emotive_core.errors import EmotiveError

__all__ = [
    "Backend",
    "ImageFormatError",
    "camera_info_msg",
    "camera_info_to_numpy",
    "flow_bgr8_msg",
    "flow_msg",
    "flow_to_bgr",
    "header",
    "image_msg",
    "image_to_flow",
    "image_to_motion_in_depth",
    "image_to_numpy",
    "make_msg",
    "motion_in_depth_bgr8_msg",
    "motion_in_depth_msg",
    "motion_in_depth_to_bgr",
    "time_msg",
]

Backend = Literal["rclpy", "rosbags"]

#: encoding -> (numpy base dtype, channels)
ENCODINGS: dict[str, tuple[str, int]] = {
    "32FC1": ("f4", 1),
    "32FC2": ("f4", 2),
    "32FC3": ("f4", 3),
    "bgr8": ("u1", 3),
    "rgb8": ("u1", 3),
    "mono8": ("u1", 1),
    "mono16": ("u2", 1),
    "16UC1": ("u2", 1),
}


class ImageFormatError(EmotiveError):
    """An image array or Image message that is malformed (shape, size, encoding, step)."""


def encoding_layout(encoding: str, what: str = "image") -> tuple[str, int]:
    """`(numpy base dtype, channels)` of an Image encoding: one of `ENCODINGS`, or `32FC<C>` for any
    C >= 1 (multi-channel float images such as `~/trajectory`)."""
    if encoding in ENCODINGS:
        return ENCODINGS[encoding]
    if encoding.startswith("32FC") and encoding[4:].isdigit() and int(encoding[4:]) >= 1:
        return "f4", int(encoding[4:])
    raise ImageFormatError(
        f"{what} encoding {encoding!r} is not supported (supported: {', '.join(ENCODINGS)}, 32FC<C>)"
    )


_ROSBAGS_NAMES = {
    "Time": "builtin_interfaces/msg/Time",
    "Header": "std_msgs/msg/Header",
    "Image": "sensor_msgs/msg/Image",
    "CameraInfo": "sensor_msgs/msg/CameraInfo",
    "RegionOfInterest": "sensor_msgs/msg/RegionOfInterest",
    "PointCloud2": "sensor_msgs/msg/PointCloud2",
    "PointField": "sensor_msgs/msg/PointField",
}


def _msg_class(backend: Backend, name: str) -> Any:
    if backend == "rosbags":
        from msg_adapters.typestore import get_typestore

        return get_typestore().types[_ROSBAGS_NAMES[name]]
    if backend == "rclpy":
        if name == "Time":
            from builtin_interfaces.msg import Time

            return Time
        if name == "Header":
            from std_msgs.msg import Header

            return Header
        import sensor_msgs.msg as sm

        return getattr(sm, name)
    raise EmotiveError(f"backend must be 'rclpy' or 'rosbags', got {backend!r}")


def make_msg(backend: Backend, typename: str, /, **values: Any) -> Any:
    """Build message `typename` (Time, Header, Image, CameraInfo, RegionOfInterest, PointCloud2,
    PointField) of `backend` with `values` (rosbags classes need every field)."""
    cls = _msg_class(backend, typename)
    if backend == "rclpy" and isinstance(values.get("data"), array.array):
        # rclpy's constructor copies `data` into a new array('B'); its setter takes the array as is
        data = values.pop("data")
        msg = cls(**values)
        msg.data = data
        return msg
    return cls(**values)


def wire_array(shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    """A zeroed array `shape` of `dtype` whose memory is an rclpy uint8[]
    payload (array('B')): an rclpy message built from the whole of it takes that memory as its
    data without a copy (`_payload`). Builders write their outputs straight into one."""
    dtype = np.dtype(dtype)
    count = int(np.prod(shape))
    return np.frombuffer(array.array("B", b"\0") * (count * dtype.itemsize), dtype, count).reshape(shape)


def _wire_backing(data: np.ndarray) -> array.array[int] | None:
    """The array('B') that C-contiguous `data` exactly covers (`wire_array`), else None."""
    base: Any = data
    while isinstance(base, np.ndarray):
        base = base.base
    owner = base.obj if isinstance(base, memoryview) else base
    if (
        isinstance(owner, array.array)
        and owner.typecode == "B"
        and len(owner) == data.nbytes
        and data.flags.c_contiguous
        and (data.nbytes == 0 or data.ctypes.data == owner.buffer_info()[0])
    ):
        return owner
    return None


def _payload(data: np.ndarray, backend: Backend) -> Any:
    """uint8[] payload of `data` in row-major order: numpy for rosbags, array('B') for rclpy (its
    setter takes it as is). For rclpy one pass writes `data` into the array's memory: a channel-last
    view of channel-first planes (flow) channel by channel, 0.24 against 1.5 ms at 640x480x2
    float32 for a contiguous copy and then the bytes (numpy's copy of such a view is element-wise);
    an array made by `wire_array` is its own payload."""
    if backend == "rosbags":
        return np.ascontiguousarray(data).reshape(-1).view(np.uint8).copy()
    backing = _wire_backing(data)
    if backing is not None:  # written in place (`wire_array`): no copy
        return backing
    out = array.array("B", b"\0") * data.nbytes  # a memset, not a copy
    if data.dtype.names is not None or data.ndim != 3 or data.flags.c_contiguous:
        # byte copy: numpy copies a structured array field by field, ~30x slower than memcpy
        np.frombuffer(out, np.uint8)[:] = np.ascontiguousarray(data).reshape(-1).view(np.uint8)
    else:
        view = np.frombuffer(out, data.dtype).reshape(data.shape)
        for c in range(data.shape[2]):
            view[..., c] = data[..., c]
    return out


def time_msg(stamp_ns: int, backend: Backend = "rclpy") -> Any:
    """builtin_interfaces/Time from int nanoseconds (>= 0)."""
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise ImageFormatError(f"stamp: {stamp_ns} ns is negative")
    return make_msg(backend, "Time", sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


def header(stamp_ns: int, frame_id: str, backend: Backend = "rclpy") -> Any:
    """std_msgs/Header with `stamp` from int ns and `frame_id`."""
    return make_msg(backend, "Header", stamp=time_msg(stamp_ns, backend), frame_id=str(frame_id))


def _bigendian(arr: np.ndarray) -> bool:
    order = arr.dtype.byteorder
    return order == ">" or (order == "=" and sys.byteorder == "big")


def image_msg(
    array: np.ndarray, encoding: str, stamp_ns: int, frame_id: str, backend: Backend = "rclpy"
) -> Any:
    """sensor_msgs/Image from `[H, W]` or `[H, W, C]` (C matching `encoding`), row-major."""
    base, channels = encoding_layout(encoding)
    arr = np.asarray(array)
    if arr.ndim == 2 and channels == 1:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[2] != channels:
        raise ImageFormatError(f"image {encoding}: expected shape [H, W, {channels}], got {np.shape(array)}")
    height, width = arr.shape[:2]
    if height == 0 or width == 0:
        raise ImageFormatError(f"image {encoding}: zero-sized image (height={height}, width={width})")
    if arr.dtype.kind != np.dtype(base).kind or arr.dtype.itemsize != np.dtype(base).itemsize:
        raise ImageFormatError(f"image {encoding}: expected dtype {np.dtype(base)}, got {arr.dtype}")
    big = _bigendian(arr)
    return make_msg(
        backend,
        "Image",
        header=header(stamp_ns, frame_id, backend),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=int(big),
        step=width * channels * arr.dtype.itemsize,
        data=_payload(arr, backend),
    )


def flow_msg(flow: np.ndarray, stamp_ns: int, frame_id: str, backend: Backend = "rclpy") -> Any:
    """Optical flow `[2, H, W]` (u, v pixels) -> `32FC2` Image."""
    flow = np.asarray(flow)
    if flow.ndim != 3 or flow.shape[0] != 2:
        raise ImageFormatError(f"flow: expected shape [2, H, W], got {flow.shape}")
    if flow.dtype.kind != "f":
        raise ImageFormatError(f"flow: expected float values, got dtype {flow.dtype}")
    f32 = flow.astype(np.dtype("f4").newbyteorder(">" if _bigendian(flow) else "<"), copy=False)
    return image_msg(np.moveaxis(f32, 0, -1), "32FC2", stamp_ns, frame_id, backend)


def motion_in_depth_msg(mid: np.ndarray, stamp_ns: int, frame_id: str, backend: Backend = "rclpy") -> Any:
    """Motion in depth `[H, W]` (Z1 / Z0) -> `32FC1` Image."""
    mid = np.asarray(mid)
    if mid.ndim != 2:
        raise ImageFormatError(f"motion in depth: expected shape [H, W], got {mid.shape}")
    if mid.dtype.kind != "f":
        raise ImageFormatError(f"motion in depth: expected float values, got dtype {mid.dtype}")
    f32 = mid.astype(np.dtype("f4").newbyteorder(">" if _bigendian(mid) else "<"), copy=False)
    return image_msg(f32, "32FC1", stamp_ns, frame_id, backend)


#: cells per axis of the colour-wheel look-up table over the unit disc (odd: zero flow is a cell centre)
_WHEEL_CELLS = 513


@functools.cache
def _wheel_lut() -> np.ndarray:
    """`_words` of the package's colour wheel (`emotive_core.colour_wheel`, BGR) at the cell centres
    of `[-1, 1]^2`, index `v * n + u`."""
    from emotive_core.colour_wheel import uv_to_rgb

    g = np.linspace(-1.0, 1.0, _WHEEL_CELLS)
    u, v = np.meshgrid(g, g)
    return _words(np.ascontiguousarray(uv_to_rgb(u, v)[..., ::-1]))  # beyond the disc: the rim colour


def flow_to_bgr(
    flow: np.ndarray, max_flow: float | None = None, out: np.ndarray | None = None
) -> np.ndarray:
    """Colour-wheel visualisation (`emotive_core.colour_wheel`) of flow `[2, H, W]` -> uint8 `[H, W, 3]` BGR.

    `max_flow` (pixels) fixes the saturation radius; None normalises by the largest flow.
    Non-finite flow is shown black. A look-up table (`_wheel_lut`, 513 x 513 cells over the unit
    disc) replaces the wheel's per-pixel float64 maths: within a few levels of it, ~10x faster.
    `out`: uint8 `[H, W, 3]` C-contiguous to write into (returned), e.g. a `wire_array`.
    """
    flow = np.asarray(flow)
    if flow.ndim != 3 or flow.shape[0] != 2 or 0 in flow.shape:
        raise ImageFormatError(f"flow: expected a non-empty [2, H, W] array, got {flow.shape}")
    if max_flow is not None and not max_flow > 0:
        raise ImageFormatError(f"flow visualisation: max_flow must be > 0, got {max_flow}")
    from emotive_core import output_kernels

    if output_kernels.available():  # one pass (this function's numpy below is its reference)
        return output_kernels.flow_wheel_bgr(flow, max_flow, _wheel_lut(), _WHEEL_CELLS, out)
    u = flow[0].astype(np.float32)
    v = flow[1].astype(np.float32)
    bad = ~(np.isfinite(u) & np.isfinite(v))
    if bad.any():
        u[bad] = 0.0
        v[bad] = 0.0
    rad = np.hypot(u, v)
    radius = float(max_flow) if max_flow is not None else float(rad.max()) + 1e-5  # flow_vis's epsilon
    half = (_WHEEL_CELLS - 1) / 2.0
    scale = np.float32(half) / np.maximum(rad, np.float32(radius))  # saturate beyond the radius
    iu = np.rint(u * scale + np.float32(half)).astype(np.intp)
    iv = np.rint(v * scale + np.float32(half)).astype(np.intp)
    return _into(_lookup(_wheel_lut(), iv * _WHEEL_CELLS + iu, bad), out)


def motion_in_depth_to_bgr(
    mid: np.ndarray,
    log_range: float = float(np.log(2.0)),
    cmap: str = "RdBu_r",
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Diverging colour map of `log(M)` centred on M = 1 -> uint8 `[H, W, 3]` BGR.

    `log(M)` in `[-log_range, +log_range]` maps onto the colour map (M = 1 is its centre,
    white for RdBu_r; approaching (M < 1) blue, receding (M > 1) red); non-positive or
    non-finite M is black. `out`: as `flow_to_bgr`'s.
    """
    mid = np.asarray(mid)
    if mid.ndim != 2 or 0 in mid.shape:
        raise ImageFormatError(f"motion in depth: expected a non-empty [H, W] array, got {mid.shape}")
    if not log_range > 0:
        raise ImageFormatError(f"motion in depth visualisation: log_range must be > 0, got {log_range}")
    from emotive_core import output_kernels

    if output_kernels.available():  # one pass (the numpy below is its reference)
        return output_kernels.colour_index_bgr(mid, log_range, _cmap_lut(cmap), out)
    mid = mid.astype(np.float32, copy=False)
    bad = ~(np.isfinite(mid) & (mid > 0))
    logm = np.log(np.where(bad, np.float32(1.0), mid))
    lut = _cmap_lut(cmap)
    # matplotlib's own quantisation of a float in [0, 1] to its N colours: floor(level * N), N -> N - 1
    idx = np.clip((0.5 + logm * np.float32(1.0 / (2.0 * log_range))) * len(lut), 0, len(lut) - 1)
    return _into(_lookup(lut, idx.astype(np.intp), bad), out)


def _bgr8_payload(hw: tuple[int, ...], backend: Backend) -> np.ndarray | None:
    """uint8 `[H, W, 3]` for a colour image to be written into: its rclpy payload (`wire_array`),
    None for rosbags (the builder allocates)."""
    return wire_array((*hw, 3), np.uint8) if backend == "rclpy" else None


def _into(image: np.ndarray, out: np.ndarray | None) -> np.ndarray:
    """`image` copied into `out` (returned), or `image` itself where `out` is None."""
    if out is None:
        return image
    out[...] = image
    return out


def _words(colours: np.ndarray) -> np.ndarray:
    """uint32 `[N]`: uint8 BGR colours `[..., 3]` as 4-byte words (B, G, R, 0 in memory order)."""
    flat = colours.reshape(-1, 3)
    words = np.zeros((len(flat), 4), np.uint8)
    words[:, :3] = flat
    return words.view(np.uint32)[:, 0].copy()


def _lookup(words: np.ndarray, index: np.ndarray, black: np.ndarray) -> np.ndarray:
    """uint8 `[*index.shape, 3]`: the colours `words[index]` (see `_words`), black where `black`.

    Gathers 4-byte words instead of 3-byte rows: one `np.take` of uint32, then one copy.
    """
    out = np.take(words, index)
    out[black] = 0
    return np.ascontiguousarray(out[..., None].view(np.uint8)[..., :3])


@functools.cache
def _cmap_lut(cmap: str) -> np.ndarray:
    """`_words` of the N colours (BGR) of matplotlib colour map `cmap`."""
    from matplotlib import colormaps

    cm = colormaps[cmap]
    rgba = cm(np.arange(cm.N), bytes=True)
    return _words(rgba[:, 2::-1])


def flow_bgr8_msg(
    flow: np.ndarray, stamp_ns: int, frame_id: str, backend: Backend = "rclpy", max_flow: float | None = None
) -> Any:
    """`bgr8` Image of the flow colour wheel."""
    out = _bgr8_payload(np.shape(flow)[1:], backend) if np.ndim(flow) == 3 else None
    return image_msg(flow_to_bgr(flow, max_flow, out), "bgr8", stamp_ns, frame_id, backend)


def motion_in_depth_bgr8_msg(
    mid: np.ndarray,
    stamp_ns: int,
    frame_id: str,
    backend: Backend = "rclpy",
    log_range: float = float(np.log(2.0)),
) -> Any:
    """`bgr8` Image of motion in depth (diverging colour map centred on 1)."""
    out = _bgr8_payload(np.shape(mid), backend) if np.ndim(mid) == 2 else None
    return image_msg(motion_in_depth_to_bgr(mid, log_range, out=out), "bgr8", stamp_ns, frame_id, backend)


def _data_bytes(data: object) -> np.ndarray:
    if isinstance(data, np.ndarray):
        return data.reshape(-1).view(np.uint8)
    if isinstance(data, list):
        return np.asarray(data, dtype=np.uint8)
    # a message's uint8[] field: bytes / array('B') / memoryview (the stubs take no `object`)
    return np.frombuffer(data, dtype=np.uint8)  # type: ignore[call-overload]


def image_to_numpy(msg: Any) -> np.ndarray:
    """Image -> `[H, W]` (1 channel) or `[H, W, C]` in native byte order (a copy)."""
    encoding = str(msg.encoding)
    base, channels = encoding_layout(encoding, "Image")
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height == 0 or width == 0:
        raise ImageFormatError(f"Image: zero-sized image (height={height}, width={width})")
    dt = np.dtype(base).newbyteorder(">" if msg.is_bigendian else "<")
    row = width * channels * dt.itemsize
    if step < row:
        raise ImageFormatError(
            f"Image {encoding}: step {step} < width {width} x {channels} x {dt.itemsize} bytes"
        )
    data = _data_bytes(msg.data)
    if data.size != step * height:
        raise ImageFormatError(
            f"Image {encoding}: data has {data.size} bytes, expected step {step} x height {height}"
            f" = {step * height}"
        )
    rows = data.reshape(height, step)[:, :row]
    arr = np.ascontiguousarray(rows).view(dt).reshape(height, width, channels).astype(dt.newbyteorder("="))
    return arr[:, :, 0] if channels == 1 else arr


def image_to_flow(msg: Any) -> np.ndarray:
    """`32FC2` Image -> float32 flow `[2, H, W]`."""
    if msg.encoding != "32FC2":
        raise ImageFormatError(f"flow Image: expected encoding 32FC2, got {msg.encoding!r}")
    return np.ascontiguousarray(np.moveaxis(image_to_numpy(msg), -1, 0))


def image_to_motion_in_depth(msg: Any) -> np.ndarray:
    """`32FC1` Image -> float32 `[H, W]`."""
    if msg.encoding != "32FC1":
        raise ImageFormatError(f"motion-in-depth Image: expected encoding 32FC1, got {msg.encoding!r}")
    return image_to_numpy(msg)


def camera_info_msg(
    K: np.ndarray,
    sensor_size: tuple[int, int],
    stamp_ns: int,
    frame_id: str,
    backend: Backend = "rclpy",
    distortion: np.ndarray | None = None,
    distortion_model: str = "plumb_bob",
) -> Any:
    """CameraInfo from intrinsics `K [3, 3]` (pixels) and `(height, width)`; R = I, P = [K | 0]."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise ImageFormatError(f"CameraInfo: K must be a finite [3, 3] matrix, got shape {K.shape}")
    height, width = (int(v) for v in sensor_size)
    if height <= 0 or width <= 0:
        raise ImageFormatError(f"CameraInfo: sensor size (height, width) = {sensor_size} must be positive")
    d = np.zeros(5) if distortion is None else np.asarray(distortion, dtype=np.float64).reshape(-1)
    P = np.zeros((3, 4))
    P[:, :3] = K
    roi = make_msg(backend, "RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    as_seq = (
        (lambda a: a.reshape(-1).copy())
        if backend == "rosbags"
        else (lambda a: [float(v) for v in a.reshape(-1)])
    )
    return make_msg(
        backend,
        "CameraInfo",
        header=header(stamp_ns, frame_id, backend),
        height=height,
        width=width,
        distortion_model=distortion_model,
        d=as_seq(d),
        k=as_seq(K),
        r=as_seq(np.eye(3)),
        p=as_seq(P),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


def camera_info_to_numpy(msg: Any) -> tuple[np.ndarray, tuple[int, int], np.ndarray]:
    """CameraInfo -> (K [3, 3] float64, (height, width), distortion [D])."""
    K = np.asarray(msg.k, dtype=np.float64).reshape(3, 3)
    return K, (int(msg.height), int(msg.width)), np.asarray(msg.d, dtype=np.float64)
