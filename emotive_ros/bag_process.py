"""`emotive-bag process IN OUT`: run EMoTive over a bag offline and write the node's outputs (rosbags glue).

ROS 1 bags and rosbag2 (sqlite3 / mcap), any supported event type. The messages go, in bag order,
into `emotive_stream.offline.OfflineRun` (the live node's pipeline and output table; every window
is processed), so the outputs equal the live node's when it keeps up; they go to the node's topics
`<ns>/<node_name>/<output>` (`emotive_ros.topic_names`; `<ns>` by default the event topic's). With
GT topics (`<gt_prefix>/flow`, ... as `convert` writes them) a metrics report is written next to
the output: `OUT.metrics.json` and `OUT.metrics.md`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import asdict
from pathlib import Path

from emotive_ros.bag_convert import DEFAULT_GT_PREFIX, gt_topics
from emotive_ros.process_options import (
    DEFAULT_OUTPUTS,
    ProcessError,
    ProcessOptions,
    ProcessSummary,
    check_bad_fraction,
    check_output_apart,
)
from emotive_ros.topic_names import check_namespace, output_topics, topic_namespace
from emotive_stream import settings
from emotive_stream.gt_matching import GtEvaluator
from emotive_stream.offline import OfflineRun
from emotive_stream.outputs import OUTPUT_NAMES, OUTPUTS, OutputOptions
from emotive_stream.pipeline import PipelineConfig, Predictor
from emotive_stream.report import report_paths, write_report

__all__ = ["add_process", "process_bag", "run_process"]  # options and results: emotive_ros.process_options

def process_bag(
    inp: str | Path,
    out: str | Path,
    config: PipelineConfig | None = None,
    options: ProcessOptions | None = None,
    *,
    predictor: Predictor | None = None,
    checkpoint: str = "",
    device: str = "auto",
    force: bool = False,
    progress: bool = True,
    report: bool = True,
    precision: str = "fp32",
    streaming: bool = True,
    backend: str = "torch",
    output_options: OutputOptions | None = None,
) -> ProcessSummary:
    """Run the pipeline over bag `inp` and write the outputs to the mcap bag `out` (atomically).

    `config` is a `PipelineConfig` and `output_options` how the outputs are built (default: the
    node's defaults); `predictor` overrides the model (else `load_predictor(checkpoint, device,
    precision, streaming, backend)`: the embedded default or a random initialisation).
    """
    from tqdm import tqdm

    from emotive_stream.pipeline import Pipeline
    from emotive_stream.predictors import load_predictor
    from msg_adapters.bags import (
        BagError,
        deserialize_message,
        find_event_topic,
        list_topics,
        open_bag,
        read_raw,
        write_mcap,
    )

    opts, cfg = options or ProcessOptions(), config or PipelineConfig()
    out = Path(out)
    check_output_apart(inp, out)
    if out.exists() and not force:
        raise ProcessError(f"{out} exists; refusing to overwrite it (pass --force)")
    json_path, md_path = report_paths(out)
    topics = list_topics(inp)
    names = {t.name for t in topics}
    ev = find_event_topic(topics, opts.event_topic)
    if opts.depth_topic and opts.depth_topic not in names:
        raise BagError(f"depth topic {opts.depth_topic} is not in the bag (topics: {', '.join(names)})")
    gt_kind = {v: k for k, v in gt_topics(opts.gt_prefix).items() if v in names}
    want_report = report and "flow" in gt_kind.values()
    for p in (json_path, md_path) if want_report and not force else ():
        if p.exists():
            raise ProcessError(f"{p} exists; refusing to overwrite it (pass --force)")
    if predictor is None:
        model = load_predictor(checkpoint, device, precision, streaming, backend)
        predictor, source, random_init = model.predictor, model.source, model.random_init
        if cfg.model_input_size is None:  # input_scale auto: the checkpoint's training size, as the node
            cfg = dataclasses.replace(cfg, model_input_size=model.input_size)
    else:
        source, random_init = type(predictor).__name__, False
    if random_init:
        _warn("NO TRAINED WEIGHTS: a RANDOMLY INITIALISED model is used; outputs are meaningless "
              "(pass --checkpoint)")
    ns = check_namespace(topic_namespace(ev.name) if opts.namespace is None else opts.namespace)
    out_topics = output_topics(opts.node_name, opts.outputs, ns)
    cam = f"{ns.rstrip('/')}/camera_info" if opts.camera_info_topic is None else opts.camera_info_topic
    cam = cam if cam in names else ""
    warned: set[str] = set()

    def warn_once(key: str, text: str) -> None:
        if key not in warned:
            warned.add(key)
            _warn(f"warning: {text}")

    evaluator = GtEvaluator(opts.match_tolerance_us) if want_report else None
    pipe = Pipeline(predictor, cfg)
    run = OfflineRun(pipe, out_topics, output_options or OutputOptions(), warn_once, evaluator)
    with write_mcap(out, overwrite=force) as writer, open_bag(inp) as reader:
        for name, topic in out_topics.items():
            writer.add_topic(topic, OUTPUTS[name].msg_type)
        conns = [c for c in reader.connections if c.topic in {ev.name, cam, opts.depth_topic, *gt_kind}]
        total = sum(int(c.msgcount) for c in conns)
        bar = tqdm(total=total, unit="msg", desc="process", disable=not progress, file=sys.stderr)
        for k, (conn, _t, raw) in enumerate(read_raw(reader, conns)):
            bar.update(1)
            try:
                msg = deserialize_message(reader, raw, conn)
            except BagError as err:
                if conn.topic != ev.name:
                    raise
                run.bad_event_message("deserialise", f"event message {k} skipped: {err}")
                continue
            if conn.topic in gt_kind:  # GT depth may also be the depth input (`--depth-topic /gt/depth`)
                run.ground_truth(gt_kind[conn.topic], msg)
            if conn.topic == cam:
                run.camera_info(msg)
            elif conn.topic == opts.depth_topic:
                run.depth_image(msg)
            elif conn.topic == ev.name:
                for topic, stamp, out_msg in run.events(msg):
                    writer.write(topic, stamp, out_msg)
        bar.close()
        stats = pipe.stats_snapshot()
        check_bad_fraction(run.counts.messages, run.counts.bad_messages + stats.decoder.bad_packets, ev.name)
    c = run.counts
    summary = ProcessSummary(
        out, ev.name, ev.msgtype, source, random_init, c.windows, c.messages, c.bad_messages, c.outputs,
        c.stamps_ns, stats.decoder.summary(), stats.windower.resets,
    )
    if evaluator is not None:
        rep = evaluator.report()
        rep.update(input=str(inp), output=str(out), model=source, random_init=random_init)
        rep.update(event_topic=ev.name, output_topics=out_topics, pipeline=asdict(cfg))
        write_report(rep, json_path, md_path, overwrite=True)
        summary.report, summary.report_json, summary.report_md = rep, json_path, md_path
    return summary


def _warn(text: str) -> None:
    print(f"emotive-bag process: {text}", file=sys.stderr)


# ------------------------------------------------------------------------- CLI
def add_process(sub: argparse._SubParsersAction) -> None:
    """The `process` subcommand of `emotive-bag`."""
    p = sub.add_parser(
        "process", help="run EMoTive over a bag offline; write the node's outputs (+ metrics vs GT)"
    )
    p.add_argument("inp", type=Path, help="input bag: ROS 1 .bag or rosbag2 folder (sqlite3 / mcap)")
    p.add_argument("out", type=Path, help="output rosbag2 folder (mcap)")
    p.add_argument("--topic", default=None, help="event topic (default: the only event topic)")
    p.add_argument(
        "--camera-info-topic",
        default=None,
        help="used when present; '' = none (default: NS/camera_info, as the live node reads it)",
    )
    p.add_argument("--depth-topic", default="", help="depth Image (32FC1 m / 16UC1 mm) for metric scene flow")
    p.add_argument(
        "--gt-prefix", default=DEFAULT_GT_PREFIX, help="GT topics PREFIX/flow, /motion_in_depth, /depth"
    )
    p.add_argument(
        "--namespace",
        default=None,
        metavar="NS",
        help="the live node's namespace: outputs go to NS/NODE_NAME/flow etc. (default: the event "
        "topic's namespace, /event_camera/events -> /event_camera; a topic at the root -> /)",
    )
    p.add_argument("--node-name", default="emotive_node", help="output topics are NS/NODE_NAME/flow etc.")
    p.add_argument(
        "--outputs",
        default=",".join(DEFAULT_OUTPUTS),
        help=f"comma-separated subset of {','.join(OUTPUT_NAMES)} (default {','.join(DEFAULT_OUTPUTS)})",
    )
    p.add_argument("--vis", action="store_true", help="also write flow_vis and mid_vis (bgr8)")
    p.add_argument("--match-tolerance-ms", type=float, default=10.0, help="GT matching tolerance on stamps")
    p.add_argument("--force", action="store_true", help="overwrite the output bag and report")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--unlabelled-summary",
        action="store_true",
        help="also score the motion without labels as `emotive-eval --unlabelled` does "
        "(report in OUT.unlabelled/)",
    )
    settings.add_flags(p, "process")  # the settings shared with the node, from the one schema
    p.set_defaults(func=run_process)


def run_process(args: argparse.Namespace) -> int:
    values = settings.values_from_args(args, "process")  # validated: SettingError names a bad one
    margs = settings.model_args(values)
    if margs.num_threads:
        import torch

        torch.set_num_threads(margs.num_threads)
    outputs = [o.strip() for o in args.outputs.split(",") if o.strip()]
    if args.vis:
        outputs += [o for o in ("flow_vis", "mid_vis") if o not in outputs]
    cfg = settings.pipeline_config(values)  # the model's training size is added once it is loaded
    opts = ProcessOptions(
        event_topic=args.topic,
        camera_info_topic=args.camera_info_topic,
        depth_topic=args.depth_topic,
        gt_prefix=args.gt_prefix,
        node_name=args.node_name,
        namespace=args.namespace,
        outputs=tuple(outputs),
        match_tolerance_us=round(args.match_tolerance_ms * 1000),
    )
    s = process_bag(
        args.inp,
        args.out,
        cfg,
        opts,
        checkpoint=margs.checkpoint,
        device=margs.device,
        force=args.force,
        progress=not args.no_progress,
        precision=margs.precision,
        streaming=margs.streaming,
        backend=margs.backend,
        output_options=settings.output_options(values),
    )
    print(f"input      {args.inp}: {s.messages} messages on {s.event_topic} [{s.event_type}]")
    print(f"model      {s.model}" + ("  (RANDOM INIT: outputs are meaningless)" if s.random_init else ""))
    print(f"decoder    {s.decoder}")
    print(f"windows    {s.windows}" + (f", {s.time_resets} time resets" if s.time_resets else ""))
    for topic, n in s.outputs.items():
        print(f"topic      {topic}: {n} messages")
    print(f"wrote      {s.out}")
    if s.report is not None:
        m = s.report["metrics"]
        print(
            f"metrics    {s.report['matched']} windows matched to GT; EPE {m.get('epe')} px, "
            f"log-mid {m.get('log_mid')}"
        )
        print(f"report     {s.report_json}, {s.report_md}")
    if args.unlabelled_summary:
        _unlabelled_summary(args)
    return 0


def _unlabelled_summary(args: argparse.Namespace) -> None:
    """Flow-warp loss of the model, zero flow and the global-translation baseline on the bag's events."""
    import tempfile

    from emotive_core.model.inference import Emotive, default_checkpoint
    from emotive_core.unsupervised.report import evaluate_unlabelled, summary_lines
    from emotive_ros.bag_tool import export_events

    ckpt = args.checkpoint or default_checkpoint()
    if ckpt is None:
        raise ProcessError("--unlabelled-summary needs a model: pass --checkpoint (this build ships none)")
    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / f"{Path(args.inp).name}.npz"
        export_events(Path(args.inp), npz, topic=args.topic, progress=False)
        out = Path(f"{args.out}.unlabelled")
        model = Emotive.from_checkpoint(ckpt)
        report = evaluate_unlabelled(model, Path(ckpt).stem, [npz], out, progress=False)
    for line in summary_lines(report):
        print(f"unlabelled {line}")
    print(f"unlabelled report in {out}/unlabelled.md")
