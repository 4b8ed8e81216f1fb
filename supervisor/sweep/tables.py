"""The tables of a sweep's folder: ``runs.csv``, ``aggregate.csv``, ``timings.csv``.

Rules of this file: every row and every byte of the three tables is decided here, from the
plan and the journal's records alone. ``runs.csv`` and ``aggregate.csv`` hold nothing that
depends on the machine, the engine, the number of workers or the order runs finished in:
rows follow the plan's order, numbers follow :func:`~.plan.format_value`'s fixed rules,
lines end in ``\\n``. Whatever depends on the machine (wall and CPU times, which worker)
goes to ``timings.csv`` only.

Theory of operation
-------------------
:func:`run_rows` makes one plain record (a dict) per *finished* planned run — ``run`` (its
number in plan order), ``run_id``, ``point``, the axis values under the axis names,
``seed_index``, ``seed``, ``status``, ``message``, every metric, ``trace_sha256`` — with
Python values (what :func:`supervisor.sweep.run` returns). Runs that have not finished
(an interrupted sweep) have no row; ``sweep.json`` counts them.

:func:`aggregate_rows` groups the rows by point and summarises each metric there with
:func:`.stats.summarise`: one row per point and metric with ``n_runs`` (finished runs at
the point), ``n`` (runs with a value), ``n_missing``, ``mean`` (the proportion, for a
boolean metric), ``std``, ``ci_low``, ``ci_high`` (95 %). A metric's kind —
numeric, boolean or text — is decided once over all rows (:func:`.metrics.kind_of`);
text metrics are not aggregated.

:func:`csv_bytes` renders records under a header with :func:`~.plan.format_value`.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from typing import Any

from supervisor.sweep import metrics as metric_values
from supervisor.sweep import stats
from supervisor.sweep.journal import Record
from supervisor.sweep.plan import Plan, PlannedRun, format_value

__all__ = [
    "aggregate_columns",
    "aggregate_rows",
    "csv_bytes",
    "metric_kinds",
    "run_columns",
    "run_rows",
    "timing_columns",
    "timing_rows",
]


def _identity(plan: Plan, r: PlannedRun) -> dict[str, Any]:
    """The columns that say which run a row is: number, id, point, axis values, seed index."""
    row: dict[str, Any] = {"run": r.index, "run_id": r.run_id, "point": r.point}
    row.update(zip(plan.columns, r.values, strict=True))
    row["seed_index"] = r.seed_index
    return row


def run_columns(plan: Plan) -> list[str]:
    return [
        "run",
        "run_id",
        "point",
        *plan.columns,
        "seed_index",
        "seed",
        "status",
        "message",
        *plan.sweep.spec.metrics,
        "trace_sha256",
    ]


def run_rows(plan: Plan, records: Mapping[str, Record]) -> list[dict[str, Any]]:
    """One record per finished planned run, in plan order."""
    names = plan.sweep.spec.metrics
    rows = []
    for r in plan.runs:
        rec = records.get(r.run_hash)
        if rec is None:
            continue
        row = _identity(plan, r)
        row.update(seed=r.seed, status=rec.status, message=rec.message)
        s = rec.summary
        for m in names:
            row[m] = metric_values.value(s, m) if s is not None else None
        row["trace_sha256"] = s.get("trace_sha256") if s is not None else None
        rows.append(row)
    return rows


def metric_kinds(plan: Plan, rows: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    return {m: metric_values.kind_of(r[m] for r in rows) for m in plan.sweep.spec.metrics}


def aggregate_columns(plan: Plan) -> list[str]:
    return [
        "point",
        *plan.columns,
        "metric",
        "kind",
        "n_runs",
        "n",
        "n_missing",
        "mean",
        "std",
        "ci_low",
        "ci_high",
    ]


def aggregate_rows(plan: Plan, rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per point (plan order) and metric (file order): n, mean, std, 95 % interval."""
    kinds = metric_kinds(plan, rows)
    by_point: dict[int, list[Mapping[str, Any]]] = {}
    for row in rows:
        by_point.setdefault(row["point"], []).append(row)
    out = []
    for p in plan.points:
        got = by_point.get(p.index)
        if not got:
            continue
        for m in plan.sweep.spec.metrics:
            s = stats.summarise(kinds[m], [r[m] for r in got])
            if s is None:
                continue
            row: dict[str, Any] = {"point": p.index}
            row.update(zip(plan.columns, p.values, strict=True))
            row.update(
                metric=m,
                kind=s.kind,
                n_runs=len(got),
                n=s.n,
                n_missing=s.n_missing,
                mean=s.mean,
                std=s.std,
                ci_low=s.ci_low,
                ci_high=s.ci_high,
            )
            out.append(row)
    return out


def timing_columns(plan: Plan) -> list[str]:
    return [
        "run",
        "run_id",
        "point",
        *plan.columns,
        "seed_index",
        "status",
        "wall_s",
        "cpu_s",
        "worker",
    ]


def timing_rows(plan: Plan, records: Mapping[str, Record]) -> list[dict[str, Any]]:
    out = []
    for r in plan.runs:
        rec = records.get(r.run_hash)
        if rec is None:
            continue
        row = _identity(plan, r)
        row.update(status=rec.status, wall_s=rec.wall_s, cpu_s=rec.cpu_s, worker=rec.worker)
        out.append(row)
    return out


def csv_bytes(columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> bytes:
    """The CSV text of ``rows`` under ``columns`` (fixed value formatting, ``\\n`` endings)."""
    buf = io.StringIO(newline="")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([format_value(row.get(c)) for c in columns])
    return buf.getvalue().encode("utf-8")
