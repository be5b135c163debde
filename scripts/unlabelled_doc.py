#!/usr/bin/env python3
"""docs/unlabelled.md from `emotive-adapt --report` files: the held-back table and pictures.

For every report (one adaptation run per recording), the median blurred / plain flow-warp loss of the
held-back windows before and after adaptation, beside zero flow and the best global translation, and
two pictures per recording: the images of warped events of the middle held-back window (unwarped /
adapted model / global translation) and the blurred FWL of every held-back window:

    emotive-adapt --checkpoint emotive_core/weights/default.pt --data REC --out out/adapt/NAME.pt \\
        --report out/adapt/NAME.json --steps 150 --minutes 10 --threads 1
    python scripts/unlabelled_doc.py out/adapt/*.json --out docs/unlabelled.md --img docs/img
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from emotive_core.io_utils import atomic_write
from emotive_core.model.inference import Emotive
from emotive_core.unsupervised.pictures import save_fwl_over_time, save_iwe_panel
from emotive_core.unsupervised.score import score_window
from emotive_core.unsupervised.training import open_recording


def _f(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.3f}"


#: The generated page's last section; hand-written sections go between the commands and it.
PICTURES = "## Pictures"


def kept_sections(old: str) -> list[str]:
    """The hand-written sections of a page this script wrote (from its first `## ` heading up to
    `PICTURES`), kept when the page is regenerated; [] when there are none."""
    lines = old.splitlines()
    heads = [i for i, ln in enumerate(lines) if ln.startswith("## ")]
    if not heads or lines[heads[0]] == PICTURES or PICTURES not in lines:
        return []
    return lines[heads[0] : lines.index(PICTURES)]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("reports", nargs="+", type=Path)
    p.add_argument("--out", type=Path, required=True, help="markdown file to write")
    p.add_argument("--img", type=Path, required=True, help="folder for the PNGs")
    p.add_argument(
        "--sensor-size",
        action="append",
        default=[],
        metavar="NAME=HxW",
        help="sensor size of a recording without one in its file",
    )
    p.add_argument(
        "--name",
        action="append",
        default=[],
        metavar="STEM=LABEL",
        help="label of a recording in the table (default: its folder and file stem)",
    )
    args = p.parse_args(argv)
    labels = dict(s.partition("=")[::2] for s in args.name)
    torch.set_num_threads(1)
    sizes: dict[str, tuple[int, int]] = {}
    for k, _, v in (s.partition("=") for s in args.sensor_size):
        h, _, w = v.partition("x")
        sizes[k] = (int(h), int(w))
    reports = [json.loads(path.read_text()) for path in args.reports]
    rows, pics, passed = [], [], {"traj": 0, "lin": 0}
    for rep in reports:
        ((stem, r),) = rep["recordings"].items()
        name = labels.get(stem, f"{Path(r['path']).parent.name}_{stem}")
        m = r["median"]
        ok = m["after_model_trajectory_blurred"] > max(
            m["before_model_trajectory_blurred"], m["global_translation_blurred"]
        )
        ok_lin = m["after_model_linear_blurred"] > max(
            m["before_model_linear_blurred"], m["global_translation_blurred"]
        )
        passed["traj"] += ok
        passed["lin"] += ok_lin
        rows.append(
            f"| {name} | {r['size'][0]}x{r['size'][1]} | {r['held_back_windows']} | {rep['steps']} | "
            f"{_f(m['before_model_trajectory_blurred'])} | **{_f(m['after_model_trajectory_blurred'])}** | "
            f"{_f(m['before_model_linear_blurred'])} | {_f(m['after_model_linear_blurred'])} | "
            f"{_f(m['global_translation_blurred'])} | "
            f"{'yes' if ok else 'no'} / {'yes' if ok_lin else 'no'} | "
            f"{_f(m['before_model_trajectory_plain'])} / {_f(m['after_model_trajectory_plain'])} / "
            f"{_f(m['global_translation_plain'])} | "
            f"{_f(m['before_median_abs_log_mid'])} / {_f(m['after_median_abs_log_mid'])} |"
        )
        rec = open_recording(r["path"], sizes.get(stem))
        model = Emotive.from_checkpoint(rep["out"])
        t0 = rec.held_back[len(rec.held_back) // 2]
        s = score_window(model, rec.events, rec.size, t0, rep["window_us"], rec.scale, True, keep_images=True)
        images = {
            k: v for k, v in s.images.items() if k in ("zero", "model_trajectory", "global_translation")
        }
        save_iwe_panel(
            args.img / f"unlabelled_{name}_iwe.png",
            images,
            {k: f.blurred for k, f in s.fwl.items()},
            f"{name}, adapted, held-back window {t0 / 1e6:.2f} s",
        )
        ws = r["windows"]
        save_fwl_over_time(
            args.img / f"unlabelled_{name}_fwl.png",
            [w["t0_us"] / 1e6 for w in ws],
            {
                "before (trajectory)": [w["before_model_trajectory_blurred"] for w in ws],
                "after (trajectory)": [w["after_model_trajectory_blurred"] for w in ws],
                "after (flow at tau = 1)": [w["after_model_linear_blurred"] for w in ws],
                "global translation": [w["global_translation_blurred"] for w in ws],
            },
            f"{name}: held-back windows, blurred FWL",
        )
        pics.append(name)
    steps = " / ".join(str(n) for n in sorted({rep["steps"] for rep in reports}))
    augment = " / ".join(f"{a:g}" for a in sorted({float(rep.get("augment", 0.0)) for rep in reports}))
    text = [
        "# Label-free scores and self-supervised adaptation on real recordings",
        "",
        "Produced by `emotive-adapt` (one run per recording, the same settings for all: "
        f"{reports[0]['lr']:g} learning rate, "
        f"{steps} steps each (a fixed count: the load of a shared CPU does not change the result), "
        f"training windows flipped / transposed / time-reversed with probability {augment}, "
        "1 torch thread on a shared 2-core CPU) and `scripts/unlabelled_doc.py`. Each recording's last 30 % "
        "(by duration) is held back: never trained on, scored before and after in 100 ms windows. "
        "Flow-warp loss (FWL, Stoffregen et al. 2020): variance of the image of events warped to the window "
        "start over that of the unwarped events; blurred: both images blurred by a Gaussian of sigma 1 px; "
        "zero flow gives 1. *traj*: each event warped along its pixel's NURBS trajectory to its own time "
        "(`T(tau_e)`); *lin*: by the flow at tau = 1, linearly in time. Medians over the held-back windows.",
        "",
        "| recording | sensor | held-back windows | steps | before traj | after traj | "
        "before lin | after lin | "
        "global translation | after > before and > baseline (traj / lin) | "
        "plain FWL before / after / baseline | "
        "median abs ln M before / after |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"Criterion (after > before and > global translation, blurred, held-back median): trajectory warp "
        f"{passed['traj']} of {len(rows)} recordings, linear warp {passed['lin']} of {len(rows)}.",
        "",
        "Commands (one run per recording REC, sequentially; `--sensor-size` for the .mat files, which hold "
        "none; the two rosbag2 recordings exported first with `emotive-bag export-events BAG REC.npz`):",
        "",
        "```bash",
        "emotive-adapt --checkpoint emotive_core/weights/default.pt --data REC [--sensor-size HxW] \\",
        f"    --out out/adapt/NAME.pt --report out/adapt/NAME.json --steps {steps} --minutes 30 --threads 1"
        + ("" if augment == "0" else f" --augment {augment}"),
        "python scripts/unlabelled_doc.py out/adapt/*.json --out docs/unlabelled.md --img docs/img \\",
        "    --sensor-size seq_0001_e=180x240 ...",
        "```",
        "",
        *(kept_sections(args.out.read_text()) if args.out.exists() else []),
        PICTURES,
        "",
        "Per recording: the middle held-back window's images of warped events (events per pixel, white 0, "
        "black at the 99.5th percentile of the unwarped image; titles give the blurred FWL) for the unwarped "
        "events, the adapted model's trajectory warp and the global translation; and the blurred FWL of "
        "every held-back window (1 = zero flow).",
        "",
    ]
    for name in pics:
        text += [
            f"### {name}",
            "",
            f"![{name} images of warped events](img/unlabelled_{name}_iwe.png)",
            "",
            f"![{name} FWL over time](img/unlabelled_{name}_fwl.png)",
            "",
        ]
    with atomic_write(args.out) as tmp:
        tmp.write_text("\n".join(text))
    print(f"wrote {args.out} and {2 * len(pics)} pictures in {args.img}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
