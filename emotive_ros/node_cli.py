"""`emotive_node` / `ros2 run emotive_ros emotive_node`: the checks that must run before rclpy loads.

`--help` prints the node's settings (`emotive_stream.settings`) and exits 0 (no ROS start-up). A
`RMW_IMPLEMENTATION` whose library is not installed would make rcl exit the process with code 102
while rclpy is imported; it is refused here with one line instead (rc 1). Then `emotive_ros.node.run`
spins the node.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from emotive_stream import settings

__all__ = ["main", "missing_rmw"]


def _library_dirs() -> list[Path]:
    dirs = [Path(p) / "lib" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    dirs += [Path(p) for p in os.environ.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p]
    dirs.append(Path(sys.prefix) / "lib")
    return dirs


def missing_rmw(env: dict[str, str] | None = None) -> str:
    """'' when `RMW_IMPLEMENTATION` is unset or its library is found, else the one-line reason."""
    name = (env if env is not None else os.environ).get("RMW_IMPLEMENTATION", "")
    if not name:
        return ""
    dirs = _library_dirs()
    if any((d / f"lib{name}.so").is_file() for d in dirs):
        return ""
    found = sorted({p.name[3:-3] for d in dirs if d.is_dir() for p in d.glob("librmw_*_cpp.so")})
    found = [f for f in found if not f.endswith("_shared_cpp")]
    return (
        f"RMW_IMPLEMENTATION={name} is not installed here (lib{name}.so not found; installed: "
        f"{', '.join(found) or 'none'}); unset RMW_IMPLEMENTATION or install it "
        f"(apt: ros-jazzy-{name.replace('_', '-')})"
    )


def main(args: list[str] | None = None) -> int:
    """Console entry point; `args` defaults to `sys.argv` (ROS arguments after `--ros-args`)."""
    argv = list(sys.argv if args is None else args)
    own = argv[1 : argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if "-h" in own or "--help" in own:
        print(settings.help_text(Path(argv[0]).name if argv else "emotive_node"))
        return 0
    reason = missing_rmw()
    if reason:
        print(f"emotive_node: {reason}", file=sys.stderr)
        return 1
    from emotive_ros.node import run

    return run(argv)


if __name__ == "__main__":
    raise SystemExit(main())
