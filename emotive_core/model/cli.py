"""`emotive-model`: parameter counts of the bundled configs, and a checkpoint summary."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from emotive_core.errors import EmotiveError

PARAM_CONFIGS = ("emotive", "uniform", "spatial", "eraft_reference")
PAPER_PARAMS_M = {"emotive": 5.61, "uniform": 5.67, "eraft_reference": 5.04}  # table 1 (E-RAFT row)


def _params(_: argparse.Namespace) -> int:
    from emotive_core.model.config import load_config
    from emotive_core.model.emotive import EmotiveNet, count_parameters

    print(f"{'config':<18}{'variant':<10}{'params':>12}{'M':>8}{'paper M':>9}")
    for name in PARAM_CONFIGS:
        cfg = load_config(name)
        n = count_parameters(EmotiveNet(cfg))
        paper = PAPER_PARAMS_M.get(name)
        print(
            f"{name:<18}{cfg.variant:<10}{n:>12,}{n / 1e6:>8.3f}{'' if paper is None else f'{paper:.2f}':>9}"
        )
    return 0


def _info(args: argparse.Namespace) -> int:
    from emotive_core.model.emotive import count_parameters
    from emotive_core.model.inference import load_checkpoint

    net, data = load_checkpoint(args.checkpoint)
    print(f"checkpoint      {args.checkpoint}")
    print(f"format_version  {data['format_version']}")
    print(f"package_version {data['package_version']}")
    print(f"parameters      {count_parameters(net):,}")
    for key, value in net.cfg.to_dict().items():  # stored config, legacy fields filled
        print(f"config.{key:<16} {value}")
    for key, value in (data.get("extra") or {}).items():
        print(f"extra.{key:<17} {value}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `emotive-model` console script."""
    parser = argparse.ArgumentParser(prog="emotive-model", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser(
        "params", help="parameter count per variant at the paper config and the E-RAFT-sized reference"
    ).set_defaults(func=_params)
    p_info = sub.add_parser("info", help="summarise a checkpoint")
    p_info.add_argument("checkpoint")
    p_info.set_defaults(func=_info)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except EmotiveError as exc:
        print(f"emotive-model: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
