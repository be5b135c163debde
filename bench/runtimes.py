"""Benchmark (issue 14): the default network under torch eager, onnxruntime and OpenVINO on the CPU.

The network: `EmotiveNet.refine` of the embedded default checkpoint with a fixed iteration count, wrapped
in a module with tensor inputs (the batch of `prepare_inputs` + `collate`) and tensor outputs (flow,
motion in depth, control points, knots, weights, key times; the feature map too when streaming). Cases:
the real-time profile (config/emotive_node_realtime.yaml: its input_scale and iterations, H x W 120 x 160
from 480 x 640 events) cold and streaming (the previous window's feature map an input: one encoder pass, as
`StreamingEmotive`), and the full 480 x 640 with the model's iterations. Inputs: bench/node.py's
`synth_packets` (5 M ev/s), two consecutive 100 ms windows.

Runtimes, each with ONE thread, in one process:
- torch eager fp32 (the baseline; `torch.set_num_threads(1)`, `inference_mode`), and for reference the
  same graph through `torch.jit.trace` + `torch.jit.freeze` (no new package);
- onnxruntime, CPU EP (`intra_op_num_threads=1`), on the TorchScript exporter's ONNX (`dynamo=False`,
  opset 17). `torch.sort(stable=True)` (nurbs.density_knots_and_weights) has no symbolic there (its
  arguments are read as `out=`: "Sort, Out parameter is not supported"); this bench registers one that
  maps it to ONNX TopK, whose ties keep the lower index first (the stable order);
- onnxruntime on the dynamo exporter's ONNX (`dynamo=True`, needs onnxscript);
- OpenVINO CPU (`INFERENCE_NUM_THREADS=1`) on the same ONNX file (its TopK pinned stable, as ONNX's):
  fp32, fp32 with the LATENCY hint, and the bf16 inference precision hint (run only where OpenVINO
  reports BF16 among the CPU's capabilities);
- OpenVINO's `convert_model(torch module, example_input=...)` straight from torch.
An export or a conversion that fails gives a row with its error; a missing package a "not installed" row.

Timing: per case every runtime is built and warmed up (`--warmup` calls), then `--repeats` rounds run
each runtime once in turn (round robin: load drift on a shared machine hits all rows alike); median and
minimum ms. `x torch` = median / torch's median in the same case, `x min` the same for the minima (the
least load-dependent figure). Outputs: max |difference| against torch of the flow (px, at the network's
input size) and of the motion in depth M, over two batches of other events than the export's (one with
events everywhere, one with the right half of the sensor empty: ties in the density sort).

    PYTHONPATH=.:<dir with onnxruntime, openvino, onnx, onnxscript> .venv/bin/python bench/runtimes.py
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import re
import statistics
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from emotive_core.model.emotive import EmotiveNet  # noqa: E402
from emotive_core.model.inference import Emotive, default_checkpoint, window_request  # noqa: E402
from emotive_core.model.inputs import collate  # noqa: E402
from emotive_core.model.onnx_backend import (  # noqa: E402
    GRAPH_OUTPUTS,
    OPSET,
    BackendUnavailableError,
    RefineGraph,
    quiet,
)
from emotive_core.model.onnx_backend import export_onnx as onnx_export  # noqa: E402
from emotive_core.predictor import EventPair  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from node import T_FIRST_US, WINDOW_MS, H, W, synth_packets  # noqa: E402  (bench/node.py)
from realtime import realtime_settings  # noqa: E402  (bench/realtime.py)

RATE = 5e6  # events per second: bench/node.py's default

#: an output of a runtime: the arrays of GRAPH_OUTPUTS (+ fmap when streaming), numpy float32
Run = Callable[[dict[str, np.ndarray]], list[np.ndarray]]


@dataclass(frozen=True)
class Case:
    """One network configuration: events scaled by `scale` (the network's input size), `iters`
    refinements, `stream`: the previous window's feature map given (one feature-encoder pass)."""

    label: str
    scale: float
    iters: int
    stream: bool


def cases(net: EmotiveNet) -> list[Case]:
    """The real-time profile cold and streaming, and full size with the model's iterations."""
    rt = realtime_settings()
    scale, iters = float(rt["input_scale"]), int(rt["iterations"])
    small = f"{int(np.ceil(H * scale))}x{int(np.ceil(W * scale))}"
    return [
        Case(f"{small} it{iters}", scale, iters, False),
        Case(f"{small} it{iters} stream", scale, iters, True),
        Case(f"{H}x{W} it{net.cfg.iters}", 1.0, net.cfg.iters, False),
    ]


def window_batch(net: EmotiveNet, case: Case, seed: int, left_half: bool = False) -> dict[str, np.ndarray]:
    """The network inputs of the second of two synthetic 100 ms windows (`left_half`: events with
    `x < W / 2` only); streaming: `fmap_prev` (the feature map of the previous window) for `voxel_prev`."""
    packets = synth_packets(RATE, 2 * WINDOW_MS / 1000, seed)
    prev = np.concatenate([p[0] for p in packets[:WINDOW_MS]])
    curr = np.concatenate([p[0] for p in packets[WINDOW_MS:]])
    if left_half:
        prev, curr = prev[prev["x"] < W // 2], curr[curr["x"] < W // 2]
    t0 = T_FIRST_US + WINDOW_MS * 1000
    req = window_request(EventPair(prev, curr, t0, WINDOW_MS * 1000), (H, W), case.scale)
    inputs = req.inputs(net.cfg)
    batch = collate([inputs])
    if case.stream:
        vp = batch.pop("voxel_prev")
        h, w = vp.shape[-2:]
        with torch.inference_mode():
            fmap = net.encoders.fnet(F.pad(vp, (0, (-w) % 8, 0, (-h) % 8)))
        batch = {"fmap_prev": fmap, **batch}
    return {k: v.numpy() for k, v in batch.items()}


# -- runtimes --------------------------------------------------------------------------------------------
class Unavailable(Exception):
    """A runtime that cannot run here: its package is missing, or its export / conversion failed."""


def _have(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def _need(*modules: str) -> None:
    missing = [m for m in modules if not _have(m)]
    if missing:
        raise Unavailable(f"not installed ({', '.join(missing)})")


def _failure(stage: str, exc: BaseException) -> Unavailable:
    """A one-line reason: the exception's gist and the deepest emotive_core frame of its chain."""
    text = str(exc)
    m = re.search(r"Conversion is failed for:\s*(.+)", text) or re.search(
        r"<class '[\w.]*?(\w+)'>: ([^\n]+)", text
    )
    gist = " ".join(m.groups()) if m else (text.strip().splitlines() or [type(exc).__name__])[0]
    where = ""
    chain: BaseException | None = exc
    while chain is not None:
        frames = [f for f in traceback.extract_tb(chain.__traceback__) if "emotive_core" in f.filename]
        if frames:
            f = frames[-1]
            where = f" at {f.filename[f.filename.index('emotive_core') :]}:{f.lineno}"
        chain = chain.__cause__ or chain.__context__
    return Unavailable(f"{stage} failed: {type(exc).__name__}: {gist[:160]}{where}")


def export_onnx(graph: RefineGraph, example: dict[str, np.ndarray], path: Path, dynamo: bool) -> Path:
    """`graph` as ONNX at `path` (inputs named as the batch, outputs GRAPH_OUTPUTS (+ fmap)); Unavailable on
    failure. TorchScript exporter: the backend's own export (`onnx_backend.export_onnx`); dynamo: torch's."""
    args = {k: torch.from_numpy(v) for k, v in example.items()}
    if not dynamo:
        try:
            path.write_bytes(onnx_export(graph, args))
        except BackendUnavailableError as exc:
            raise _failure("torch.onnx.export(dynamo=False)", exc.__cause__ or exc) from exc
        return path
    _need("onnxscript")
    names = list(GRAPH_OUTPUTS) + (["fmap"] if graph.stream else [])
    try:
        with quiet(), torch.inference_mode():
            torch.onnx.export(
                graph,
                tuple(args.values()),
                str(path),
                dynamo=True,
                opset_version=OPSET,
                input_names=list(example),
                output_names=names,
                external_data=False,
            )
    except Exception as exc:  # the exporters raise many types
        raise _failure("torch.onnx.export(dynamo=True)", exc) from exc
    return path


def torch_run(graph: RefineGraph) -> Run:
    def run(feed: dict[str, np.ndarray]) -> list[np.ndarray]:
        with torch.inference_mode():
            return [t.numpy() for t in graph(*(torch.from_numpy(v) for v in feed.values()))]

    return run


def jit_run(graph: RefineGraph, example: dict[str, np.ndarray]) -> Run:
    """torch.jit.trace + freeze of the same graph: torch without the eager per-op Python (no new package)."""
    args = tuple(torch.from_numpy(v) for v in example.values())
    try:
        with quiet(), torch.inference_mode():
            frozen = torch.jit.freeze(torch.jit.trace(graph, args, check_trace=False))
    except Exception as exc:
        raise _failure("torch.jit.trace", exc) from exc

    def run(feed: dict[str, np.ndarray]) -> list[np.ndarray]:
        with torch.inference_mode():
            return [t.numpy() for t in frozen(*(torch.from_numpy(v) for v in feed.values()))]

    return run


def ort_run(onnx_path: Path) -> Run:
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    sess = ort.InferenceSession(str(onnx_path), so, providers=["CPUExecutionProvider"])
    return lambda feed: sess.run(None, feed)


def _ov_compile(model, config: dict[str, str]) -> tuple[Run, str]:  # model: openvino.Model
    import openvino as ov

    compiled = ov.Core().compile_model(model, "CPU", {"INFERENCE_NUM_THREADS": "1", **config})
    request = compiled.create_infer_request()
    n_out = len(compiled.outputs)

    def run(feed: dict[str, np.ndarray]) -> list[np.ndarray]:
        request.infer(feed)
        return [request.get_output_tensor(i).data for i in range(n_out)]

    precision = compiled.get_property("INFERENCE_PRECISION_HINT")  # what it runs in (an ov.Type)
    note = f"runs {precision.to_string()}, hint {compiled.get_property('PERFORMANCE_HINT')}"
    return run, note


def ov_onnx_run(onnx_path: Path, config: dict[str, str]) -> tuple[Run, str]:
    import openvino as ov

    if config.get("INFERENCE_PRECISION_HINT") == "bf16":
        caps = ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")
        if "BF16" not in caps:
            raise Unavailable(f"not run: this CPU has no bf16 (OpenVINO CPU capabilities {' '.join(caps)})")
    model = ov.Core().read_model(str(onnx_path))
    for op in model.get_ops():  # ONNX TopK breaks ties by the lower index; OpenVINO's import leaves
        if op.get_type_name() == "TopK":  # its TopK unstable (`stable: False`): pin the ONNX order
            op.set_attribute("stable", True)
    return _ov_compile(model, config)


def ov_torch_run(graph: RefineGraph, example: dict[str, np.ndarray]) -> tuple[Run, str]:
    import openvino as ov

    args = tuple(torch.from_numpy(v) for v in example.values())
    try:
        with quiet():
            model = ov.convert_model(graph, example_input=args)
    except Exception as exc:  # OpConversionFailure and others
        raise _failure("openvino.convert_model(torch module)", exc) from exc
    return _ov_compile(model, {"INFERENCE_PRECISION_HINT": "f32"})


# -- measurement ------------------------------------------------------------------------------------------
@dataclass
class Row:
    runtime: str
    case: str
    run: Run | None = None
    note: str = ""
    times: list[float] | None = None
    d_flow: float = float("nan")
    d_mid: float = float("nan")


def build_rows(graph: RefineGraph, case: Case, example: dict[str, np.ndarray], tmp: Path) -> list[Row]:
    """Every runtime of one case, built (or with the reason it cannot run); torch first."""
    onnx_files: dict[bool, Path | Unavailable] = {}
    export_s: dict[bool, float] = {}

    def onnx(dynamo: bool) -> Path:  # each export once per case (its failure too)
        if dynamo not in onnx_files:
            path = tmp / f"{'dynamo' if dynamo else 'ts'}_{case.label.replace(' ', '_')}.onnx"
            t0 = time.perf_counter()
            try:
                onnx_files[dynamo] = export_onnx(graph, example, path, dynamo)
            except Unavailable as exc:
                onnx_files[dynamo] = exc
            export_s[dynamo] = time.perf_counter() - t0
        got = onnx_files[dynamo]
        if isinstance(got, Unavailable):
            raise got
        return got

    f32, bf16 = {"INFERENCE_PRECISION_HINT": "f32"}, {"INFERENCE_PRECISION_HINT": "bf16"}
    latency = {**f32, "PERFORMANCE_HINT": "LATENCY"}
    # (row, package, ONNX file it reads: None / False = TorchScript exporter's / True = dynamo's, build)
    builders: list[tuple[str, str, bool | None, Callable[[], Run | tuple[Run, str]]]] = [
        ("torch.jit.trace + freeze", "torch", None, lambda: jit_run(graph, example)),
        ("onnxruntime (TorchScript export)", "onnxruntime", False, lambda: ort_run(onnx(False))),
        ("onnxruntime (dynamo export)", "onnxruntime", True, lambda: ort_run(onnx(True))),
        ("openvino fp32 (ONNX)", "openvino", False, lambda: ov_onnx_run(onnx(False), f32)),
        ("openvino fp32 LATENCY (ONNX)", "openvino", False, lambda: ov_onnx_run(onnx(False), latency)),
        ("openvino bf16 hint (ONNX)", "openvino", False, lambda: ov_onnx_run(onnx(False), bf16)),
        ("openvino convert_model(torch)", "openvino", None, lambda: ov_torch_run(graph, example)),
    ]
    rows = [Row("torch eager fp32", case.label, torch_run(graph))]
    for name, package, exporter, build in builders:
        before = sum(export_s.values())
        t0 = time.perf_counter()
        try:
            _need(package)
            got = build()
        except Unavailable as exc:
            rows.append(Row(name, case.label, note=str(exc)))
            continue
        prep = time.perf_counter() - t0 - (sum(export_s.values()) - before)  # its ONNX export apart
        run, note = got if isinstance(got, tuple) else (got, "")
        made = f"built in {prep:.1f} s"
        if exporter is not None:
            made += f" + ONNX export {export_s[exporter]:.1f} s"
        rows.append(Row(name, case.label, run, f"{note}; {made}" if note else made))
    return rows


def measure(rows: list[Row], checks: list[dict[str, np.ndarray]], warmup: int, repeats: int) -> None:
    """Warm every runnable row up on checks[0], then `repeats` round-robin timed calls; output differences
    against the first row (torch) over every batch of `checks`."""
    live = [r for r in rows if r.run is not None]
    feed = checks[0]
    for r in live:
        for _ in range(warmup):
            r.run(feed)
    refs = [live[0].run(check) for check in checks]
    for r in live[1:]:
        # flow, motion in depth; copied: OpenVINO's arrays are its request's buffers, reused by the next call
        outs = [[np.array(a) for a in r.run(check)[:2]] for check in checks]
        r.d_flow = max(float(np.abs(out[0] - ref[0]).max()) for out, ref in zip(outs, refs, strict=True))
        r.d_mid = max(float(np.abs(out[1] - ref[1]).max()) for out, ref in zip(outs, refs, strict=True))
    for r in live:
        r.times = []
    for _ in range(repeats):
        for r in live:
            t0 = time.perf_counter()
            r.run(feed)
            r.times.append(time.perf_counter() - t0)


def _versions() -> str:
    out = [f"torch {torch.__version__} (CPU capability {torch.backends.cpu.get_cpu_capability()})"]
    for mod in ("onnxruntime", "openvino", "onnx", "onnxscript"):
        if _have(mod):
            m = __import__(mod)
            out.append(f"{mod} {getattr(m, '__version__', '?')}")
        else:
            out.append(f"{mod} not installed")
    return "; ".join(out)


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "?"


HEAD = ("ms median", "ms min", "x torch", "x min", "max|d flow| px", "max|d M|")
WIDTHS = (9, 7, 7, 6, 14, 9)


def format_row(r: Row, base: Row) -> str:
    """One table line: `base` is the case's torch row (its differences print as `ref`)."""
    if r.times is None or base.times is None:
        cells = ["-"] * len(HEAD)
    else:
        med, low = statistics.median(r.times), min(r.times)
        diffs = ["ref", "ref"] if r is base else [f"{r.d_flow:.1e}", f"{r.d_mid:.1e}"]
        ratios = [med / statistics.median(base.times), low / min(base.times)]
        cells = [f"{med * 1e3:.1f}", f"{low * 1e3:.1f}", *(f"{x:.2f}" for x in ratios), *diffs]
    cols = " ".join(f"{c:>{w}}" for c, w in zip(cells, WIDTHS, strict=True))
    return f"{r.runtime:32} {r.case:20} {cols}  {r.note}".rstrip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--cases", nargs="+", help="case labels to run (default: all)")
    args = ap.parse_args()
    if args.repeats < 1 or args.warmup < 0:
        ap.error("--repeats must be >= 1 and --warmup >= 0")
    torch.set_num_threads(1)
    net = Emotive.from_checkpoint(default_checkpoint()).net
    labels = [c.label for c in cases(net)]
    unknown = sorted(set(args.cases or []) - set(labels))
    if unknown:
        ap.error(f"unknown --cases {unknown}; the cases are {labels}")
    todo = [c for c in cases(net) if not args.cases or c.label in args.cases]
    print(
        f"inference runtimes: embedded default model, batch 1, 1 thread each, median of {args.repeats} "
        f"round-robin calls after {args.warmup} warm-up"
    )
    print(f"CPU {_cpu()}, {os.cpu_count()} cores; {_versions()}")
    if _have("openvino"):
        import openvino as ov

        caps = " ".join(ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES"))
        print(f"OpenVINO CPU capabilities: {caps}")
    print(f"load average at start: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    head = (
        f"{'runtime':32} {'case':20} {' '.join(f'{h:>{w}}' for h, w in zip(HEAD, WIDTHS, strict=True))}  note"
    )
    print(head)
    print("-" * len(head), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for case in todo:
            example = window_batch(net, case, 0)
            graph = RefineGraph(net, case.iters, tuple(example), case.stream).eval()
            checks = [window_batch(net, case, 1), window_batch(net, case, 2, left_half=True)]
            rows = build_rows(graph, case, example, Path(tmp))
            measure(rows, checks, args.warmup, args.repeats)
            for r in rows:
                print(format_row(r, rows[0]), flush=True)
    print(f"load average at end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(
        "d flow / d M: max |runtime - torch| over two batches of other events than the export's "
        "(one with the right half empty); flow in px at the network's input size"
    )


if __name__ == "__main__":
    main()
