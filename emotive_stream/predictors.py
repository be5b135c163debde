"""Predictors for the pipeline: the EMoTive model (`load_predictor`) and a trivial stand-in."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from emotive_core.predictor import EventWindow, WindowPredictor
from emotive_stream.pipeline import MotionLike, PipelineError, Predictor
from emotive_stream.settings import ModelArgs

__all__ = ["LoadedModel", "MeanDisplacementPredictor", "load_model", "load_predictor", "resolve_device"]


@dataclass(frozen=True)
class LoadedModel:
    """A predictor and where its weights came from."""

    predictor: Predictor
    source: str  # checkpoint path, or "random initialisation"
    random_init: bool
    device: str
    input_size: tuple[int, int] | None = None  # (H, W) the checkpoint was trained at, if recorded


def resolve_device(device: str) -> str:
    """ "auto" -> "cuda" when available else "cpu"; anything else is returned as given."""
    if device in ("", "auto"):
        import torch

        return "cuda" if torch.cuda.is_available() else "cpu"
    return device


def load_predictor(
    checkpoint: str = "",
    device: str = "auto",
    precision: str = "fp32",
    streaming: bool = True,
    backend: str = "torch",
) -> LoadedModel:
    """The EMoTive model: `checkpoint`, else the embedded default, else a random initialisation.

    precision: `fp32` or `bf16` (convolutions in bfloat16, several times faster on AMX / AVX512-BF16 CPUs).
    streaming: wrap it in `emotive_core.model.streaming.StreamingEmotive` (the previous window's voxel and
    features reused; the node and `emotive-bag process` both get it from here, so their outputs agree).
    backend: `torch`, or `onnxruntime` (the network in ONNX Runtime with as many intra-op threads as torch
    has now, `torch.get_num_threads()`; CPU, fp32 and streaming only: `emotive_core.model.onnx_backend`).
    """
    from emotive_core.model.onnx_backend import BACKENDS, OnnxRefiner

    if backend not in BACKENDS:
        raise PipelineError(f"backend={backend!r} is not one of {', '.join(BACKENDS)}")
    if backend == "onnxruntime":
        if not streaming or precision != "fp32":
            raise PipelineError("backend 'onnxruntime' runs the streaming predictor in fp32 only")
        if resolve_device(device) != "cpu":
            raise PipelineError(f"backend 'onnxruntime' runs on the CPU only (device {device!r})")
    loaded = _load_model(checkpoint, device, precision)
    if not streaming:
        return loaded
    from emotive_core.model.streaming import StreamingEmotive

    model = loaded.predictor
    refiner = None
    if backend == "onnxruntime":
        import torch

        refiner = OnnxRefiner(model.net, torch.get_num_threads())  # type: ignore[attr-defined]
    return dataclasses.replace(loaded, predictor=StreamingEmotive(model, refiner=refiner))  # type: ignore[arg-type]


def load_model(args: ModelArgs) -> LoadedModel:
    """The model as the settings say (`emotive_stream.settings.model_args`): torch's CPU threads set first
    (`num_threads` > 0; the onnxruntime backend takes the same count), then `load_predictor`."""
    if args.num_threads > 0:
        import torch

        torch.set_num_threads(args.num_threads)
    return load_predictor(args.checkpoint, args.device, args.precision, args.streaming, args.backend)


def _load_model(checkpoint: str, device: str, precision: str) -> LoadedModel:
    from emotive_core.model.emotive import PRECISIONS  # the core's list; checked before any loading

    if precision not in PRECISIONS:
        raise PipelineError(f"precision={precision!r} is not one of {', '.join(PRECISIONS)}")
    from pathlib import Path

    path = Path(checkpoint).expanduser() if checkpoint else None
    if path is not None and not path.is_file():
        raise PipelineError(f"checkpoint {str(path)!r} does not exist")
    from emotive_core.model import inference
    from emotive_core.model.inference import Emotive

    dev = resolve_device(device)
    from emotive_core.model.weights import training_input_size

    find_default = getattr(inference, "default_checkpoint", None)  # the embedded model, once shipped
    source = path if path is not None else (find_default() if find_default is not None else None)
    if source is not None:
        model = Emotive.from_checkpoint(source, dev, precision)
        size = training_input_size(model.meta.get("extra"))
        return LoadedModel(model, str(source), False, dev, size)
    from emotive_core.model.config import ModelConfig

    return LoadedModel(
        Emotive.from_config(ModelConfig(), dev, precision=precision), "random initialisation", True, dev
    )


class MeanDisplacementPredictor(WindowPredictor[MotionLike]):
    """A trivial stand-in model for tests and benchmarks: one global flow for the whole image.

    Flow = mean event position of the current window minus that of the previous one (px);
    motion in depth = 1. No learning involved; it only moves data through the pipeline.
    """

    def predict_window(
        self,
        window: EventWindow,
        sensor_size: tuple[int, int],
        iters: int | None = None,
        input_scale: float = 1.0,
    ) -> MotionLike:
        events_prev, events_curr = window.events_prev, window.events_curr
        H, W = sensor_size
        flow = np.zeros((2, H, W), np.float32)
        if len(events_prev) and len(events_curr):
            flow[0] = events_curr["x"].mean() - events_prev["x"].mean()
            flow[1] = events_curr["y"].mean() - events_prev["y"].mean()
        return _Motion(flow=flow, motion_in_depth=np.ones((H, W), np.float32))


@dataclass
class _Motion:
    flow: np.ndarray
    motion_in_depth: np.ndarray
