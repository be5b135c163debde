"""`emotive-generate`: write a synthetic dataset in the CarlaEvent3D layout.

    emotive-generate OUT_DIR --sequences 60 --samples-per-seq 20 --height 96 --width 128 --seed 0
    emotive-generate OUT_DIR --family mix --noise sensor --sensor-size random   # sensor-like data

--family driving | layered | mix (families.py), --noise condition | sensor (per-sequence sensor
noise and event rate, sensor.py), --sensor-size fixed (--height x --width) | random (240 x 180 to
1280 x 720 per sequence).

Sequence i uses condition `conditions[i % len(conditions)]` and the seed
`SeedSequence([seed, i])`, so a sequence does not depend on how many others are made.
Each sequence folder is written atomically; an existing complete folder written with the
same settings is kept (an interrupted run resumes), a different one is refused unless
--overwrite. splits.yaml (60 / 20 / 20 % by sequence) is written last.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from emotive_core.data.carla import split_sequences, write_sequence, write_splits
from emotive_core.data.families import FAMILIES, NOISE_MODES, SENSOR_SIZE_MODES, make_sequence
from emotive_core.data.sample import DatasetError
from emotive_core.data.synthetic import CONDITION_NAMES, SceneConfig, get_condition
from emotive_core.errors import EmotiveError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="emotive-generate", description=__doc__.split("\n\n")[0])
    p.add_argument("out_dir", type=Path, help="dataset folder to write")
    p.add_argument("--sequences", type=int, default=60, help="number of sequences (default 60)")
    p.add_argument("--samples-per-seq", type=int, default=20, help="samples per sequence (default 20)")
    p.add_argument(
        "--height",
        type=int,
        default=96,
        help="image height in pixels (default 96; the paper's CarlaEvent3D: 320)",
    )
    p.add_argument(
        "--width",
        type=int,
        default=128,
        help="image width in pixels (default 128; the paper's CarlaEvent3D: 960)",
    )
    p.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    p.add_argument(
        "--conditions",
        default=",".join(CONDITION_NAMES),
        help=f"comma-separated conditions, cycled over sequences (default {','.join(CONDITION_NAMES)})",
    )
    p.add_argument(
        "--window-us", type=int, default=100_000, help="window length in us (default 100000, as in the paper)"
    )
    p.add_argument("--render-hz", type=float, default=1000.0, help="internal render rate (default 1000 Hz)")
    p.add_argument("--hfov-deg", type=float, default=90.0, help="horizontal field of view (default 90)")
    p.add_argument("--family", choices=FAMILIES, default="driving",
                   help="scene family: driving, layered (textured planes), mix (alternating)")
    p.add_argument("--noise", choices=NOISE_MODES, default="condition",
                   help="event noise: condition (per driving condition) or sensor (drawn per sequence)")
    p.add_argument("--sensor-size", choices=SENSOR_SIZE_MODES, default="fixed",
                   help="fixed (--height x --width) or random (240x180 to 1280x720 per sequence)")
    p.add_argument("--overwrite", action="store_true", help="replace sequences written with other settings")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _settings(args: argparse.Namespace, conditions: list[str]) -> dict[str, object]:
    return {
        "seed": args.seed,
        "sequences": args.sequences,
        "samples_per_seq": args.samples_per_seq,
        "height": args.height,
        "width": args.width,
        "window_us": args.window_us,
        "render_hz": args.render_hz,
        "hfov_deg": args.hfov_deg,
        "conditions": conditions,
        "family": args.family,
        "noise": args.noise,
        "sensor_size": args.sensor_size,
    }

#: generator settings added after the first datasets were written, with the value they had then
_LATER_KEYS = {"family": "driving", "noise": "condition", "sensor_size": "fixed"}


def _existing_matches(folder: Path, seed: int, index: int, settings: dict[str, object]) -> bool:
    meta_path = folder / "metadata.yaml"
    if not meta_path.is_file():
        return False
    try:
        meta = yaml.safe_load(meta_path.read_text())
    except yaml.YAMLError:
        return False
    gen = meta.get("generator", {}) if isinstance(meta, dict) else {}
    keys = ("height", "width", "window_us", "render_hz", "hfov_deg")
    return (
        gen.get("seed") == seed
        and gen.get("index") == index
        and gen.get("samples_per_seq") == settings["samples_per_seq"]
        and all(gen.get(k) == settings[k] for k in keys)
        and all(gen.get(k, old) == settings[k] for k, old in _LATER_KEYS.items())
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
        if not conditions:
            raise DatasetError("--conditions: give at least one condition")
        for c in conditions:
            get_condition(c)
        if args.sequences < 1 or args.samples_per_seq < 1:
            raise DatasetError(
                "--sequences and --samples-per-seq must be >= 1, "
                f"got {args.sequences}, {args.samples_per_seq}"
            )
        config = SceneConfig(
            height=args.height,
            width=args.width,
            window_us=args.window_us,
            render_hz=args.render_hz,
            hfov_deg=args.hfov_deg,
        )
        settings = _settings(args, conditions)
        out: Path = args.out_dir
        out.mkdir(parents=True, exist_ok=True)
        names = [f"seq_{i:04d}" for i in range(args.sequences)]
        start = time.perf_counter()
        made = 0
        for i in tqdm(range(args.sequences), desc="sequences", unit="seq", disable=args.quiet):
            folder = out / names[i]
            if folder.exists():
                if _existing_matches(folder, args.seed, i, settings):
                    continue
                if not args.overwrite:
                    raise DatasetError(
                        f"{folder}: exists with other settings; pass --overwrite to replace it"
                    )
            seq = make_sequence(
                args.family,
                config,
                conditions[i % len(conditions)],
                args.samples_per_seq,
                np.random.SeedSequence([args.seed, i]),
                names[i],
                i,
                noise=args.noise,
                sensor_size=args.sensor_size,
            )
            seq.metadata["generator"] = {**settings, "index": i}
            write_sequence(out, seq)
            made += 1
        elapsed = time.perf_counter() - start
        write_splits(out, split_sequences(names), settings)
        n_samples = made * args.samples_per_seq
        rate = n_samples / elapsed if elapsed > 0 else float("inf")
        print(
            f"wrote {made} sequences ({n_samples} samples) to {out} in {elapsed:.1f} s "
            f"({rate:.2f} samples/s); {args.sequences - made} kept",
            file=sys.stderr,
        )
    except EmotiveError as err:
        print(f"emotive-generate: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
