"""Which cells a supervisor command must reach: the geocast rectangle of each object.

Rules: sans-io and trio-free; decides only *where* a command goes (the rectangle of grid
coordinates handed to ``SupervisorEndpoint.geocast``), never what it says. ``None`` means
"every cell" (a plain flood), so an array whose every cell is near the object sends exactly
the frames it sent before scoping existed.

Theory of operation
-------------------
A cell applies the fresh command of the object whose centre of mass is nearest to it
(:mod:`firmware.builtin`); only the cells under an object move it (paper §2: the object is
carried by the wheels in contact, eq. 18/23). A command therefore has to reach the cells
under the object now and those it can reach before the next command: with ``R`` the
object's radius about its centre of mass, every cell whose centre lies within
``R + margin · spacing`` of the measured centre of mass (``margin`` = :data:`MARGIN_CELLS`
lattice spacings, several command periods of travel at the fields' wheel speeds), found on
the layout's true positions. The geocast enters the array through one gateway — with
several (``[network] gateways``), the one nearest those cells in grid steps (the first of
equals) among those that answer (the supervisor probes each gateway every
``LocalisationTracker.probe_interval``; a gateway whose link or cell has failed goes quiet and
would swallow the command; with none answering, a flood) — and travels from it to the cells inside its rectangle, so the rectangle is the
bounding box, in ``(row, col)``, of those cells *and* of that gateway cell (a cell forwards
a geocast only inside the rectangle, and a rectangle holding both ends holds a shortest
grid path between them). A rectangle that covers the whole grid is sent as a plain flood
(``None``), through every gateway; so is one that holes in the array (grid places without
a cell) cut, so that some cell near the object cannot be reached from the gateway inside it
(checked on the grid's four-neighbour links, only for arrays with holes).

``[control] command_scope = "array"`` turns scoping off (every command a flood).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = ["MARGIN_CELLS", "CommandScope", "Region"]

#: lattice spacings beyond the object's radius that a command still reaches
MARGIN_CELLS = 2.0


class Region(NamedTuple):
    """Where one command goes: the rectangle ``lo`` .. ``hi`` (inclusive ``(row, col)``
    corners) through the gateway cell at ``gateway`` (its ``(row, col)``)."""

    lo: tuple[int, int]
    hi: tuple[int, int]
    gateway: tuple[int, int]


class CommandScope:
    """The geocast rectangle of each object's command (the module docstring).

    ``positions`` (n, 2) and ``indices`` (n, 2): the cells' true positions (m) and grid
    ``(row, col)``; ``spacing``: the lattice spacing (m); ``radii``: each object's radius
    about its centre of mass (m), by object id; ``gateways``: the gateway cells' ``(row,
    col)`` (one pair: the only gateway).
    """

    def __init__(
        self,
        positions,
        indices,
        spacing: float,
        radii: Sequence[float],
        gateways,
        margin: float = MARGIN_CELLS,
    ) -> None:
        self.positions = np.asarray(positions, dtype=float)
        self.indices = np.asarray(indices, dtype=np.int64)
        if self.positions.shape != self.indices.shape or self.positions.shape[1:] != (2,):
            raise ValueError("positions and indices must both be (n, 2) arrays")
        self.reach = [float(r) + float(margin) * float(spacing) for r in radii]
        g = np.asarray(gateways, dtype=np.int64).reshape(-1, 2)
        if len(g) == 0:
            raise ValueError("gateways: at least one gateway cell")
        self.gateways = [(int(r), int(c)) for r, c in g]
        self._grid_lo = tuple(int(v) for v in self.indices.min(axis=0))
        self._grid_hi = tuple(int(v) for v in self.indices.max(axis=0))
        (r0, c0), (r1, c1) = self._grid_lo, self._grid_hi
        self._cells = {(int(r), int(c)) for r, c in self.indices}
        #: some grid places have no cell: a rectangle may not hold a path (checked per command)
        self.holes = len(self._cells) < (r1 - r0 + 1) * (c1 - c0 + 1)

    @classmethod
    def for_run(cls, layout, objects, gateways) -> CommandScope:
        """The scope of a run: ``layout`` a ``plant.ArrayLayout``, ``objects`` its
        ``plant`` rigid objects (object id = position in the list), ``gateways`` the
        gateway cells' ``(row, col)``."""
        radii = [obj.outline.radius for obj in objects]  # about the CM (plant.outline)
        return cls(layout.positions, layout.indices, layout.spacing, radii, gateways)

    def region(self, object_id: int, pose: Sequence[float], usable=None) -> Region | None:
        """Where the command for object ``object_id`` at measured pose ``pose`` must go,
        or None for the whole array (a flood through every gateway). ``usable``: the
        gateways (``(row, col)``) a geocast may enter at (None: every one); with none
        usable, a flood."""
        gws = self.gateways if usable is None else [g for g in self.gateways if g in usable]
        if not gws:
            return None
        d = self.positions - np.array([float(pose[0]), float(pose[1])])
        near = (d * d).sum(axis=1) <= self.reach[object_id] ** 2
        if near.any():
            idx = self.indices[near]
            nlo = (int(idx[:, 0].min()), int(idx[:, 1].min()))
            nhi = (int(idx[:, 0].max()), int(idx[:, 1].max()))
        else:  # measured off the array: only the gateway itself is in scope
            nlo = nhi = None
        gr, gc = _nearest(gws, nlo, nhi)
        if nlo is None:
            lo = hi = (gr, gc)
        else:
            lo = (min(nlo[0], gr), min(nlo[1], gc))
            hi = (max(nhi[0], gr), max(nhi[1], gc))
        (r0, c0), (r1, c1) = self._grid_lo, self._grid_hi
        if lo[0] <= r0 and lo[1] <= c0 and hi[0] >= r1 and hi[1] >= c1:
            return None  # every cell is in scope: a plain flood
        if self.holes and nlo is not None:
            want = {(int(r), int(c)) for r, c in self.indices[near]}
            if not want <= self._reached(lo, hi, (gr, gc)):
                return None  # holes cut the rectangle: a flood goes round them
        return Region(lo, hi, (gr, gc))

    def _reached(self, lo, hi, start) -> set[tuple[int, int]]:
        """The cells a geocast from the gateway at ``start`` reaches inside the rectangle
        ``lo`` .. ``hi`` over the grid's links (four neighbours, no holes crossed)."""
        cells = self._cells
        seen = {start}
        todo = [start]
        while todo:
            r, c = todo.pop()
            for nb in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                if (
                    nb not in seen
                    and lo[0] <= nb[0] <= hi[0]
                    and lo[1] <= nb[1] <= hi[1]
                    and nb in cells
                ):
                    seen.add(nb)
                    todo.append(nb)
        return seen


def _nearest(gws, lo, hi) -> tuple[int, int]:
    """The gateway of ``gws`` fewest grid steps from the rectangle ``lo`` .. ``hi`` (the
    first of equals; the first gateway when there is no rectangle)."""
    if lo is None or len(gws) == 1:
        return gws[0]

    def steps(g):
        r, c = g
        return max(lo[0] - r, 0, r - hi[0]) + max(lo[1] - c, 0, c - hi[1])

    return min(gws, key=steps)
