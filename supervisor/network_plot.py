"""``network.png``: the array's network health at a glance — link utilisation and command age.

Rules: drawing only, from a :class:`~supervisor.result.RunResult` of a full emulation
(``result.network["links"]`` and ``result.cell_command_age``); the Agg renderer without
pyplot, like :mod:`supervisor.plots`.

Theory of operation: every cell is a square at its position coloured by the mean age of
the commands it applied (``now - Command.t`` at delivery, :mod:`firmware.cell_log`; grey:
no command reached it), and every link direction is a short bar from the sender towards
the receiver, offset to its side of the link, coloured by its utilisation (the fraction of
the run its line was busy, ``supervisor.emulated.EmulatedArray.network_health``). The
gateway link is drawn as a short diagonal bar into its gateway cell's upper left corner
(between the neighbour links), down and up side by side. A saturated
path from the gateway shows as a chain of dark bars; stale commands as hot cells.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib import cm, colors
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from supervisor import atomic
from supervisor.result import RunResult

__all__ = ["plot_network", "save_network_plot"]


def plot_network(result: RunResult, fig: Any = None) -> Any:
    """The figure of the module docstring; None when the run has no network health."""
    links = (result.network or {}).get("links")
    if not links:
        return None
    if fig is None:
        fig = Figure(figsize=(9.0, 5.0), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    pos = np.asarray(result.layout.positions, dtype=float)
    s = float(result.layout.spacing)
    ages = [a[1] for a in (result.cell_command_age or [])]
    finite = [a for a in ages if a is not None]
    age_norm = colors.Normalize(0.0, max(finite) if finite else 1.0)
    age_map = matplotlib.colormaps["magma_r"]
    util_map = matplotlib.colormaps["viridis"]
    util_norm = colors.Normalize(0.0, 1.0)
    for i, (x, y) in enumerate(pos):
        age = ages[i] if i < len(ages) else None
        face = "0.85" if age is None else age_map(age_norm(age))
        ax.add_patch(
            Rectangle((x - 0.3 * s, y - 0.3 * s), 0.6 * s, 0.6 * s, fc=face, ec="0.4", lw=0.5)
        )
    for entry in links.values():
        src, dst = entry.get("cells", (None, None))
        u = float(entry.get("utilisation", 0.0))
        colour = util_map(util_norm(min(u, 1.0)))
        if src is None or dst is None:  # a gateway link: diagonally into the cell's upper
            # left corner, where no neighbour link runs (down and up side by side)
            p = pos[dst if src is None else src]
            off = (-0.05 * s if src is None else 0.05 * s) * np.array([1.0, 1.0])
            a, b = p + np.array([-0.62, 0.62]) * s + off, p + np.array([-0.36, 0.36]) * s + off
            ax.plot([a[0], b[0]], [a[1], b[1]], color=colour, lw=4, solid_capstyle="butt")
            continue
        a, b = pos[src], pos[dst]
        d = (b - a) / max(np.hypot(*(b - a)), 1e-12)
        n = np.array([d[1], -d[0]]) * 0.08 * s  # the sender's right-hand side
        p0, p1 = a + d * 0.32 * s + n, b - d * 0.32 * s + n
        ax.plot([p0[0], p1[0]], [p0[1], p1[1]], color=colour, lw=4, solid_capstyle="butt")
    fig.colorbar(cm.ScalarMappable(util_norm, util_map), ax=ax, label="link utilisation")
    fig.colorbar(
        cm.ScalarMappable(age_norm, age_map), ax=ax, label="mean command age at the cell (s)"
    )
    u = result.network.get("utilisation", {})
    age = result.network.get("command_age_s", {})
    parts = [f"utilisation max {u.get('max', 0):.2f} mean {u.get('mean', 0):.2f}"]
    if age.get("count"):
        parts.append(
            f"command age p50 {age['p50']:.3f} p95 {age['p95']:.3f} max {age['max']:.3f} s"
        )
    fig.suptitle(f"{result.scenario}: " + "; ".join(parts), fontsize=9)
    ax.set_aspect("equal")
    xmin, ymin, xmax, ymax = result.layout.bounds
    ax.set_xlim(xmin - 1.0 * s, xmax + 0.6 * s)
    ax.set_ylim(ymin - 0.6 * s, ymax + 0.6 * s)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return fig


def save_network_plot(result: RunResult, out_dir: str | Path) -> Path | None:
    """Write ``network.png`` atomically; None (no file) for a run without a network."""
    fig = plot_network(result)
    if fig is None:
        return None
    path = Path(out_dir) / "network.png"
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path
