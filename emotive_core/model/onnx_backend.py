"""The network under ONNX Runtime on the CPU: `EmotiveNet.refine` exported once per input shape.

`OnnxRefiner(net)(batch, iters, fmap_prev)` returns what `EmotiveNet.refine(batch, iters,
all_outputs=False, fmap_prev=fmap_prev)` returns for the last refinement (its `EmotiveOutput` and the
current window's feature map), computed by an `onnxruntime.InferenceSession` of the streaming graph:
the previous window's feature map is an input, so the feature encoder runs once per window. A cold
window (no `fmap_prev`) gets its previous feature map from torch first (one encoder pass, then the
same graph). bench/runtimes.py measured it against torch eager at the real-time profile's network
(docs/benchmarks.md "Inference runtimes": 0.65x on this 2-core AVX2 host); outputs agree with torch
to float32 rounding (1e-5 px).

Export: torch's TorchScript ONNX exporter (the dynamo exporter fails on the data-dependent input
checks inside the graph, which the tracer records as constants), with `aten::sort` (the stable
density sort of the knots) emitted as ONNX TopK, whose ties keep the lower index first (the stable
order). One session per (input shape, iterations), built on first use and kept. The export (~5-7 s
at 96 x 128) is cached on disk, keyed by the weights, the config, the shapes, the iteration count and
the torch / opset versions (`ONNX_CACHE_ENV`, default `~/.cache/emotive_ros/onnx`; written atomically;
not writable: memory only), so a restarted node builds its session in well under a second. ONNX
Runtime's own graph optimisation of it (~0.2 s at the real-time profile's shape) is cached beside it
too, keyed also by the runtime's version and the CPU, and loaded with optimisation off (~0.03 s).
Needs the `onnxruntime` package (`BackendUnavailableError` names it where it is missing).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import io
import logging
import os
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from emotive_core.errors import EmotiveError
from emotive_core.io_utils import atomic_write
from emotive_core.model.emotive import EmotiveNet, EmotiveOutput

__all__ = [
    "BACKENDS",
    "GRAPH_OUTPUTS",
    "ONNX_CACHE_ENV",
    "OPSET",
    "BackendUnavailableError",
    "OnnxRefiner",
    "RefineGraph",
    "export_onnx",
    "onnxruntime_available",
    "quiet",
]

#: Inference backends of the predictors: torch eager, or the network in ONNX Runtime (CPU only).
BACKENDS = ("torch", "onnxruntime")
OPSET = 17
#: Environment variable naming the folder of exported graphs ("" = no disk cache).
ONNX_CACHE_ENV = "EMOTIVE_ONNX_CACHE"
_log = logging.getLogger(__name__)
#: The graph's outputs: these `EmotiveOutput` tensors of the last refinement (then `fmap` when streaming).
GRAPH_OUTPUTS = ("flow", "motion_in_depth", "control_points", "knots", "weights", "key_times")


class BackendUnavailableError(EmotiveError):
    """A backend that cannot run here: its package is missing, or the network would not export."""


def cache_dir() -> Path | None:
    """The folder of exported graphs: `$EMOTIVE_ONNX_CACHE` ("" = none), else `~/.cache/emotive_ros/onnx`."""
    env = os.environ.get(ONNX_CACHE_ENV)
    if env is not None:
        return Path(env).expanduser() if env else None
    return Path.home() / ".cache" / "emotive_ros" / "onnx"


def onnxruntime_available() -> bool:
    """True where the `onnxruntime` package imports (without importing it)."""
    return importlib.util.find_spec("onnxruntime") is not None


class RefineGraph(nn.Module):
    """`EmotiveNet.refine(batch, iters, all_outputs=False)` with positional tensor inputs (`names`: the
    batch keys, `fmap_prev` first when streaming) and the last refinement's `GRAPH_OUTPUTS` (+ `fmap`)."""

    def __init__(self, net: EmotiveNet, iters: int, names: tuple[str, ...], stream: bool) -> None:
        super().__init__()
        self.net, self.iters, self.names, self.stream = net, iters, names, stream

    def forward(self, *inputs: Tensor) -> tuple[Tensor, ...]:
        batch = dict(zip(self.names, inputs, strict=True))
        fmap_prev = batch.pop("fmap_prev", None)
        if self.stream:  # refine checks voxel_prev's shape only: the current voxel stands in for it
            batch["voxel_prev"] = batch["voxel_curr"]
        outs, state = self.net.refine(batch, self.iters, all_outputs=False, fmap_prev=fmap_prev)
        out = tuple(getattr(outs[-1], k) for k in GRAPH_OUTPUTS)
        return (*out, state.fmap) if self.stream else out


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """Silence the exporter's prints, logs and warnings (file descriptors 1 and 2 included)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with open(os.devnull, "w") as null, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        os.dup2(null.fileno(), 1)
        os.dup2(null.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)


_SORT_REGISTERED = False


def _register_stable_sort() -> None:
    """`aten::sort` (both overloads, `stable=` included) -> ONNX TopK for the TorchScript exporter."""
    global _SORT_REGISTERED
    if _SORT_REGISTERED:
        return
    from torch.onnx._internal.torchscript_exporter import symbolic_helper as sh

    def sort(g: Any, self: Any, *args: Any) -> Any:  # the exporter's callback
        dim, descending = args[-2:]  # sort.stable: (stable, dim, descending); sort: (dim, descending)
        down = bool(sh._parse_arg(descending, "b"))
        return sh._sort_helper(g, self, sh._parse_arg(dim, "i"), descending=down)

    torch.onnx.register_custom_op_symbolic("aten::sort", sort, OPSET)
    _SORT_REGISTERED = True


def export_onnx(graph: RefineGraph, example: dict[str, Tensor]) -> bytes:
    """`graph` as ONNX bytes (inputs named as `example`'s keys, outputs `GRAPH_OUTPUTS` (+ `fmap`)), traced
    on `example` (fixed shapes). BackendUnavailableError when the exporter fails."""
    _register_stable_sort()
    names = list(GRAPH_OUTPUTS) + (["fmap"] if graph.stream else [])
    buf = io.BytesIO()
    try:
        with quiet(), torch.inference_mode():
            torch.onnx.export(
                graph,
                tuple(example.values()),
                buf,  # type: ignore[arg-type]  # the TorchScript exporter writes to file objects too
                dynamo=False,
                opset_version=OPSET,
                input_names=list(example),
                output_names=names,
            )
    except Exception as exc:  # the exporter raises many types
        why = f"{type(exc).__name__}: {exc}"
        raise BackendUnavailableError(f"ONNX export of the network failed: {why}") from exc
    return buf.getvalue()


class OnnxRefiner:
    """The last refinement of `net.refine` (and the current feature map) by ONNX Runtime, `threads` intra-op
    threads; one session per (input shape, iterations)."""

    def __init__(self, net: EmotiveNet, threads: int = 1) -> None:
        if not onnxruntime_available():
            raise BackendUnavailableError(
                "backend 'onnxruntime' needs the onnxruntime package (pip install onnxruntime)"
            )
        self.net = net.eval()
        self.threads = max(0, int(threads))  # 0: ONNX Runtime's default
        self._sessions: dict[tuple, Any] = {}
        self.built: list[tuple] = []  # the session keys in the order they were built (what a log may say)

    def __call__(
        self, batch: dict[str, Tensor], iters: int, fmap_prev: Tensor | None
    ) -> tuple[EmotiveOutput, Tensor]:
        """batch: `EmotiveNet`'s (float32, CPU, batch 1 or more); `voxel_prev` is encoded by torch where
        `fmap_prev` is None. -> (the last refinement's EmotiveOutput, fmap `[B, D_s, H8, W8]`)."""
        if fmap_prev is None:
            vp = batch["voxel_prev"]
            h, w = vp.shape[-2:]
            with torch.inference_mode():
                fmap_prev = self.net.encoders.fnet(F.pad(vp, (0, (-w) % 8, 0, (-h) % 8)))
        feed = {"fmap_prev": fmap_prev, **{k: v for k, v in batch.items() if k != "voxel_prev"}}
        key = (int(iters), *((k, tuple(v.shape)) for k, v in feed.items()))
        session = self._sessions.get(key)
        if session is None:
            session = self._session(int(iters), feed)
            self._sessions[key] = session
            self.built.append(key)
        arrays = session.run(None, {k: np.ascontiguousarray(v.numpy(), np.float32) for k, v in feed.items()})
        out = {k: torch.from_numpy(a) for k, a in zip((*GRAPH_OUTPUTS, "fmap"), arrays, strict=True)}
        fmap = out.pop("fmap")
        return EmotiveOutput(**out, degree=self.net.degree), fmap

    def _graph_key(self, iters: int, feed: dict[str, Tensor]) -> str:
        """SHA-256 (hex) of what the exported graph depends on: weights, config, shapes, iterations, the
        torch and opset versions, and the source of emotive_core (the code the tracer ran)."""
        h = hashlib.sha256()
        for name, t in self.net.state_dict().items():
            h.update(name.encode())
            h.update(t.detach().cpu().contiguous().numpy().tobytes())
        h.update(repr(self.net.cfg).encode())
        h.update(repr([(k, tuple(v.shape)) for k, v in feed.items()]).encode())
        h.update(f"{iters} {OPSET} {torch.__version__}".encode())
        for src in sorted(Path(__file__).resolve().parents[1].rglob("*.py")):
            h.update(src.read_bytes())
        return h.hexdigest()

    def _exported(self, iters: int, feed: dict[str, Tensor]) -> tuple[bytes, Path | None]:
        """The graph's ONNX bytes (from the disk cache, else exported and cached where it can be) and
        its cache path (None without a cache)."""
        folder = cache_dir()
        path = folder / f"{self._graph_key(iters, feed)}.onnx" if folder is not None else None
        if path is not None and path.is_file():
            return path.read_bytes(), path
        model = export_onnx(RefineGraph(self.net, iters, tuple(feed), stream=True), feed)
        if path is not None:
            try:
                with atomic_write(path) as tmp:
                    tmp.write_bytes(model)
            except OSError as err:  # a read-only home: keep it in memory only
                _log.warning("ONNX graph cache %s not writable (%s): exported at each start", folder, err)
        return model, path

    def _options(self, optimise: bool) -> Any:
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = self.threads
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.log_severity_level = 3  # errors only
        if not optimise:
            so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
        return so

    def _session(self, iters: int, feed: dict[str, Tensor]) -> Any:
        """A session of the graph. ONNX Runtime's own graph optimisation (~0.2 s at the real-time
        profile's shape) is done once: its result is cached beside the graph, keyed also by the
        runtime's version and this CPU (its layout rewrites are hardware-specific), and loaded with
        optimisation off (~0.03 s; the same outputs bit for bit and the same speed, measured)."""
        import onnxruntime as ort

        model, path = self._exported(iters, feed)
        providers = ["CPUExecutionProvider"]
        if path is None:
            return ort.InferenceSession(model, self._options(True), providers=providers)
        optimised = path.with_name(f"{path.stem}-{_runtime_key()}.opt.onnx")
        if optimised.is_file():
            with contextlib.suppress(Exception):  # a damaged file: optimise again below
                return ort.InferenceSession(str(optimised), self._options(False), providers=providers)
        so = self._options(True)
        tmp = optimised.with_name(f".{optimised.name}.{os.getpid()}.tmp")
        so.optimized_model_filepath = str(tmp)
        session = ort.InferenceSession(model, so, providers=providers)
        try:
            os.replace(tmp, optimised)
        except OSError:  # a read-only cache: optimised at each start
            with contextlib.suppress(OSError):
                tmp.unlink()
        return session


@functools.cache
def _runtime_key() -> str:
    """16 hex digits naming the ONNX Runtime version and this CPU (model name and feature flags)."""
    import platform

    import onnxruntime as ort

    cpu = platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("model name", "flags")):
                cpu += line
            if line.startswith("flags"):
                break
    return hashlib.sha256(f"{ort.__version__} {cpu}".encode()).hexdigest()[:16]
