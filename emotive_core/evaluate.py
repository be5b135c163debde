"""`emotive-eval`: metrics of one or more checkpoints (and baselines) on one split, in ONE run, so
the report compares them sample for sample (paper section 4.1).

    emotive-eval --checkpoint emotive=out/a/model.pt --checkpoint out/b/model.pt --baseline zero \\
                 --data DATA --split test --out out/eval

Metrics per model, overall, per sequence and per condition, scored per sample by
`scoring.score_window` (the rule every command uses): EPE, Fl, 1/2/3PE (flow_valid), log-mid
(Expansion's `|ln M_gt| < ln 2` rule, the paper's comparison) and log-mid over every valid `M_gt`
(`log_mid_all`), EPE3D, ACC@0.05 (absolute) and ACC@0.05 (5 cm or 5 %) where depth and K exist,
each dense (@D) and event-masked (@S: pixels with an event in the current window, prefix `s_`).
Error vs ground-truth flow magnitude (the supplementary's figure: mean and std of the EPE per 10 px
bin).

Out dir: `metrics.json`, `metrics.md`, `error_vs_amplitude.png`, `per_condition_epe.png`,
`per_condition_log_mid.png`, `samples/*.png` (prediction beside ground truth).

Without labels: `emotive-eval --unlabelled REC [REC ...] [--checkpoint C] --out DIR` scores a model
(default: the embedded one) on recordings by the flow-warp loss, beside zero flow and the best
global translation, in 100 ms windows (emotive_core/unsupervised/report.py).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from emotive_core.data.loader import inputs_from_sample, targets_from_sample
from emotive_core.data.sample import Sample
from emotive_core.errors import EmotiveError
from emotive_core.io_utils import atomic_write
from emotive_core.metrics import MetricAccumulator
from emotive_core.model.weights import AUTO_INPUT_SIDE_PX
from emotive_core.scoring import WindowTruth, score_window

if TYPE_CHECKING:
    from emotive_core.model.emotive import EmotiveNet

__all__ = ["EvalError", "EvalModel", "zero_baseline", "load_model", "evaluate", "write_report", "main",
           "AMPLITUDE_EDGES", "BASELINES"]

#: bins of ground-truth flow magnitude (px per window) for the error-vs-amplitude curve; the paper's
#: supplementary figure covers 0 .. 120 px / 100 ms; the last bin collects everything above.
AMPLITUDE_EDGES = (0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110, 120, math.inf)
BASELINES = ("zero",)
#: metrics in the overall table, (key, header, format)
TABLE = (("epe", "EPE", ".3f"), ("fl", "Fl %", ".2f"), ("log_mid", "log-mid", ".1f"),
         ("log_mid_all", "log-mid (all M)", ".1f"), ("s_epe", "EPE@S", ".3f"), ("s_fl", "Fl@S %", ".2f"),
         ("s_log_mid", "log-mid@S", ".1f"), ("epe3d", "EPE3D m", ".3f"), ("acc3d", "ACC@.05 %", ".1f"),
         ("acc3d_rel", "ACC@.05 (5 cm or 5 %) %", ".1f"))


#: one visualised sample: (tag, sample, targets, {model: (flow, mid)})
_Vis = tuple[str, Sample, dict[str, np.ndarray], dict[str, tuple[np.ndarray, np.ndarray]]]


class EvalError(EmotiveError):
    """Bad evaluation arguments: no models, a bad name, an unknown baseline, an empty split."""


@dataclass
class EvalModel:
    """A model to evaluate: `net` (an `EmotiveNet`) or None for the zero baseline (flow 0, M = 1)."""

    name: str
    net: EmotiveNet | None
    source: str
    iters: int | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def predict(self, sample: Sample, device: torch.device, cache: dict[str, dict[str, torch.Tensor]]
                ) -> tuple[np.ndarray, np.ndarray]:
        """flow `[2, H, W]` px and motion in depth `[H, W]` for one sample."""
        h, w = (int(v) for v in sample.sensor_size)
        if self.net is None:
            return np.zeros((2, h, w), np.float32), np.ones((h, w), np.float32)
        cfg = self.net.cfg
        key = json.dumps([cfg.num_bins, cfg.kymo_bins, cfg.kymo_sigma, cfg.num_anchors, cfg.temporal,
                          cfg.variant == "emotive"])
        if key not in cache:
            cache[key] = inputs_from_sample(sample, cfg)
        batch = {k: v[None].to(device) for k, v in cache[key].items()}
        with torch.inference_mode():
            out = self.net(batch, iters=self.iters, all_outputs=False)[-1]
        return out.flow[0].float().cpu().numpy(), out.motion_in_depth[0, 0].float().cpu().numpy()


def zero_baseline(name: str = "zero") -> EvalModel:
    """Flow 0 and M = 1 everywhere."""
    return EvalModel(name=name, net=None, source="baseline: flow 0, M = 1")


def load_model(spec: str, device: torch.device, iters: int | None = None,
               precision: str = "fp32") -> EvalModel:
    """`NAME=PATH` or `PATH` (name: the file stem, or its folder's name for `model` /
    `checkpoint_last`) -> EvalModel via `Emotive.from_checkpoint`."""
    from emotive_core.model.inference import Emotive

    name, sep, path = spec.partition("=")
    if not sep:
        path = spec
        p = Path(path)
        name = p.parent.name if p.stem in ("model", "checkpoint_last") and p.parent.name else p.stem
    if not name or not path:
        raise EvalError(f"--checkpoint {spec!r}: expected PATH or NAME=PATH")
    emo = Emotive.from_checkpoint(path, device=device, precision=precision)
    extra = emo.meta.get("extra", {}) if isinstance(emo.meta, dict) else {}
    info = {"variant": emo.cfg.variant, "step": extra.get("step"), "train_elapsed_s": extra.get("elapsed_s"),
            "parameters": int(sum(p.numel() for p in emo.net.parameters())), "precision": precision}
    return EvalModel(name=name, net=emo.net.eval(), source=str(path), iters=iters, info=info)


# ------------------------------------------------------------------------------------------ accumulation
class _Amplitude:
    """Per-bin sum / sum of squares / count of the per-pixel EPE, binned by |flow_gt|."""

    def __init__(self, edges: Sequence[float]) -> None:
        self.edges = np.asarray(edges, dtype=np.float64)
        n = self.edges.size - 1
        self.s, self.s2, self.n = np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64)

    def add(self, pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> None:
        err = np.sqrt(((pred - gt) ** 2).sum(0))[valid]
        mag = np.sqrt((gt**2).sum(0))[valid]
        idx = np.clip(np.searchsorted(self.edges, mag, side="right") - 1, 0, self.s.size - 1)
        self.s += np.bincount(idx, err, self.s.size)
        self.s2 += np.bincount(idx, err**2, self.s.size)
        self.n += np.bincount(idx, minlength=self.s.size)

    def result(self) -> dict[str, list[float]]:
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(self.n > 0, self.s / np.maximum(self.n, 1), np.nan)
            var = np.where(self.n > 0, self.s2 / np.maximum(self.n, 1) - mean**2, np.nan)
        return {"bin_edges": [float(e) for e in self.edges], "mean_epe": mean.tolist(),
                "std_epe": np.sqrt(np.maximum(var, 0.0)).tolist(), "pixels": self.n.tolist()}


def _update(acc: MetricAccumulator, flow: np.ndarray, mid: np.ndarray, sample: Sample) -> None:
    truth = WindowTruth(sample.flow, sample.flow_valid, sample.mid, sample.mid_valid, sample.depth, sample.K)
    acc.add_score(score_window(flow, mid, truth, sample.events_curr))


def _nan_to_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_nan_to_none(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def evaluate(models: Sequence[EvalModel], dataset: Any, out_dir: str | os.PathLike[str] | None = None, *,
             device: str | torch.device = "cpu", max_samples: int | None = None, num_vis: int = 4,
             progress: bool = True, meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """Evaluate every model on the same samples of `dataset` (indexable, items `Sample`).

    `max_samples` evenly spread over the split (None: all). Returns the report dict (also written to
    `out_dir` with `write_report` when given, with `num_vis` sample visualisations per model).
    """
    if not models:
        raise EvalError("nothing to evaluate: give at least one --checkpoint or --baseline")
    names = [m.name for m in models]
    if len(set(names)) != len(names):
        raise EvalError(f"model names must be unique, got {names} (use NAME=PATH)")
    n = len(dataset)
    if n == 0:
        raise EvalError("the split has no samples")
    indices = list(range(n))
    if max_samples is not None and 0 < max_samples < n:
        indices = sorted({int(i) for i in np.linspace(0, n - 1, max_samples).round()})
    vis_at = set(indices[:: max(1, len(indices) // max(1, num_vis))][:num_vis]) if num_vis > 0 else set()
    dev = torch.device(device)
    for m in models:
        if m.net is not None:
            m.net.to(dev).eval()
    overall = {m.name: MetricAccumulator() for m in models}
    per_seq: dict[str, dict[str, MetricAccumulator]] = {m.name: {} for m in models}
    per_cond: dict[str, dict[str, MetricAccumulator]] = {m.name: {} for m in models}
    amp = {m.name: _Amplitude(AMPLITUDE_EDGES) for m in models}
    samples_per_cond: dict[str, int] = {}
    vis: list[_Vis] = []
    it: Any = indices
    if progress:
        from tqdm import tqdm

        it = tqdm(indices, desc="emotive-eval", unit="sample", dynamic_ncols=True)
    for i in it:
        sample: Sample = dataset[i]
        tg = {k: v.numpy() for k, v in targets_from_sample(sample).items()}
        seq = sample.sequence or "?"
        cond = sample.condition or "unknown"
        samples_per_cond[cond] = samples_per_cond.get(cond, 0) + 1
        cache: dict[str, dict[str, torch.Tensor]] = {}
        preds = {}
        for m in models:
            flow, mid = m.predict(sample, dev, cache)
            for acc in (overall[m.name], per_seq[m.name].setdefault(seq, MetricAccumulator()),
                        per_cond[m.name].setdefault(cond, MetricAccumulator())):
                _update(acc, flow, mid, sample)
            amp[m.name].add(flow, tg["flow"], tg["flow_valid"])
            if i in vis_at:
                preds[m.name] = (flow, mid)
        if i in vis_at:
            vis.append((f"{seq}_{sample.index:06d}", sample, tg, preds))
    report: dict[str, Any] = {
        **(meta or {}),
        "num_samples": len(indices),
        "samples_per_condition": samples_per_cond,
        "models": {},
    }
    for m in models:
        report["models"][m.name] = {
            "source": m.source, **m.info,
            "overall": overall[m.name].means("image"),
            "images": overall[m.name].num_images(),
            "per_sequence": {k: a.means("image") for k, a in sorted(per_seq[m.name].items())},
            "per_condition": {k: a.means("image") for k, a in sorted(per_cond[m.name].items())},
            "amplitude": amp[m.name].result(),
        }
    if out_dir is not None:
        write_report(report, out_dir, vis)
    return report


# ------------------------------------------------------------------------------------------ report
def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def markdown_report(report: dict[str, Any]) -> str:
    """The markdown tables: overall, per condition (EPE / log-mid), per sequence (EPE / log-mid)."""
    models = report["models"]
    lines = [f"# emotive-eval: split {report.get('split', '?')} of {report.get('data', '(in memory)')}", "",
             f"{report['num_samples']} samples; dense (@D) metrics over flow_valid / mid_valid, @S over "
             "pixels "
             "with an event in the window; log-mid keeps |ln M_gt| < ln 2 (Expansion), log-mid (all M) every "
             "valid M_gt; image-mean reduction.", ""]
    present = [t for t in TABLE if any(t[0] in mm["overall"] for mm in models.values())]
    lines += ["| model | " + " | ".join(h for _, h, _ in present) + " |",
              "|---|" + "---|" * len(present)]
    for name, mm in models.items():
        lines.append(f"| {name} | " + " | ".join(_fmt(mm["overall"].get(k), f) for k, _, f in present) + " |")
    for group in ("per_condition", "per_sequence"):
        keys = sorted({c for mm in models.values() for c in mm[group]})
        if not keys:
            continue
        for metric, fmt in (("epe", ".3f"), ("log_mid", ".1f")):
            lines += ["", f"## {metric} {group.replace('_', ' ')}", "",
                      "| model | " + " | ".join(keys) + " |", "|---|" + "---|" * len(keys)]
            for name, mm in models.items():
                lines.append(f"| {name} | " + " | ".join(_fmt(mm[group].get(k, {}).get(metric), fmt)
                                                         for k in keys) + " |")
    first = next(iter(models.values()))["amplitude"]
    edges = first["bin_edges"]
    labels = [f"{edges[j]:g}-{edges[j + 1]:g}" if math.isfinite(edges[j + 1]) else f">{edges[j]:g}"
              for j in range(len(edges) - 1)]
    lines += ["", "## EPE (mean +- std) vs ground-truth flow magnitude (px / window)", "",
              "| model | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for name, mm in models.items():
        a = mm["amplitude"]
        lines.append(f"| {name} | " + " | ".join(
            "-" if not a["pixels"][j] else f"{a['mean_epe'][j]:.2f} +- {a['std_epe'][j]:.2f}"
            for j in range(len(labels))) + " |")
    return "\n".join(lines) + "\n"


def write_report(report: dict[str, Any], out_dir: str | os.PathLike[str],
                 vis: Sequence[_Vis] = ()) -> Path:
    """metrics.json, metrics.md, plots and sample panels into `out_dir` (atomically each)."""
    from emotive_core.viz import save_condition_bars, save_error_vs_amplitude, save_sample_panel

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(out / "metrics.json") as tmp:
        tmp.write_text(json.dumps(_nan_to_none(report), indent=2))
    with atomic_write(out / "metrics.md") as tmp:
        tmp.write_text(markdown_report(report))
    models = report["models"]
    first = next(iter(models.values()))["amplitude"]
    edges = np.asarray(first["bin_edges"], dtype=np.float64)
    if not math.isfinite(edges[-1]):  # draw the open last bin as one bin width wide
        edges[-1] = edges[-2] + (edges[-2] - edges[-3] if edges.size > 2 else 10.0)
    save_error_vs_amplitude(out / "error_vs_amplitude.png", edges,
                            {n: (np.array(mm["amplitude"]["mean_epe"], float),
                                 np.array(mm["amplitude"]["std_epe"], float)) for n, mm in models.items()})
    for metric in ("epe", "log_mid"):
        vals = {n: {c: v.get(metric, math.nan) for c, v in mm["per_condition"].items()}
                for n, mm in models.items()}
        save_condition_bars(out / f"per_condition_{metric}.png", vals, metric)
    for tag, sample, tg, preds in vis:
        ev = np.zeros(tuple(sample.sensor_size), np.float64)
        e = sample.events_curr
        sign = 2.0 * e["p"].astype(np.float64) - 1.0
        np.add.at(ev, (e["y"].astype(np.int64), e["x"].astype(np.int64)), sign)
        for name, (flow, mid) in preds.items():
            save_sample_panel(out / "samples" / f"{tag}_{name}.png", flow, tg["flow"], mid, tg["mid"],
                              tg["flow_valid"], tg["mid_valid"], ev,
                              title=f"{name}: {tag} ({sample.condition})")
    return out


# ------------------------------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="emotive-eval", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", action="append", default=[], metavar="[NAME=]PATH",
                   help="a checkpoint to evaluate (repeatable)")
    p.add_argument("--baseline", action="append", default=[], choices=BASELINES,
                   help="a baseline to evaluate beside them: zero = flow 0, M = 1 (repeatable)")
    p.add_argument("--data", default=None, help="dataset root in the CarlaEvent3D layout (required without "
                   "--unlabelled)")
    p.add_argument("--unlabelled", nargs="+", default=None, metavar="REC[:HxW]",
                   help="score on recordings without labels (flow-warp loss in 100 ms windows) instead; "
                        ":HxW gives the sensor size of a file that holds none")
    p.add_argument("--input-scale", type=float, default=None,
                   help=f"--unlabelled: network input scale (default: longer side <= {AUTO_INPUT_SIDE_PX}px)")
    p.add_argument("--sensor-size", default=None, metavar="HxW",
                   help="--unlabelled: sensor size for files without one (REC:HxW sets it per file)")
    p.add_argument("--split", default="test", help="train, val or test (default test)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--iterations", "--iters", dest="iters", type=int, default=0,
                   help="GRU refinements; 0 = each model's default (as for the node and process)")
    p.add_argument("--max-samples", type=int, default=None, help="evaluate this many samples, evenly spread")
    p.add_argument("--num-vis", type=int, default=4, help="samples to draw per model (default 4)")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    p.add_argument("--precision", default="fp32", choices=("fp32", "bf16"),
                   help="inference precision of every checkpoint (bf16: convolutions in bfloat16)")
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.unlabelled:
        return _main_unlabelled(args)
    try:
        if args.data is None:
            raise EvalError("--data is required (or --unlabelled REC ...)")
        from emotive_core.data.carla import CarlaEvent3D

        dev = torch.device(args.device)
        models = [load_model(spec, dev, args.iters or None, args.precision) for spec in args.checkpoint]
        models += [zero_baseline(b) for b in args.baseline]
        data = CarlaEvent3D(args.data, args.split)
        report = evaluate(models, data, args.out, device=dev, max_samples=args.max_samples,
                          num_vis=args.num_vis, progress=not args.no_progress,
                          meta={"data": str(args.data), "split": args.split, "iters": args.iters or None})
    except EmotiveError as exc:
        print(f"emotive-eval: error: {exc}", file=sys.stderr)
        return 2
    for name, mm in report["models"].items():
        o = mm["overall"]
        print(f"{name}: EPE {o.get('epe', math.nan):.3f} px, Fl {o.get('fl', math.nan):.2f} %, "
              f"log-mid {o.get('log_mid', math.nan):.1f}")
    print(f"emotive-eval: report in {args.out}/metrics.md")
    return 0


def _main_unlabelled(args: argparse.Namespace) -> int:
    """`--unlabelled`: label-free scores of one checkpoint (default: the embedded model)."""
    from emotive_core.model.inference import Emotive, default_checkpoint
    from emotive_core.recordings.base import parse_sensor_size
    from emotive_core.unsupervised.report import evaluate_unlabelled, summary_lines

    try:
        if len(args.checkpoint) > 1 or args.baseline:
            raise EvalError("--unlabelled scores one --checkpoint (zero flow and the global-translation "
                            "baseline are always in the report)")
        spec = args.checkpoint[0] if args.checkpoint else str(default_checkpoint() or "")
        if not spec:
            raise EvalError("no --checkpoint and this build ships no default model")
        name, sep, path = spec.partition("=")
        if not sep:
            name, path = Path(spec).stem, spec
        model = Emotive.from_checkpoint(path, device=args.device, precision=args.precision)
        size = parse_sensor_size(args.sensor_size) if args.sensor_size else None
        report = evaluate_unlabelled(model, name, args.unlabelled, args.out, input_scale=args.input_scale,
                                     sensor_size=size,
                                     progress=not args.no_progress)
    except EmotiveError as exc:
        print(f"emotive-eval: error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(summary_lines(report)))
    print(f"emotive-eval: report in {args.out}/unlabelled.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
