"""Regenerate tests/golden/digests.json: ``.venv/bin/python tests/golden/update.py``.

Prints every case whose digest changed. Commit the table together with the change that
moved it, and say in the commit message why each digest moved.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from golden.cases import TABLE, cases, load_table, run_case


def main() -> None:
    old = load_table() if TABLE.exists() else {}
    new = {}
    for case in cases():
        new[case.key] = run_case(case)
        was = old.get(case.key, {}).get("trace_sha256")
        mark = "" if was == new[case.key]["trace_sha256"] else "  CHANGED" if was else "  new"
        print(f"{case.key:<44} {new[case.key]['trace_sha256'][:16]}{mark}", flush=True)
    doc = {
        "about": "trace_sha256 of every golden case (tests/golden/cases.py); regenerate with "
        "`python tests/golden/update.py` and say in the commit message why a digest moved",
        "cases": new,
    }
    TABLE.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
