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
the layout's true positions. The geocast travels from the gateway to those cells inside its
rectangle, so the rectangle is the bounding box, in ``(row, col)``, of those cells *and*
of the gateway cell (a cell forwards a geocast only inside the rectangle, and a rectangle
holding both ends holds a shortest grid path between them). A rectangle that covers the
whole grid is sent as a plain flood (``None``).

``[control] command_scope = "array"`` turns scoping off (every command a flood).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["MARGIN_CELLS", "CommandScope"]

#: lattice spacings beyond the object's radius that a command still reaches
MARGIN_CELLS = 2.0


class CommandScope:
    """The geocast rectangle of each object's command (the module docstring).

    ``positions`` (n, 2) and ``indices`` (n, 2): the cells' true positions (m) and grid
    ``(row, col)``; ``spacing``: the lattice spacing (m); ``radii``: each object's radius
    about its centre of mass (m), by object id; ``gateway``: the gateway cell's ``(row,
    col)``.
    """

    def __init__(
        self,
        positions,
        indices,
        spacing: float,
        radii: Sequence[float],
        gateway: tuple[int, int],
        margin: float = MARGIN_CELLS,
    ) -> None:
        self.positions = np.asarray(positions, dtype=float)
        self.indices = np.asarray(indices, dtype=np.int64)
        if self.positions.shape != self.indices.shape or self.positions.shape[1:] != (2,):
            raise ValueError("positions and indices must both be (n, 2) arrays")
        self.reach = [float(r) + float(margin) * float(spacing) for r in radii]
        self.gateway = (int(gateway[0]), int(gateway[1]))
        self._grid_lo = tuple(int(v) for v in self.indices.min(axis=0))
        self._grid_hi = tuple(int(v) for v in self.indices.max(axis=0))

    @classmethod
    def for_run(cls, layout, objects, gateway: tuple[int, int]) -> CommandScope:
        """The scope of a run: ``layout`` a ``plant.ArrayLayout``, ``objects`` its
        ``plant`` rigid objects (object id = position in the list)."""
        radii = []
        for obj in objects:
            v = np.asarray(obj.shape.vertices, dtype=float) - np.asarray(obj.cm, dtype=float)
            radii.append(float(np.sqrt((v * v).sum(axis=1)).max()))
        return cls(layout.positions, layout.indices, layout.spacing, radii, gateway)

    def region(
        self, object_id: int, pose: Sequence[float]
    ) -> tuple[tuple[int, int], tuple[int, int]] | None:
        """``(lo, hi)``: the rectangle the command for object ``object_id`` at measured pose
        ``pose`` must reach, or None for the whole array."""
        d = self.positions - np.array([float(pose[0]), float(pose[1])])
        near = (d * d).sum(axis=1) <= self.reach[object_id] ** 2
        gr, gc = self.gateway
        if near.any():
            idx = self.indices[near]
            lo = (min(int(idx[:, 0].min()), gr), min(int(idx[:, 1].min()), gc))
            hi = (max(int(idx[:, 0].max()), gr), max(int(idx[:, 1].max()), gc))
        else:  # measured off the array: only the gateway itself is in scope
            lo = hi = (gr, gc)
        (r0, c0), (r1, c1) = self._grid_lo, self._grid_hi
        if lo[0] <= r0 and lo[1] <= c0 and hi[0] >= r1 and hi[1] >= c1:
            return None  # every cell is in scope: a plain flood
        return lo, hi
