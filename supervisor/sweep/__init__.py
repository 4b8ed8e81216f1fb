"""``mdms sweep``: many runs of one scenario — parameter sweeps and Monte Carlo — on joblib
locally or on a Dask cluster, deterministic, resumable, summarised.

Theory of operation
-------------------
A sweep file (:mod:`.spec`) names a base scenario, axes (dotted scenario key paths with
their values, combined as a grid or sampled), seeds per point and the metrics to collect.
:mod:`.plan` resolves it into runs — each a resolved, validated scenario with a seed
derived from the sweep seed and the run's key — :mod:`.engines` carries them to worker
processes where :mod:`.runner` runs each one, :mod:`.journal` records every finished run
the moment it returns, and :mod:`.tables`, :mod:`.stats` and :mod:`.plots` render the
sweep's folder from the journal (:mod:`.driver` sequences all of this; :mod:`.cli` is the
command). The determinism rule (docs/architecture.md) holds for the whole sweep: ``runs.csv`` and
``aggregate.csv`` are byte-identical whatever the engine and the number of workers.

Python API::

    from supervisor import sweep
    result = sweep.run("scenarios/sweeps/localisation_vs_drop.toml", jobs=2)
    for row in result.aggregate:
        print(row["drop p"], row["metric"], row["mean"], row["ci_low"], row["ci_high"])

Public names are re-exported lazily, so importing the package costs nothing.
"""

from __future__ import annotations

from supervisor._lazy import lazy_exports

_EXPORTS = {
    "run": "supervisor.sweep.driver",
    "SweepResult": "supervisor.sweep.driver",
    "write_folder": "supervisor.sweep.driver",
    "Sweep": "supervisor.sweep.spec",
    "SweepError": "supervisor.sweep.spec",
    "load_sweep": "supervisor.sweep.spec",
    "loads_sweep": "supervisor.sweep.spec",
    "parse_sweep": "supervisor.sweep.spec",
    "Plan": "supervisor.sweep.plan",
    "make_plan": "supervisor.sweep.plan",
    "derive_seed": "supervisor.sweep.plan",
    "run_key": "supervisor.sweep.plan",
    "DERIVED": "supervisor.sweep.metrics",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_exports(__name__, _EXPORTS)


def __dir__() -> list[str]:
    return __all__
