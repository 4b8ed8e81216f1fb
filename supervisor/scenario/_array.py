"""``[array]``: where the cells are, and the geometry derived from it.

Rules of this module: the keys of ``[array]`` and the cell geometry every other part of
the scenario reads (cell order, grid indices, positions, spacing, bounds) live here, numpy
only (the median nearest-neighbour distance of explicit positions is ``plant``'s one
kernel, :func:`plant.layout.median_nn_distance`). Cells are in row-major order over the
grid with the holes skipped, or in the order of explicit ``positions``; a cell's position
is ``spacing * (col, row)`` (docs/architecture.md). What makes an ``[array]`` valid is in
``_rules.py`` (:data:`~supervisor.scenario._rules.ARRAY_RULES`).

The geometry is computed once per section (the section is immutable) and vectorised, so
every rule that reads it costs ``O(n log n)`` at most in the number of cells and holes;
the arrays returned are read-only. The lists are bounded (:data:`MAX_CELLS`): a million
cells is the largest grid, 1000 x 1000.
"""

from __future__ import annotations

from functools import cached_property
from typing import Annotated

import numpy as np
from pydantic import Field, Strict, model_validator

from supervisor.scenario._errors import raise_problems
from supervisor.scenario._rules import ARRAY_RULES, check
from supervisor.scenario._types import Index, PosFloat, Section, Vec2

__all__ = ["MAX_CELLS", "ArraySection"]

MAX_CELLS = 1000 * 1000
"""Most cells (and holes) an array lists: the largest grid, 1000 x 1000."""


class ArraySection(Section):
    """``[array]``: where the cells are — a rows × cols grid with holes, or an explicit list."""

    rows: Annotated[int, Strict(), Field(ge=1, le=1000)] | None = Field(
        None, description="number of rows of the grid (along y); required unless positions"
    )
    cols: Annotated[int, Strict(), Field(ge=1, le=1000)] | None = Field(
        None, description="number of columns of the grid (along x); required unless positions"
    )
    spacing: PosFloat = Field(
        0.12,
        description="lattice spacing, m; cell (row, col) sits at spacing * (col, row) "
        "(with explicit positions: default the median nearest-neighbour distance)",
    )
    holes: list[Index] = Field(
        default_factory=list,
        max_length=MAX_CELLS,
        description="grid places without a cell, list of [row, col]",
    )
    positions: list[Vec2] | None = Field(
        None,
        max_length=MAX_CELLS,
        description="explicit cell positions instead of a grid, list of [x, y] in m",
    )
    indices: list[Index] | None = Field(
        None,
        max_length=MAX_CELLS,
        description="grid index [row, col] of each explicit position (neighbour links); "
        "default: rounded position / spacing",
    )
    rotations: list[Annotated[int, Strict(), Field(ge=0, le=3)]] | None = Field(
        None,
        max_length=MAX_CELLS,
        description="mounting rotation of each cell in quarter turns CCW (0..3), in cell "
        "order (row-major, holes skipped); default all 0",
    )

    @model_validator(mode="after")
    def _check(self) -> ArraySection:
        raise_problems(check(ARRAY_RULES, array=self))
        return self

    def cell_indices(self) -> np.ndarray:
        """(n, 2) int grid index (row, col) of each cell, in cell order (read-only)."""
        return self._cells[0]

    def cell_positions(self) -> np.ndarray:
        """(n, 2) cell positions in metres, in cell order (read-only)."""
        return self._cells[1]

    def effective_spacing(self) -> float:
        """The lattice spacing: ``spacing`` if given, else (explicit positions) median NN distance."""
        return self._spacing

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the cell positions, m."""
        return self._bounds

    def layout(self):
        """The ``plant.ArrayLayout`` of this section (built once; ValueError if the plant
        refuses it)."""
        return self._layout

    def has_cells(self, rc) -> np.ndarray:
        """Whether each ``[row, col]`` of ``rc`` ``(k, 2)`` is a cell of the array (a binary
        search in the sorted cell keys: ``O(k log n)``)."""
        q = np.asarray(rc, dtype=float).reshape(-1, 2)  # exact for any index that can match
        (rmin, cmin), (rmax, cmax), keys = self._keys
        inside = (q[:, 0] >= rmin) & (q[:, 0] <= rmax) & (q[:, 1] >= cmin) & (q[:, 1] <= cmax)
        out = np.zeros(len(q), dtype=bool)
        if inside.any() and len(keys):
            qi = q[inside].astype(np.int64)
            k = (qi[:, 0] - rmin) * (cmax - cmin + 1) + (qi[:, 1] - cmin)
            at = np.minimum(np.searchsorted(keys, k), len(keys) - 1)
            out[inside] = keys[at] == k
        return out

    @cached_property
    def _layout(self):
        from supervisor.scenario._convert import layout_of

        return layout_of(self)

    @cached_property
    def _keys(self) -> tuple[tuple[int, int], tuple[int, int], np.ndarray]:
        idx = self.cell_indices().astype(np.int64)
        if not len(idx):
            return (0, 0), (-1, -1), np.zeros(0, dtype=np.int64)
        lo, hi = idx.min(axis=0), idx.max(axis=0)
        keys = np.sort((idx[:, 0] - lo[0]) * (hi[1] - lo[1] + 1) + (idx[:, 1] - lo[1]))
        return (int(lo[0]), int(lo[1])), (int(hi[0]), int(hi[1])), keys

    @cached_property
    def _spacing(self) -> float:
        if self.positions is None or "spacing" in self.model_fields_set:
            return float(self.spacing)
        if len(self.positions) < 2:
            return float(self.spacing)
        from plant.layout import median_nn_distance

        return median_nn_distance(np.asarray(self.positions, dtype=float).reshape(-1, 2))

    @cached_property
    def _cells(self) -> tuple[np.ndarray, np.ndarray]:
        if self.positions is not None:
            pos = np.asarray(self.positions, dtype=float).reshape(-1, 2)
            if self.indices is not None:
                idx = np.asarray(self.indices, dtype=int).reshape(-1, 2)
            else:
                colrow = np.rint(pos / self.effective_spacing()).astype(int)
                idx = colrow[:, ::-1].copy()
        else:
            keep = np.ones((self.rows, self.cols), dtype=bool)
            holes = np.asarray(self.holes, dtype=np.int64).reshape(-1, 2)
            on = (holes[:, 0] < self.rows) & (holes[:, 1] < self.cols)  # off-grid: a rule's
            keep[holes[on, 0], holes[on, 1]] = False
            idx = np.argwhere(keep)
            pos = self.spacing * idx[:, ::-1].astype(float)
        idx.setflags(write=False)
        pos.setflags(write=False)
        return idx, pos

    @cached_property
    def _bounds(self) -> tuple[float, float, float, float]:
        pos = self.cell_positions()
        (xmin, ymin), (xmax, ymax) = pos.min(axis=0), pos.max(axis=0)
        return float(xmin), float(ymin), float(xmax), float(ymax)
