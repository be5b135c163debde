"""Table and bar chart of label-free scores on real recordings, several models side by side.

    python scripts/real_recordings_figure.py --run previous=out/real_prev --run default=out/real_new \
        --out docs/img/default_model_real.png

Each `--run NAME=DIR` is a folder of `emotive-eval --unlabelled ... --out DIR/REC` outputs (one
`DIR/REC/unlabelled.json` per recording). Prints a markdown table of the median blurred flow-warp loss
(FWL; trajectory warp / linear warp) per recording and model, with zero flow (1 by definition) and the
global-translation baseline of the first run; draws the trajectory-warp medians as grouped bars.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def read_run(folder: Path) -> dict[str, dict[str, float]]:
    """{recording: median scores} of every `REC/unlabelled.json` under `folder`."""
    out: dict[str, dict[str, float]] = {}
    for path in sorted(folder.glob("*/unlabelled.json")):
        for rec, body in json.loads(path.read_text())["recordings"].items():
            out[rec] = body["median"]
    if not out:
        raise SystemExit(f"real_recordings_figure: no */unlabelled.json under {folder}")
    return out


def table(runs: dict[str, dict[str, dict[str, float]]]) -> str:
    """Markdown: one row per recording, trajectory / linear medians per model, then the baseline."""
    names = list(runs)
    recs = list(runs[names[0]])
    head = "| recording | windows | " + " | ".join(names) + " | global translation | zero flow |"
    lines = [head, "|" + "---|" * (len(names) + 4)]
    for rec in recs:
        first = runs[names[0]][rec]
        cells = [
            f"{runs[n][rec]['model_trajectory_blurred']:.3f} / {runs[n][rec]['model_linear_blurred']:.3f}"
            if rec in runs[n] else "-"
            for n in names
        ]
        lines.append(
            f"| {rec} | {first['windows']:.0f} | " + " | ".join(cells)
            + f" | {first['global_translation_blurred']:.3f} | 1.000 |"
        )
    return "\n".join(lines)


def figure(runs: dict[str, dict[str, dict[str, float]]], out: Path) -> None:
    """Grouped bars: blurred FWL (trajectory warp) per recording and model, the baseline hatched."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(runs)
    recs = list(runs[names[0]])
    groups = [*names, "global translation"]
    width = 0.8 / len(groups)
    x = np.arange(len(recs))
    fig, ax = plt.subplots(figsize=(1.3 * len(recs) + 2, 3.6))
    for k, g in enumerate(groups):
        if g == "global translation":
            vals = [runs[names[0]][r]["global_translation_blurred"] for r in recs]
            ax.bar(x + k * width, vals, width, label=g, color="0.8", hatch="//", edgecolor="0.4")
        else:
            vals = [runs[g].get(r, {}).get("model_trajectory_blurred", np.nan) for r in recs]
            ax.bar(x + k * width, vals, width, label=f"{g} (trajectory warp)")
    ax.axhline(1.0, color="k", lw=1, ls="--", label="zero flow (1)")
    ax.set_xticks(x + 0.4 - width / 2, recs, rotation=20, ha="right")
    ax.set_ylabel("blurred flow-warp loss (median of windows)")
    ax.set_title("real recordings: higher = the motion explains the events better")
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", action="append", required=True, metavar="NAME=DIR")
    ap.add_argument("--out", type=Path, default=None, help="PNG to write (default: table only)")
    args = ap.parse_args(argv)
    runs = {}
    for spec in args.run:
        name, _, folder = spec.partition("=")
        runs[name] = read_run(Path(folder))
    print(table(runs))
    if args.out is not None:
        figure(runs, args.out)
        print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
