"""Analysis tools: the positive rotation property and the stability map of Fig. 13
(§3.3-3.4), and the circle criterion for the kinematic rotational field (§4.3, eq. 71-73).

Re-exported lazily, like :mod:`supervisor`, so that one analysis does not import the others.
"""

from __future__ import annotations

from supervisor._lazy import lazy_exports

_EXPORTS = {
    "orientability": "supervisor.analysis.orientability",
    "OrientabilityResult": "supervisor.analysis.orientability",
    "stability_map": "supervisor.analysis.stability_map",
    "StabilityMap": "supervisor.analysis.stability_map",
    "circle_criterion": "supervisor.analysis.circle",
    "CircleCriterionResult": "supervisor.analysis.circle",
    "sector_bounds": "supervisor.analysis.circle",
    "eq73_gain_bound": "supervisor.analysis.circle",
    "exact_gain_bound": "supervisor.analysis.circle",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_exports(__name__, _EXPORTS)
