"""``mdms validate SCENARIO.toml [--strict]``: check a scenario file and report every problem.

Theory of operation: :func:`supervisor.scenario.validate_file` collects every problem of the
file (TOML syntax, types, ranges, unknown keys with a suggestion, physical nonsense, checks
across sections) as one line each, ``key.path[0].sub: what is wrong``. For a file that
passes, the firmware of an emulated run is imported the way ``mdms run`` imports it (the
scenario's folder importable) and checked (``firmware.api.load_firmware``: the module
imports, the class is a ``CellFirmware``, no ``async def`` handler) — a problem naming
``cell.firmware`` (:func:`supervisor.scenario.firmware_problems`, part of ``check_file``). Problems go to stdout, one per line, with exit code 2. Then the
scenario's warnings (``Scenario.warnings``: faults that do nothing, keys the run does not
use) go to stderr as ``warning: key.path: why``; they do not fail the file unless
``--strict`` (exit 2). A valid file prints ``ok: <name>`` and returns 0. It never raises for
a bad file, so no traceback is ever printed.
"""

from __future__ import annotations

import sys
from pathlib import Path

from supervisor.scenario import check_file


def main(args) -> int:
    path = Path(args.scenario)
    scenario, problems = check_file(path)
    warnings = scenario.warnings() if not problems and scenario is not None else []
    for line in warnings:
        print(f"warning: {line}", file=sys.stderr)
    if getattr(args, "strict", False):
        problems = problems + [f"{w} (a warning; --strict)" for w in warnings]
    if problems:
        for line in problems:
            print(line)
        n = len(problems)
        print(f"mdms validate: {path}: {n} problem{'s' if n != 1 else ''}", file=sys.stderr)
        return 2
    print(f"ok: {path.stem}")
    return 0
