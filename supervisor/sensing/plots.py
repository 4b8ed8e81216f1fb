"""``estimate.png``: the cells' pose estimate drawn with the true pose (``--plot``, cells sensing).

Rules: reads only the :class:`supervisor.result.RunResult` (its trace and its
``estimates``); written atomically beside the other plots by ``supervisor.outputs``.

Theory of operation: four stacked panels against time — x, y and θ of every object, the
true pose (the trace, solid) and the estimate the closed loop ran on (dashed, at the
control instants) — and the estimator's error: position (m, left axis) and angle modulo
the outline's symmetry (rad, right axis).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from supervisor import atomic
from supervisor.plots import COLOURS
from supervisor.result import RunResult

__all__ = ["plot_estimate", "save_estimate_plot"]


def _true_at(result: RunResult, te: np.ndarray, j: int) -> np.ndarray:
    """The true pose of object ``j`` at times ``te`` (linear interpolation of the trace)."""
    t = np.asarray(result.t, dtype=float)
    s = np.asarray(result.states, dtype=float)[:, j, :3]
    return np.column_stack([np.interp(te, t, s[:, a]) for a in range(3)])


def plot_estimate(result: RunResult, fig: Figure | None = None) -> Figure:
    """Estimate and truth of every object against time, and the estimator's error."""
    if result.estimates is None:
        raise ValueError("the run has no estimates (it did not sense with the cells)")
    te, est = result.estimates
    if fig is None:
        fig = Figure(figsize=(7, 8), dpi=100)
    axes = fig.subplots(4, 1, sharex=True)
    t = np.asarray(result.t, dtype=float)
    states = np.asarray(result.states, dtype=float)
    labels = ("x (m)", "y (m)", "θ (rad)")
    err_ang = axes[3].twinx()
    for j, obj in enumerate(result.objects):
        c = COLOURS[j % len(COLOURS)]
        for a in range(3):
            axes[a].plot(t, states[:, j, a], color=c, lw=1.4, label=f"{obj.name} true")
            axes[a].plot(te, est[:, j, a], color=c, lw=1.0, ls="--", label=f"{obj.name} estimate")
        if len(te) and len(t):
            tr = _true_at(result, te, j)
            sym = 2 if getattr(obj.shape, "kind", "") == "rectangle" else 1
            dp = np.hypot(est[:, j, 0] - tr[:, 0], est[:, j, 1] - tr[:, 1])
            period = 2 * math.pi / sym
            da = np.abs((est[:, j, 2] - tr[:, 2] + period / 2) % period - period / 2)
            axes[3].plot(te, dp, color=c, lw=1.2, label=f"{obj.name} position")
            err_ang.plot(te, da, color=c, lw=0.9, ls=":", label=f"{obj.name} angle")
    for a in range(3):
        axes[a].set_ylabel(labels[a])
        axes[a].grid(True, alpha=0.3)
    axes[3].set_ylabel("position error (m)")
    err_ang.set_ylabel("angle error (rad)")
    axes[3].grid(True, alpha=0.3)
    axes[3].set_xlabel("t (s)")
    axes[0].legend(loc="upper right", fontsize=7)
    axes[3].legend(loc="upper left", fontsize=7)
    err_ang.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{result.scenario}: pose estimated from the cells' sensors and the truth")
    return fig


def save_estimate_plot(result: RunResult, out_dir: str | Path) -> Path:
    """Write ``estimate.png`` to ``out_dir`` atomically; its path."""
    path = Path(out_dir) / "estimate.png"
    fig = plot_estimate(result)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path
