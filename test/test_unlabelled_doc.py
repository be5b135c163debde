"""scripts/unlabelled_doc.py keeps the hand-written sections of the page it regenerates."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _script():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("unlabelled_doc", ROOT / "scripts" / "unlabelled_doc.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_hand_written_sections_between_commands_and_pictures_are_kept() -> None:
    doc = _script()
    page = (ROOT / "docs" / "unlabelled.md").read_text()
    kept = doc.kept_sections(page)
    assert kept[0].startswith("## Reading the table") and doc.PICTURES not in kept
    assert any(ln.startswith("## 600 steps") for ln in kept)
    assert "\n".join(kept) in page and "### evbench_seq_0001_e" not in "\n".join(kept)
    generated = "# T\n\ntable\n\n" + doc.PICTURES + "\n\n### a\n"
    assert doc.kept_sections(generated) == []  # a page with only the script's own sections
    assert doc.kept_sections("# T\n\n## Notes\n\nx\n") == []  # not a page of this script
