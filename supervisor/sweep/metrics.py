"""What a sweep measures in each run: metrics read from the run's ``summary.json`` data.

Rules of this file: every metric name a sweep file may list is resolved here, and only
from the run's summary (:func:`supervisor.outputs.summary_dict`), never from the trace or
the wall clock — so a metric is a pure function of the scenario and its seed, and a row of
``runs.csv`` is the same whichever machine or engine ran it.

Theory of operation
-------------------
A metric is either

* a **summary path** — a dotted key path into the summary (:mod:`.keypath`):
  ``localisation.converged_at_s``, ``final.box.x``, ``objects.box.position_error_m``,
  ``network.dropped``, ``stop_reason``; or
* a **derived metric** — a name without dots from :data:`DERIVED`, computed from several
  summary entries (``reached_target`` is ``stop_reason == "at_target"``).

``wall_time_s`` is refused: it depends on the machine, and lives in ``timings.csv``.

A value is a bool, a number, a string or missing (``None``: the summary has no such entry,
or has ``null`` there — ``converged_at_s`` of a run whose localisation never completed).
How a metric is aggregated follows from its values (:func:`kind_of`): all bool —
``boolean`` (a proportion); all numbers — ``numeric`` (mean, std); anything else —
``text`` (in ``runs.csv`` only).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

from supervisor.sweep import keypath

__all__ = ["DERIVED", "MACHINE_DEPENDENT", "kind_of", "metric_problem", "value"]

MACHINE_DEPENDENT = ("wall_time_s",)


def _stop_is(reason: str) -> Callable[[dict], Any]:
    def f(s: dict) -> Any:
        sr = s.get("stop_reason")
        return None if sr is None else sr == reason

    return f


def _localisation_complete(s: dict) -> bool | None:
    loc = s.get("localisation") or {}
    correct, total = loc.get("cells_correct"), loc.get("cells_total")
    if correct is None or total is None:
        return None
    return correct == total


def _worst(field: str, absolute: bool) -> Callable[[dict], float | None]:
    def f(s: dict) -> float | None:
        vals = [
            o.get(field)
            for o in (s.get("objects") or {}).values()
            if isinstance(o, dict) and isinstance(o.get(field), (int, float))
        ]
        if not vals:
            return None
        return max(abs(v) for v in vals) if absolute else max(vals)

    return f


def _time_to_target(s: dict) -> float | None:
    return s.get("sim_time_s") if s.get("stop_reason") == "at_target" else None


#: name -> (meaning, function of the summary dict)
DERIVED: dict[str, tuple[str, Callable[[dict], Any]]] = {
    "reached_target": (
        'every object reached its target: stop_reason == "at_target"',
        _stop_is("at_target"),
    ),
    "localisation_complete": (
        "every cell localised correctly: localisation.cells_correct == cells_total",
        _localisation_complete,
    ),
    "tipped_off": ('an object tipped off: stop_reason == "tipped_off"', _stop_is("tipped_off")),
    "left_array": ('an object left the array: stop_reason == "left_array"', _stop_is("left_array")),
    "position_error_m": (
        "largest final distance of an object's CM from its target, m",
        _worst("position_error_m", absolute=False),
    ),
    "theta_error_rad": (
        "largest final |orientation error| of an object, rad",
        _worst("theta_error_rad", absolute=True),
    ),
    "time_to_target_s": (
        "simulated time at which every object was at its target (missing if never)",
        _time_to_target,
    ),
}


def metric_problem(name: Any, object_names: Iterable[str] = ()) -> str | None:
    """Why ``name`` is not a usable metric, or None. ``object_names``: the base scenario's
    objects, to catch ``final.bx.x`` for an object called ``box``."""
    if not isinstance(name, str):
        return f"must be a metric name (a string), got {name!r}"
    if name in DERIVED:
        return None
    try:
        parts = keypath.parse(name)
    except keypath.KeyPathError as exc:
        return str(exc)
    if parts[0] in MACHINE_DEPENDENT:
        return f"{name!r} depends on the machine; per-run wall times are in timings.csv"
    if len(parts) == 1 and parts[0] in (
        "final",
        "objects",
        "object_status",
        "network",
        "localisation",
    ):
        return f"{name!r} is a table of the summary; name one of its entries ({name}.<key>)"
    objs = list(object_names)
    tables = ("final", "objects", "object_status")
    if objs and len(parts) > 1 and parts[0] in tables and parts[1] not in objs:
        return (
            f"{parts[0]}.{parts[1]}: the scenario has no object {parts[1]!r} "
            f"(its objects: {', '.join(objs)})"
        )
    return None


def value(summary: dict, name: str) -> Any:
    """The metric ``name`` of one run (None if missing). Non-finite floats are missing."""
    if name in DERIVED:
        v = DERIVED[name][1](summary)
    else:
        v = keypath.lookup(summary, name)
        if v is keypath.MISSING:
            v = None
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (dict, list)):
        return None  # a table is not a value
    return v


def kind_of(values: Iterable[Any]) -> str:
    """``boolean`` | ``numeric`` | ``text`` for the non-missing values of one metric."""
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return "boolean"
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return "numeric"
    return "text"
