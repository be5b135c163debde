"""The pipeline's non-event inputs: CameraInfo -> intrinsics, depth Image -> metres (rclpy or rosbags).

One rule each, used by the live node and `emotive-bag process` alike (through
`Pipeline.set_camera_info` / `Pipeline.set_depth_image`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from emotive_core.errors import EmotiveError
from msg_adapters import images

__all__ = ["DEPTH_ENCODINGS", "DepthImageError", "camera_info_intrinsics", "depth_image_to_metres"]

#: Depth Image encodings read, and the factor from their unit to metres.
DEPTH_ENCODINGS = {"32FC1": 1.0, "16UC1": 1e-3}


class DepthImageError(EmotiveError):
    """A depth image of an encoding other than DEPTH_ENCODINGS, or of another size than the events."""


def camera_info_intrinsics(msg: Any) -> np.ndarray | None:
    """float64 [3, 3] K (px) of a CameraInfo (`images.camera_info_to_numpy`); None when it carries no
    intrinsics (fx or fy <= 0, as uncalibrated drivers publish)."""
    K, _size, _distortion = images.camera_info_to_numpy(msg)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        return None
    return K


def depth_image_to_metres(msg: Any) -> np.ndarray:
    """float32 [H, W] metres from a 32FC1 (m) or 16UC1 (mm) Image; 0 and NaN mean unknown (NaN)."""
    scale = DEPTH_ENCODINGS.get(msg.encoding)
    if scale is None:
        raise DepthImageError(f"depth Image.encoding {msg.encoding!r}: expected 32FC1 (m) or 16UC1 (mm)")
    depth = images.image_to_numpy(msg).astype(np.float32)
    if scale != 1.0:
        depth *= np.float32(scale)
    depth[~(depth > 0)] = np.nan
    return depth
