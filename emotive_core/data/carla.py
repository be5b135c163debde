"""The on-disk CarlaEvent3D layout (docs/carlaevent3d_layout.md): writer and loader.

ROOT/splits.yaml              train / val / test sequence names (+ generator settings)
ROOT/<seq>/events.h5          all events of the sequence, DSEC events.h5 format
ROOT/<seq>/timestamps.txt     one row per sample: window start, end (us)
ROOT/<seq>/calib.yaml         K, height, width (+ DSEC-style camRect0 entry)
ROOT/<seq>/condition.txt      the condition label
ROOT/<seq>/metadata.yaml      condition, window, taus, scene summary
ROOT/<seq>/gt/NNNNNN.npz      per-sample labels (flow, flow_at, mid, depth, instance)
"""

from __future__ import annotations

import io
import os
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import yaml

from emotive_core.data.h5events import EventsH5, write_events_h5
from emotive_core.data.sample import DatasetError, Sample, WindowLabels
from emotive_core.data.synthetic import SampleLabels, SyntheticSequence
from emotive_core.io_utils import atomic_write

SPLITS = ("train", "val", "test")
LAYOUT_VERSION = 1
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed member dates: same seed -> same file bytes


def _write_npz(path: Path, arrays: Mapping[str, np.ndarray | np.generic]) -> None:
    """Compressed .npz (readable by np.load) with fixed member dates, written atomically."""
    with atomic_write(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, arr in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, buf.getvalue())


def _write_text(path: Path, text: str) -> None:
    with atomic_write(path) as tmp:
        tmp.write_text(text)


def _dump_yaml(path: Path, data: object) -> None:
    _write_text(path, yaml.safe_dump(data, sort_keys=False))


def labels_to_arrays(lab: SampleLabels) -> dict[str, np.ndarray | np.generic]:
    """The arrays of one gt/NNNNNN.npz file."""
    taus = sorted(lab.flow_at)
    h, w = lab.flow_valid.shape
    return {
        "t_start_us": np.int64(lab.t_start_us),
        "flow": lab.flow.astype(np.float32),
        "flow_valid": lab.flow_valid.astype(bool),
        "taus": np.asarray(taus, dtype=np.float64),
        "flow_at": np.stack([lab.flow_at[t][0] for t in taus]).astype(np.float32)
        if taus
        else np.zeros((0, 2, h, w), np.float32),
        "flow_at_valid": np.stack([lab.flow_at[t][1] for t in taus]).astype(bool)
        if taus
        else np.zeros((0, h, w), bool),
        "mid": lab.mid.astype(np.float32),
        "mid_valid": lab.mid_valid.astype(bool),
        "depth": lab.depth.astype(np.float32),
        "instance": lab.instance.astype(np.int32),
    }


def write_sequence(root: str | os.PathLike[str], seq: SyntheticSequence) -> Path:
    """Write one sequence folder ROOT/<seq.name> atomically (built under a temporary name)."""
    final = Path(root) / seq.name
    h, w = seq.sensor_size
    k = seq.K
    with atomic_write(final) as tmp:
        (tmp / "gt").mkdir(parents=True)
        write_events_h5(tmp / "events.h5", seq.events, t_offset_us=0)
        rows = "".join(f"{lab.t_start_us}, {lab.t_start_us + seq.window_us}\n" for lab in seq.labels)
        (tmp / "timestamps.txt").write_text("# t_start_us, t_end_us\n" + rows)
        (tmp / "condition.txt").write_text(seq.condition + "\n")
        calib = {
            "height": h,
            "width": w,
            "K": [[float(v) for v in row] for row in k],
            "intrinsics": {
                "camRect0": {
                    "camera_model": "pinhole",
                    "camera_matrix": [float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])],
                    "resolution": [w, h],
                }
            },
        }
        (tmp / "calib.yaml").write_text(yaml.safe_dump(calib, sort_keys=False))
        meta = {
            "layout_version": LAYOUT_VERSION,
            "name": seq.name,
            "condition": seq.condition,
            "height": h,
            "width": w,
            "window_us": seq.window_us,
            "duration_us": seq.duration_us,
            "num_samples": len(seq.labels),
            "num_events": int(seq.events.size),
            "taus": sorted(float(t) for t in (seq.labels[0].flow_at if seq.labels else {})),
            **{k2: v for k2, v in seq.metadata.items()},
        }
        (tmp / "metadata.yaml").write_text(yaml.safe_dump(_plain(meta), sort_keys=False))
        for i, lab in enumerate(seq.labels):
            _write_npz(tmp / "gt" / f"{i:06d}.npz", labels_to_arrays(lab))
    return final


def _plain(obj: object) -> object:
    """YAML-safe copy (numpy scalars -> Python)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def split_sequences(
    names: Iterable[str], ratios: tuple[float, float, float] = (0.6, 0.2, 0.2)
) -> dict[str, list[str]]:
    """Train / val / test by sequence, in the given order: the first 60 %, the next 20 %, the
    last 20 % (paper: 45 / 15 / 15 of 75 sequences). With >= 3 sequences no split is empty."""
    names = list(names)
    n = len(names)
    if abs(sum(ratios) - 1.0) > 1e-6 or min(ratios) < 0:
        raise DatasetError(f"split ratios must be >= 0 and sum to 1, got {ratios}")
    n_val = round(ratios[1] * n)
    n_test = round(ratios[2] * n)
    if n >= 3:
        n_val, n_test = max(n_val, 1 if ratios[1] > 0 else 0), max(n_test, 1 if ratios[2] > 0 else 0)
    n_train = max(n - n_val - n_test, 0)
    return {
        "train": names[:n_train],
        "val": names[n_train : n_train + n_val],
        "test": names[n_train + n_val :],
    }


def write_splits(
    root: str | os.PathLike[str], splits: Mapping[str, list[str]], info: Mapping[str, object]
) -> Path:
    """ROOT/splits.yaml (atomically): {layout_version, generator info, train, val, test}."""
    path = Path(root) / "splits.yaml"
    data = {"layout_version": LAYOUT_VERSION, "generator": _plain(dict(info))}
    data.update({s: list(splits.get(s, [])) for s in SPLITS})
    _dump_yaml(path, data)
    return path


def _load_yaml(path: Path) -> dict:
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise DatasetError(f"{path}: not valid YAML ({err})") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a mapping at the top level")
    return data


def read_timestamps(path: Path) -> np.ndarray:
    """int64 [N, 2] (start, end) us from a timestamps.txt / forward_timestamps.txt."""
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    try:
        ts = np.loadtxt(path, delimiter=",", dtype=np.int64, comments="#", ndmin=2)
    except ValueError as err:
        raise DatasetError(f"{path}: expected rows 'start_us, end_us' ({err})") from None
    if ts.size == 0:
        return np.zeros((0, 2), np.int64)
    if ts.shape[1] != 2 or np.any(ts[:, 1] <= ts[:, 0]):
        raise DatasetError(f"{path}: expected rows 'start_us, end_us' with end > start, got shape {ts.shape}")
    return ts


def read_labels(path: Path, shape: tuple[int, int]) -> WindowLabels:
    """The labels of one gt/NNNNNN.npz, checked against the sensor shape (H, W)."""
    if not path.is_file():
        raise DatasetError(f"{path}: label file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise DatasetError(f"{path}: corrupt label file ({err})") from None
    need = ("flow", "flow_valid", "taus", "flow_at", "flow_at_valid", "mid", "mid_valid", "depth", "instance")
    missing = [k for k in need if k not in arrays]
    if missing:
        raise DatasetError(f"{path}: missing arrays {missing}")
    h, w = shape
    if arrays["flow"].shape != (2, h, w):
        raise DatasetError(f"{path}: flow has shape {arrays['flow'].shape}, expected (2, {h}, {w})")
    flow_at = {
        float(t): (arrays["flow_at"][i], arrays["flow_at_valid"][i]) for i, t in enumerate(arrays["taus"])
    }
    return {
        "flow": arrays["flow"],
        "flow_valid": arrays["flow_valid"],
        "flow_at": flow_at,
        "mid": arrays["mid"],
        "mid_valid": arrays["mid_valid"],
        "depth": arrays["depth"],
        "instance": arrays["instance"],
    }


class _Sequence:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        if not folder.is_dir():
            raise DatasetError(f"{folder}: sequence folder not found")
        calib = _load_yaml(folder / "calib.yaml")
        try:
            self.sensor_size = (int(calib["height"]), int(calib["width"]))
            self.K = np.asarray(calib["K"], dtype=np.float64)
        except (KeyError, TypeError, ValueError) as err:
            raise DatasetError(f"{folder / 'calib.yaml'}: expected height, width and K ({err})") from None
        if self.K.shape != (3, 3):
            raise DatasetError(f"{folder / 'calib.yaml'}: K must be 3 x 3, got {self.K.shape}")
        cond = folder / "condition.txt"
        if not cond.is_file():
            raise DatasetError(f"{cond}: file not found")
        self.condition = cond.read_text().strip()
        self.timestamps = read_timestamps(folder / "timestamps.txt")
        windows = np.unique(self.timestamps[:, 1] - self.timestamps[:, 0])
        if windows.size > 1:
            raise DatasetError(
                f"{folder / 'timestamps.txt'}: windows of different lengths {windows.tolist()}"
            )
        self.window_us = int(windows[0]) if windows.size else 0
        if not (folder / "events.h5").is_file():
            raise DatasetError(f"{folder / 'events.h5'}: events file not found")
        self._events: EventsH5 | None = None
        self._pid = -1

    def events(self) -> EventsH5:
        if self._events is None or self._pid != os.getpid():  # h5py handles do not survive fork
            self._events = EventsH5(self.folder / "events.h5")
            self._pid = os.getpid()
        return self._events


class CarlaEvent3D:
    """Samples of one split of a CarlaEvent3D-layout dataset (torch Dataset protocol).

    root: dataset folder with splits.yaml. split: train / val / test. sequences: optional
    subset of that split's sequence names. load_events: False skips the event windows
    (empty arrays), for label statistics. Each item is a `Sample` (events of
    [t0 - dt, t0) and [t0, t0 + dt), labels of [t0, t0 + dt)).
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: str = "train",
        *,
        sequences: Iterable[str] | None = None,
        load_events: bool = True,
    ) -> None:
        self.root = Path(root)
        if split not in SPLITS:
            raise DatasetError(f"CarlaEvent3D: split must be one of {SPLITS}, got {split!r}")
        splits = _load_yaml(self.root / "splits.yaml")
        names = splits.get(split)
        if not isinstance(names, list):
            raise DatasetError(f"{self.root / 'splits.yaml'}: no list of sequences under {split!r}")
        if sequences is not None:
            wanted = list(sequences)
            unknown = sorted(set(wanted) - set(names))
            if unknown:
                raise DatasetError(f"CarlaEvent3D: sequences {unknown} are not in split {split!r}")
            names = wanted
        self.split = split
        self.load_events = load_events
        self.sequences = {name: _Sequence(self.root / str(name)) for name in names}
        self.index: list[tuple[str, int]] = []
        for name, seq in self.sequences.items():
            n = seq.timestamps.shape[0]
            for i in range(n):
                self.index.append((name, i))

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> Sample:
        if not -len(self.index) <= i < len(self.index):
            raise IndexError(f"CarlaEvent3D[{i}]: {len(self.index)} samples in split {self.split!r}")
        name, k = self.index[i]
        seq = self.sequences[name]
        t0, _ = (int(v) for v in seq.timestamps[k])
        dt = seq.window_us
        labels = read_labels(seq.folder / "gt" / f"{k:06d}.npz", seq.sensor_size)
        if self.load_events:
            ev = seq.events()
            prev, curr = ev.slice(t0 - dt, t0), ev.slice(t0, t0 + dt)
        else:
            from emotive_core.events import EVENT_DTYPE

            prev = curr = np.empty(0, dtype=EVENT_DTYPE)
        return Sample(
            events_prev=prev,
            events_curr=curr,
            sensor_size=seq.sensor_size,
            t_start_us=t0,
            window_us=dt,
            K=seq.K.copy(),
            condition=seq.condition,
            sequence=name,
            index=k,
            **labels,
        ).check()
