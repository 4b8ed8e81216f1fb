"""``mdms validate SCENARIO.toml``: check a scenario file and report every problem.

Theory of operation: :func:`supervisor.scenario.validate_file` collects every problem of the
file (TOML syntax, types, ranges, unknown keys with a suggestion, physical nonsense, checks
across sections) as one line each, ``key.path[0].sub: what is wrong``. This handler prints
them on stdout, one per line, and returns exit code 2; a valid file prints ``ok: <name>``
and returns 0. It never raises for a bad file, so no traceback is ever printed.
"""

from __future__ import annotations

import sys
from pathlib import Path

from supervisor.scenario import validate_file


def main(args) -> int:
    path = Path(args.scenario)
    problems = validate_file(path)
    if problems:
        for line in problems:
            print(line)
        n = len(problems)
        print(f"mdms validate: {path}: {n} problem{'s' if n != 1 else ''}", file=sys.stderr)
        return 2
    print(f"ok: {path.stem}")
    return 0
