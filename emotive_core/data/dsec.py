"""DSEC loader (uzh-rpg/DSEC): event windows, forward optical flow, disparity -> depth and
motion in depth, calibration; yields `Sample`.

Expected layout (the RPEFlow / E-RAFT arrangement: every modality of a sequence in one folder):

    ROOT/train/<sequence>/
        events/left/events.h5          (or events_left/events.h5)
        events/left/rectify_map.h5     (or events_left/rectify_map.h5)
        flow/forward/NNNNNN.png        (or flow_forward/)     16-bit RGB PNG
        flow/forward_timestamps.txt    (or flow_forward_timestamps.txt)  "from_us, to_us" rows
        disparity/event/NNNNNN.png     optional, uint16 PNG, disparity = value / 256 (0 = invalid)
        disparity/timestamps.txt       one time (us) per disparity PNG, same order
        calibration/cam_to_cam.yaml    (or cam_to_cam.yaml)

Splits follow RPEFlow (Wan et al., ICCV 2023), which the paper adopts (section 4.3):
validation = zurich_city_01_a, zurich_city_02_a, zurich_city_05_b, zurich_city_09_a,
zurich_city_11_a; training = the other 13 DSEC optical-flow training sequences; "full" = all 18.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path
from typing import TypedDict

import h5py
import hdf5plugin  # noqa: F401  (Blosc filter for rectify_map.h5 / events.h5)
import numpy as np
import yaml

from emotive_core.data.carla import read_timestamps
from emotive_core.data.h5events import EventsH5
from emotive_core.data.png16 import read_png16
from emotive_core.data.sample import DatasetError, Sample

DSEC_SENSOR_SIZE = (480, 640)
RPEFLOW_VAL = (
    "zurich_city_01_a",
    "zurich_city_02_a",
    "zurich_city_05_b",
    "zurich_city_09_a",
    "zurich_city_11_a",
)
RPEFLOW_TRAIN = (
    "thun_00_a",
    "zurich_city_02_c",
    "zurich_city_02_d",
    "zurich_city_02_e",
    "zurich_city_03_a",
    "zurich_city_05_a",
    "zurich_city_06_a",
    "zurich_city_07_a",
    "zurich_city_08_a",
    "zurich_city_10_a",
    "zurich_city_10_b",
    "zurich_city_11_b",
    "zurich_city_11_c",
)
DSEC_SPLITS: dict[str, tuple[str, ...]] = {
    "train": RPEFLOW_TRAIN,
    "val": RPEFLOW_VAL,
    "full": tuple(sorted(RPEFLOW_TRAIN + RPEFLOW_VAL)),
}
RECTIFY_MODES = ("subpixel", "round", "none")


def _first_existing(folder: Path, candidates: Iterable[str], what: str) -> Path:
    tried = [folder / c for c in candidates]
    for p in tried:
        if p.exists():
            return p
    raise DatasetError(f"{folder}: {what} not found (looked for {', '.join(str(p) for p in tried)})")


def decode_flow_png(raw: np.ndarray, path: Path | str = "flow PNG") -> tuple[np.ndarray, np.ndarray]:
    """DSEC 16-bit flow [H, W, 3] (R, G, B as stored) -> (flow float32 [2, H, W] px, valid bool [H, W]).

    u = (I0 - 2^15) / 128, v = (I1 - 2^15) / 128, valid = I2 > 0; invalid pixels get flow 0.
    """
    if raw.dtype != np.uint16 or raw.ndim != 3 or raw.shape[2] != 3:
        raise DatasetError(f"{path}: expected a 16-bit 3-channel flow PNG, got {raw.dtype} {raw.shape}")
    valid = raw[..., 2] > 0
    flow = (raw[..., :2].astype(np.float32) - np.float32(2**15)) / np.float32(128.0)
    flow[~valid] = 0.0
    return np.ascontiguousarray(np.moveaxis(flow, -1, 0)), valid


def read_disparity(path: Path) -> np.ndarray:
    """float32 [H, W] disparity (px) of a DSEC uint16 disparity PNG (value / 256; 0 = invalid)."""
    raw = read_png16(path)
    if raw.ndim != 2:
        raise DatasetError(f"{path}: expected a 16-bit grey disparity PNG, got shape {raw.shape}")
    return raw.astype(np.float32) / np.float32(256.0)


class CamToCam(TypedDict):
    """`read_cam_to_cam`: K float64 [3, 3] (camRect0), stereo baseline (m), rectified (H, W)."""

    K: np.ndarray
    baseline_m: float
    sensor_size: tuple[int, int]


def read_cam_to_cam(path: Path) -> CamToCam:
    """K (float64 [3, 3], camRect0), baseline (m, from disparity_to_depth.cams_03 = Q: 1 / |Q[3, 2]|)
    and the rectified resolution (H, W) from a DSEC cam_to_cam.yaml."""
    if not path.is_file():
        raise DatasetError(f"{path}: calibration file not found")
    try:
        data = yaml.safe_load(path.read_text())
        cam = data["intrinsics"]["camRect0"]
        fx, fy, cx, cy = (float(v) for v in cam["camera_matrix"])
        res = cam.get("resolution", [DSEC_SENSOR_SIZE[1], DSEC_SENSOR_SIZE[0]])
        q = np.asarray(data["disparity_to_depth"]["cams_03"], dtype=np.float64)
    except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as err:
        raise DatasetError(
            f"{path}: expected intrinsics.camRect0.camera_matrix [fx, fy, cx, cy] and "
            f"disparity_to_depth.cams_03 (4 x 4 Q) ({type(err).__name__}: {err})"
        ) from None
    if q.shape != (4, 4) or q[3, 2] == 0:
        raise DatasetError(f"{path}: disparity_to_depth.cams_03 must be a 4 x 4 Q with Q[3][2] != 0")
    k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return {"K": k, "baseline_m": 1.0 / abs(float(q[3, 2])), "sensor_size": (int(res[1]), int(res[0]))}


def read_rectify_map(path: Path, sensor_size: tuple[int, int]) -> np.ndarray:
    """float32 [H, W, 2]: rectified (x, y) of each raw pixel, sampled as map[y, x]."""
    if not path.is_file():
        raise DatasetError(f"{path}: rectify map not found")
    try:
        with h5py.File(path, "r") as f:
            rmap = np.asarray(f["rectify_map"], dtype=np.float32)
    except (OSError, KeyError) as err:
        raise DatasetError(f"{path}: expected an HDF5 file with dataset 'rectify_map' ({err})") from None
    if rmap.shape != (*sensor_size, 2):
        raise DatasetError(
            f"{path}: rectify_map has shape {rmap.shape}, expected ({sensor_size[0]}, {sensor_size[1]}, 2)"
        )
    return rmap


def mid_from_disparity(
    disp0: np.ndarray,
    disp1: np.ndarray,
    flow: np.ndarray,
    flow_valid: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Motion in depth M = Z1(x + flow) / Z0(x) = d0(x) / d1(x + flow) from two disparity maps.

    d1 is sampled bilinearly at x + flow where all four neighbours are valid (> 0), so no value
    mixes the two sides of a depth edge. Returns (mid float32 [H, W] (1 where invalid), valid).
    """
    h, w = disp0.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    xt, yt = xs + flow[0], ys + flow[1]
    x0, y0 = np.floor(xt).astype(np.int64), np.floor(yt).astype(np.int64)
    inside = flow_valid & (x0 >= 0) & (y0 >= 0) & (x0 + 1 < w) & (y0 + 1 < h)
    x0c, y0c = np.clip(x0, 0, w - 2), np.clip(y0, 0, h - 2)
    fx, fy = xt - x0c, yt - y0c
    n = [disp1[y0c + dy, x0c + dx] for dy in (0, 1) for dx in (0, 1)]
    all_valid = (n[0] > 0) & (n[1] > 0) & (n[2] > 0) & (n[3] > 0)
    d1 = (n[0] * (1 - fx) + n[1] * fx) * (1 - fy) + (n[2] * (1 - fx) + n[3] * fx) * fy
    valid = inside & all_valid & (disp0 > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mid = np.where(valid, disp0 / d1, 1.0).astype(np.float32)
    valid &= np.isfinite(mid) & (mid > 0)
    return np.where(valid, mid, np.float32(1.0)), valid


def _png_files(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise DatasetError(f"{folder}: folder not found")
    return sorted(p for p in folder.iterdir() if p.suffix == ".png" and re.fullmatch(r"\d+", p.stem))


class _DsecSequence:
    def __init__(self, folder: Path, rectify: str) -> None:
        self.folder = folder
        self.name = folder.name
        self.calib = read_cam_to_cam(
            _first_existing(folder, ("calibration/cam_to_cam.yaml", "cam_to_cam.yaml"), "cam_to_cam.yaml")
        )
        self.sensor_size: tuple[int, int] = self.calib["sensor_size"]
        self.events_path = _first_existing(
            folder, ("events/left/events.h5", "events_left/events.h5"), "events.h5"
        )
        self.rectify = rectify
        self.rmap_path = (
            _first_existing(
                folder, ("events/left/rectify_map.h5", "events_left/rectify_map.h5"), "rectify_map.h5"
            )
            if rectify != "none"
            else None
        )
        ts_path = _first_existing(
            folder, ("flow/forward_timestamps.txt", "flow_forward_timestamps.txt"), "forward_timestamps.txt"
        )
        self.flow_ts = read_timestamps(ts_path)
        flow_dir = _first_existing(folder, ("flow/forward", "flow_forward"), "forward flow folder")
        self.flow_files = _png_files(flow_dir)
        if len(self.flow_files) != self.flow_ts.shape[0]:
            raise DatasetError(
                f"{ts_path}: {self.flow_ts.shape[0]} timestamp rows but {len(self.flow_files)} flow PNGs "
                f"in {flow_dir}"
            )
        self.disp: dict[int, Path] = {}
        disp_dir = folder / "disparity" / "event"
        disp_ts = folder / "disparity" / "timestamps.txt"
        if disp_dir.is_dir() or disp_ts.is_file():
            if not disp_ts.is_file():
                raise DatasetError(f"{disp_ts}: file not found (disparity PNGs exist in {disp_dir})")
            try:
                times = np.loadtxt(disp_ts, dtype=np.int64, comments="#", ndmin=1)
            except ValueError as err:
                raise DatasetError(f"{disp_ts}: expected one integer time (us) per line ({err})") from None
            files = _png_files(disp_dir)
            if len(files) != times.size:
                raise DatasetError(
                    f"{disp_ts}: {times.size} times but {len(files)} disparity PNGs in {disp_dir}"
                )
            self.disp = {int(t): f for t, f in zip(times, files, strict=True)}
        self._events: EventsH5 | None = None
        self._pid = -1
        self._rmap: np.ndarray | None = None

    def events(self) -> EventsH5:
        if self._events is None or self._pid != os.getpid():
            self._events = EventsH5(self.events_path)
            self._pid = os.getpid()
        return self._events

    def rectify_map(self) -> np.ndarray:
        if self._rmap is None:
            assert self.rmap_path is not None
            self._rmap = read_rectify_map(self.rmap_path, self.sensor_size)
        return self._rmap


class DSEC:
    """DSEC optical-flow samples of one split (torch Dataset protocol), as `Sample`s.

    root: folder holding `train/<sequence>/...` (or the sequences themselves). split: train /
    val / full (RPEFlow split, see module doc); sequences: explicit names instead. Sequences of
    the split that are not on disk are skipped; none present raises DatasetError.
    rectify: "subpixel" (events keep raw x, y; rectified float coordinates in xy_prev/xy_curr;
    events that rectify off the sensor are dropped), "round" (x, y = rounded rectified
    coordinates) or "none" (raw coordinates).
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: str = "train",
        *,
        sequences: Iterable[str] | None = None,
        rectify: str = "subpixel",
    ) -> None:
        self.root = Path(root)
        if rectify not in RECTIFY_MODES:
            raise DatasetError(f"DSEC: rectify must be one of {RECTIFY_MODES}, got {rectify!r}")
        if sequences is None and split not in DSEC_SPLITS:
            raise DatasetError(f"DSEC: split must be one of {tuple(DSEC_SPLITS)}, got {split!r}")
        base = self.root / "train" if (self.root / "train").is_dir() else self.root
        if not base.is_dir():
            raise DatasetError(f"{base}: DSEC root folder not found")
        names = list(sequences) if sequences is not None else list(DSEC_SPLITS[split])
        present = [n for n in names if (base / n).is_dir()]
        if sequences is not None and len(present) != len(names):
            raise DatasetError(f"{base}: sequences not found: {sorted(set(names) - set(present))}")
        if not present:
            raise DatasetError(f"{base}: none of the {split!r} sequences is present ({', '.join(names)})")
        self.split = split
        self.rectify = rectify
        self.sequences = [_DsecSequence(base / n, rectify) for n in present]
        self.index = [(s, i) for s, seq in enumerate(self.sequences) for i in range(seq.flow_ts.shape[0])]

    def __len__(self) -> int:
        return len(self.index)

    def _window(self, seq: _DsecSequence, t0: int, t1: int) -> tuple[np.ndarray, np.ndarray | None]:
        ev = seq.events().slice(t0, t1)
        h, w = seq.sensor_size
        if ev.size and (int(ev["x"].max()) >= w or int(ev["y"].max()) >= h):
            raise DatasetError(f"{seq.events_path}: events outside the {w} x {h} sensor")
        if self.rectify == "none":
            return ev, None
        xy = seq.rectify_map()[ev["y"], ev["x"]]
        if self.rectify == "subpixel":
            keep = (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)  # as RPEFlow
            return ev[keep], np.ascontiguousarray(xy[keep], dtype=np.float32)
        r = np.rint(xy)
        keep = (r[:, 0] >= 0) & (r[:, 0] < w) & (r[:, 1] >= 0) & (r[:, 1] < h)
        out = ev[keep].copy()
        out["x"], out["y"] = r[keep, 0].astype(np.uint16), r[keep, 1].astype(np.uint16)
        return out, None

    def __getitem__(self, i: int) -> Sample:
        if not -len(self.index) <= i < len(self.index):
            raise IndexError(f"DSEC[{i}]: {len(self.index)} samples")
        s, k = self.index[i]
        seq = self.sequences[s]
        t0, t1 = (int(v) for v in seq.flow_ts[k])
        dt = t1 - t0
        flow_path = seq.flow_files[k]
        flow, valid = decode_flow_png(read_png16(flow_path), flow_path)
        if flow.shape[1:] != seq.sensor_size:
            raise DatasetError(f"{flow_path}: flow is {flow.shape[1:]}, calibration says {seq.sensor_size}")
        prev, xy_prev = self._window(seq, t0 - dt, t0)
        curr, xy_curr = self._window(seq, t0, t1)
        depth = mid = mid_valid = None
        k_mat = seq.calib["K"]
        focal_baseline = float(k_mat[0, 0]) * float(seq.calib["baseline_m"])
        if t0 in seq.disp:
            d0 = read_disparity(seq.disp[t0])
            with np.errstate(divide="ignore"):
                depth = np.where(d0 > 0, focal_baseline / d0, 0.0).astype(np.float32)  # Z = fx * b / d
            if t1 in seq.disp:
                d1 = read_disparity(seq.disp[t1])
                mid, mid_valid = mid_from_disparity(d0, d1, flow, valid)
        return Sample(
            events_prev=prev,
            events_curr=curr,
            sensor_size=seq.sensor_size,
            t_start_us=t0,
            window_us=dt,
            flow=flow,
            flow_valid=valid,
            mid=mid,
            mid_valid=mid_valid,
            depth=depth,
            K=k_mat.copy(),
            condition="",
            sequence=seq.name,
            index=k,
            xy_prev=xy_prev,
            xy_curr=xy_curr,
        ).check()
