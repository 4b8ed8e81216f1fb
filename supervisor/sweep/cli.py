"""``mdms sweep SWEEP.toml [--engine joblib|dask] [--scheduler ADDR] [--jobs N] [--out DIR]
[--keep-runs] [--retry-failed] [--dry-run] [--quiet]`` — run a sweep from the command line.

Theory of operation: :func:`add_parser` declares the arguments (``supervisor.cli`` calls
it), :func:`main` is the handler. A bad sweep file raises
:class:`~supervisor.sweep.spec.SweepError` (a ``UserError``), which ``supervisor.cli``
prints as one line per problem with exit code 2, no traceback. ``--dry-run`` validates the
file and every resolved scenario and prints the plan without running anything. Otherwise
:func:`supervisor.sweep.driver.run` runs it and one line says what happened. Exit codes:
0 — every planned run is done (failed runs are rows with their status, not a failure of
the sweep); 130 — interrupted (the folder is consistent; the same command resumes);
1 — the engine itself failed before the sweep was done (resumable too).
"""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    """Add the ``sweep`` sub-command to ``mdms``'s sub-parsers."""
    sw = sub.add_parser(
        "sweep",
        help="run many scenarios: parameter sweeps and Monte Carlo (joblib locally, or Dask)",
    )
    sw.add_argument("sweep", help="sweep TOML file (see docs/sweeps.md)")
    sw.add_argument(
        "--engine",
        choices=("joblib", "dask"),
        default="joblib",
        help="joblib: local process pool (default); dask: a Dask cluster",
    )
    sw.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="Dask scheduler address (tcp://host:8786); default: start a LocalCluster",
    )
    sw.add_argument(
        "--jobs", type=int, help="worker processes of the local pool (default: every core)"
    )
    sw.add_argument("--out", help="output folder (default: mdms-out/sweeps/<name>/)")
    sw.add_argument(
        "--keep-runs",
        action="store_true",
        help="keep every run's own folder in runs/ (default: off)",
    )
    sw.add_argument(
        "--retry-failed",
        action="store_true",
        help="run again the runs that ended in error or timeout in an earlier invocation (default: off)",
    )
    sw.add_argument(
        "--dry-run",
        action="store_true",
        help="validate and list the plan; run nothing (default: off)",
    )
    sw.add_argument(
        "--quiet", action="store_true", help="no progress bar and no summary line (default: off)"
    )


def _plan_text(plan) -> str:
    from supervisor.sweep.plan import format_value

    sw = plan.sweep
    lines = [
        f"{sw.name}: {len(plan.points)} points x {len(sw.spec.seed_indices())} seeds = "
        f"{len(plan.runs)} runs ({sw.spec.combine}); metrics: {', '.join(sw.spec.metrics)}"
    ]
    for a, vals in zip(sw.axes, zip(*(p.values for p in plan.points), strict=False), strict=False):
        shown = list(dict.fromkeys(format_value(v) for v in vals))
        lines.append(
            f"  {a.column} ({a.key}): {', '.join(shown[:12])}{' ...' if len(shown) > 12 else ''}"
        )
    return "\n".join(lines)


def main(args) -> int:
    from supervisor.errors import UserError
    from supervisor.sweep.driver import default_out, run
    from supervisor.sweep.plan import make_plan
    from supervisor.sweep.spec import load_sweep

    jobs = getattr(args, "jobs", None)
    if jobs is not None and jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {jobs}")
    if getattr(args, "scheduler", None) and args.engine != "dask":
        raise UserError("--scheduler is for --engine dask")
    sweep = load_sweep(args.sweep)
    quiet = bool(getattr(args, "quiet", False))
    if getattr(args, "dry_run", False):
        print(_plan_text(make_plan(sweep)))
        return 0
    out = Path(args.out) if getattr(args, "out", None) else default_out(sweep)
    result = run(
        sweep,
        out=out,
        engine=args.engine,
        jobs=jobs,
        scheduler=getattr(args, "scheduler", None),
        keep_runs=bool(getattr(args, "keep_runs", False)),
        retry_failed=bool(getattr(args, "retry_failed", False)),
        progress=not quiet,
    )
    for w in result.warnings:
        print(f"mdms sweep: warning: {w}", file=sys.stderr)
    t = result.totals
    if not quiet or result.status != "complete":
        statuses = ", ".join(f"{k} {v}" for k, v in t["by_status"].items()) or "none"
        print(
            f"{result.name}: {result.status}: {t['done']}/{t['planned']} runs done "
            f"({t['ran_now']} now, {t['from_journal']} from earlier; {statuses}) -> {out}/",
            file=sys.stdout if result.status == "complete" else sys.stderr,
        )
    if result.status == "interrupted":
        return 130
    if result.status != "complete":
        if result.message:
            print(
                f"mdms sweep: {result.message}; run the same command again to resume",
                file=sys.stderr,
            )
        return 1
    return 0
