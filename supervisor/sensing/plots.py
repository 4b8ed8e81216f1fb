"""``estimate.png``: the cells' pose estimate drawn with the true pose (``--plot``, cells sensing).

Rules: reads only the :class:`supervisor.result.RunResult` (its trace and its
``estimates``); written atomically beside the other plots by ``supervisor.outputs``.

Theory of operation: the run's time series (:func:`supervisor.plots.plot_timeseries`: x, y
and θ of every object, the truth, with its targets) with the estimate the closed loop ran
on drawn dashed over it (at the control instants), and each object's estimator error
(RMS and max, position and angle modulo the outline's symmetry) in the legend.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from supervisor import atomic
from supervisor.plots import COLOURS, plot_timeseries
from supervisor.result import RunResult

__all__ = ["plot_estimate", "save_estimate_plot"]


def _true_at(result: RunResult, te: np.ndarray, j: int) -> np.ndarray:
    """The true pose of object ``j`` at times ``te`` (linear interpolation of the trace)."""
    t = np.asarray(result.t, dtype=float)
    s = np.asarray(result.states, dtype=float)[:, j, :3]
    return np.column_stack([np.interp(te, t, s[:, a]) for a in range(3)])


def plot_estimate(result: RunResult, fig: Figure | None = None) -> Figure:
    """Estimate (dashed) over the truth of :func:`supervisor.plots.plot_timeseries`, and
    each object's estimator error (RMS and max) in the legend."""
    if result.estimates is None:
        raise ValueError("the run has no estimates (it did not sense with the cells)")
    te, est = result.estimates
    fig = plot_timeseries(
        result,
        fig=fig if fig is not None else Figure(figsize=(7, 6), dpi=100),
        title=f"{result.scenario}: estimate from the cells (dashed) and truth",
    )
    axes = fig.axes
    for j, obj in enumerate(result.objects):
        c = COLOURS[j % len(COLOURS)]
        label = f"{obj.name} estimate"
        if len(te) and len(result.t):
            tr = _true_at(result, te, j)
            sym = 2 if getattr(obj.shape, "kind", "") == "rectangle" else 1
            period = 2 * math.pi / sym
            dp = np.hypot(est[:, j, 0] - tr[:, 0], est[:, j, 1] - tr[:, 1])
            da = np.abs((est[:, j, 2] - tr[:, 2] + period / 2) % period - period / 2)
            label += (
                f" (error RMS {math.sqrt(np.mean(dp**2)) * 1e3:.1f} mm, "
                f"{math.sqrt(np.mean(da**2)):.3f} rad; max {dp.max() * 1e3:.1f} mm, "
                f"{da.max():.3f} rad)"
            )
        for a in range(3):
            axes[a].plot(
                te, est[:, j, a], color=c, lw=1.0, ls="--", label=label if a == 0 else None
            )
    axes[0].legend(loc="upper right", fontsize=7)
    return fig


def save_estimate_plot(result: RunResult, out_dir: str | Path) -> Path:
    """Write ``estimate.png`` to ``out_dir`` atomically; its path."""
    path = Path(out_dir) / "estimate.png"
    fig = plot_estimate(result)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path
