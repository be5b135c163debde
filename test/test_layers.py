"""The data path runs one way: emotive_core (no ROS) <- msg_adapters (no model) <- emotive_stream (no
rclpy) <- emotive_ros. Every import statement of each package, lazy ones included, is read from its
source (ast) and checked against the packages that layer must not reach."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: package -> module prefixes it must never import
FORBIDDEN = {
    "emotive_core": ("rclpy", "rosbags", "mcap_ros2", "msg_adapters", "emotive_stream", "emotive_ros"),
    "msg_adapters": ("emotive_core.model", "emotive_core.train", "emotive_stream", "emotive_ros"),
    "emotive_stream": ("rclpy", "emotive_ros"),
}


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in `path` (relative imports resolved to absolute)."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = path.relative_to(ROOT).with_suffix("").parts[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(pkg[: len(pkg) - node.level + 1]) if node.level else ""
            mod = ".".join(p for p in (base, node.module or "") if p)
            out += [(node.lineno, f"{mod}.{a.name}" if node.module is None else mod) for a in node.names]
    return out


def _hits(mod: str, prefixes: tuple[str, ...]) -> bool:
    return any(mod == p or mod.startswith(p + ".") for p in prefixes)


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_import_crosses_a_layer_backwards(package: str) -> None:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, package
    bad = [
        f"{f.relative_to(ROOT)}:{line} imports {mod}"
        for f in files
        for line, mod in imports(f)
        if _hits(mod, FORBIDDEN[package])
    ]
    assert not bad, "\n".join(bad)


def test_the_checker_sees_lazy_and_relative_imports() -> None:
    """The reader itself: an import inside a function and a relative one are both found."""
    src = ROOT / "emotive_core" / "_layer_probe.py"
    src.write_text("def f():\n    import rclpy\n\nfrom .model import emotive\n")
    try:
        found = [m for _, m in imports(src)]
    finally:
        src.unlink()
    assert sorted(found) == ["emotive_core.model", "rclpy"]
