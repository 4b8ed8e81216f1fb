"""docs/architecture.md stays true: every file it names exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_file_the_architecture_page_names_exists():
    text = (ROOT / "docs" / "architecture.md").read_text()
    names = set(re.findall(r"`([\w./]+\.py)`", text))
    assert len(names) > 40
    assert "tests/golden/digests.json" in text
    tracked = {p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*") if ".venv" not in p.parts}
    missing = []
    for name in sorted(names):
        # a path from the repository root, or the rest of a path whose folder the row gave
        ok = name in tracked or any(t.endswith("/" + name) for t in tracked)
        if not ok:
            missing.append(name)
    assert not missing, f"docs/architecture.md names files that do not exist: {missing}"
