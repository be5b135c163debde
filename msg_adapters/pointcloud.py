"""Scene flow PointCloud2: numpy structured array <-> sensor_msgs/PointCloud2 (rclpy or rosbags).

Layout: fields x, y, z, vx, vy, vz as FLOAT32 (datatype 7) at offsets 0..20, point_step 24,
plus an optional `rgb` at offset 24 (point_step 28) carried as a FLOAT32 field holding the
packed `0x00RRGGBB` bits (the PCL / RViz convention; in numpy it is `<u4`). A 1-D array
gives a dense cloud (height 1), a 2-D `[H, W]` array an organised one. `is_dense` is false
when any coordinate or velocity is NaN / infinite. No sensor_msgs_py is needed.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np

from emotive_core.errors import EmotiveError
from msg_adapters.images import Backend, _bigendian, _data_bytes, _payload, header, make_msg

__all__ = [
    "POINTFIELD_DTYPES",
    "SCENE_FLOW_DTYPE",
    "SCENE_FLOW_RGB_DTYPE",
    "PointCloudFormatError",
    "make_scene_flow_points",
    "pointcloud2_to_array",
    "scene_flow_msg",
]

SCENE_FLOW_DTYPE = np.dtype([(n, "<f4") for n in ("x", "y", "z", "vx", "vy", "vz")])
SCENE_FLOW_RGB_DTYPE = np.dtype([*[(n, "<f4") for n in ("x", "y", "z", "vx", "vy", "vz")], ("rgb", "<u4")])
#: sensor_msgs/PointField datatype -> numpy base type
POINTFIELD_DTYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_FLOAT32 = 7


class PointCloudFormatError(EmotiveError):
    """A point array or PointCloud2 message that is malformed (fields, sizes, steps)."""


def make_scene_flow_points(
    xyz: np.ndarray, velocity: np.ndarray, rgb: np.ndarray | None = None
) -> np.ndarray:
    """Structured points `[...]` from `xyz [..., 3]` and `velocity [..., 3]` (same units per second
    or per window, as the caller defines), optional `rgb [..., 3]` uint8 -> packed `<u4`."""
    xyz = np.asarray(xyz)
    velocity = np.asarray(velocity)
    if xyz.shape[-1:] != (3,) or velocity.shape != xyz.shape:
        raise PointCloudFormatError(
            f"scene flow: xyz {xyz.shape} and velocity {velocity.shape} must both be [..., 3]"
        )
    if rgb is None:  # one float32 [..., 6] block viewed as the structured points: two block copies
        flat = np.empty((*xyz.shape[:-1], 6), np.float32)
        flat[..., :3] = xyz
        flat[..., 3:] = velocity
        return flat.view(SCENE_FLOW_DTYPE)[..., 0]
    dtype = SCENE_FLOW_RGB_DTYPE
    out = np.empty(xyz.shape[:-1], dtype=dtype)
    for i, n in enumerate(("x", "y", "z")):
        out[n] = xyz[..., i]
        out["v" + n] = velocity[..., i]
    if rgb is not None:
        rgb = np.asarray(rgb)
        if rgb.shape != xyz.shape or rgb.dtype != np.uint8:
            raise PointCloudFormatError(
                f"scene flow: rgb must be uint8 {xyz.shape}, got {rgb.dtype} {rgb.shape}"
            )
        c = rgb.astype(np.uint32)
        out["rgb"] = (c[..., 0] << 16) | (c[..., 1] << 8) | c[..., 2]
    return out


def scene_flow_msg(points: np.ndarray, stamp_ns: int, frame_id: str, backend: Backend = "rclpy") -> Any:
    """PointCloud2 from a structured array `[N]` (dense) or `[H, W]` (organised) with float32
    fields x, y, z, vx, vy, vz (and optionally `rgb` `<u4`), in that order."""
    points = np.asarray(points)
    names = points.dtype.names
    want = SCENE_FLOW_DTYPE.names
    if (
        names is None
        or names[:6] != want
        or len(names) not in (6, 7)
        or (len(names) == 7 and names[6] != "rgb")
    ):
        raise PointCloudFormatError(f"scene flow points: expected fields {want} (+ rgb), got {names}")
    for n in want:
        base = points.dtype[n]
        if base.kind != "f" or base.itemsize != 4:
            raise PointCloudFormatError(f"scene flow points: field {n} must be float32, got {base}")
    if len(names) == 7 and (points.dtype["rgb"].kind not in "uf" or points.dtype["rgb"].itemsize != 4):
        raise PointCloudFormatError(f"scene flow points: rgb must be 4 bytes, got {points.dtype['rgb']}")
    if points.ndim == 1:
        height, width = 1, points.shape[0]
    elif points.ndim == 2:
        height, width = points.shape
        if height == 0 or width == 0:
            raise PointCloudFormatError(f"scene flow points: organised cloud of zero size {points.shape}")
    else:
        raise PointCloudFormatError(f"scene flow points: expected [N] or [H, W], got shape {points.shape}")
    big = _bigendian(points[want[0]]) if points.size else False
    order: Literal[">", "<"] = ">" if big else "<"
    formats: list[np.dtype[Any]] = [np.dtype("f4").newbyteorder(order)] * 6
    if len(names) == 7:
        formats.append(np.dtype("u4").newbyteorder(order))
    packed_dtype = np.dtype(
        {
            "names": list(names),
            "formats": formats,
            "offsets": [4 * i for i in range(len(names))],
            "itemsize": 4 * len(names),
        }
    )
    if points.dtype == packed_dtype and points.flags.c_contiguous:
        packed = points  # already the wire layout (make_scene_flow_points'): no per-field copies
    else:
        packed = np.empty(points.shape, dtype=packed_dtype)
        for n in names:
            src = points[n]
            if n == "rgb" and src.dtype.kind == "f":  # float-packed colour: keep the bits
                src = src.view(src.dtype.str[0] + "u4")
            packed[n] = src
    floats = packed.reshape(-1).view(np.dtype("f4").newbyteorder(order)).reshape(-1, len(names))[:, :6]
    # a float64 sum of float32 values cannot overflow: it is finite exactly when every value is
    finite = math.isfinite(floats.sum(dtype=np.float64)) if packed.size else True
    fields_ = [
        make_msg(backend, "PointField", name=n, offset=4 * i, datatype=_FLOAT32, count=1)
        for i, n in enumerate(names)
    ]
    point_step = packed_dtype.itemsize
    return make_msg(
        backend,
        "PointCloud2",
        header=header(stamp_ns, frame_id, backend),
        height=height,
        width=width,
        fields=fields_,
        is_bigendian=big,
        point_step=point_step,
        row_step=point_step * width,
        data=_payload(packed, backend),
        is_dense=finite,
    )


def pointcloud2_to_array(msg: Any) -> np.ndarray:
    """PointCloud2 -> structured array `[W]` (height 1) or `[H, W]`, native byte order (a copy).

    Any fields / offsets / datatypes are read; a field named `rgb` comes back as `<u4` bits.
    """
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    order: Literal[">", "<"] = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        dt = int(f.datatype)
        if dt not in POINTFIELD_DTYPES:
            raise PointCloudFormatError(f"PointCloud2 field {f.name!r}: unknown datatype {dt} (1..8)")
        base = np.dtype(POINTFIELD_DTYPES[dt] if f.name != "rgb" else "u4").newbyteorder(order)
        count = int(f.count)
        fmt = base if count == 1 else np.dtype((base, (count,)))
        if int(f.offset) + fmt.itemsize > point_step:
            raise PointCloudFormatError(
                f"PointCloud2 field {f.name!r}: offset {f.offset} + {fmt.itemsize} bytes exceeds "
                f"point_step {point_step}"
            )
        names.append(str(f.name))
        formats.append(fmt)
        offsets.append(int(f.offset))
    if len(set(names)) != len(names):
        raise PointCloudFormatError(f"PointCloud2: duplicate field names {names}")
    if row_step < point_step * width:
        raise PointCloudFormatError(
            f"PointCloud2: row_step {row_step} < point_step {point_step} x width {width}"
        )
    data = _data_bytes(msg.data)
    if data.size != row_step * height:
        raise PointCloudFormatError(
            f"PointCloud2: data has {data.size} bytes, expected row_step {row_step} x height {height}"
            f" = {row_step * height}"
        )
    if point_step == 0 and width:
        raise PointCloudFormatError("PointCloud2: point_step is 0")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})
    rows = (
        np.ascontiguousarray(data.reshape(height, row_step)[:, : point_step * width]) if height else data[:0]
    )
    arr = rows.reshape(-1).view(dtype).reshape(height, width) if height else np.empty((0, width), dtype)
    native = np.dtype([(n, formats[i].newbyteorder("=")) for i, n in enumerate(names)])
    out = np.empty(arr.shape, dtype=native)
    for n in names:
        out[n] = arr[n]
    return out[0] if height == 1 else out
