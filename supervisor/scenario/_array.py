"""``[array]``: where the cells are, and the geometry derived from it.

Rules of this module: the keys of ``[array]`` and the cell geometry every other part of
the scenario reads (cell order, grid indices, positions, spacing, bounds) live here, numpy
only, so validation never needs ``plant``. Cells are in row-major order over the grid with
the holes skipped, or in the order of explicit ``positions``; a cell's position is
``spacing * (col, row)`` (docs/architecture.md). What makes an ``[array]`` valid is in ``_rules.py``
(:data:`~supervisor.scenario._rules.ARRAY_RULES`).
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field, Strict, model_validator

from supervisor.scenario._errors import raise_problems
from supervisor.scenario._rules import ARRAY_RULES, check
from supervisor.scenario._types import Index, PosFloat, Section, Vec2

__all__ = ["ArraySection"]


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
        default_factory=list, description="grid places without a cell, list of [row, col]"
    )
    positions: list[Vec2] | None = Field(
        None, description="explicit cell positions instead of a grid, list of [x, y] in m"
    )
    indices: list[Index] | None = Field(
        None,
        description="grid index [row, col] of each explicit position (neighbour links); "
        "default: rounded position / spacing",
    )
    rotations: list[Annotated[int, Strict(), Field(ge=0, le=3)]] | None = Field(
        None,
        description="mounting rotation of each cell in quarter turns CCW (0..3), in cell "
        "order (row-major, holes skipped); default all 0",
    )

    @model_validator(mode="after")
    def _check(self) -> ArraySection:
        raise_problems(check(ARRAY_RULES, array=self))
        return self

    def cell_indices(self) -> np.ndarray:
        """(n, 2) int grid index (row, col) of each cell, in cell order."""
        if self.positions is not None:
            if self.indices is not None:
                return np.asarray(self.indices, dtype=int).reshape(-1, 2)
            pos = np.asarray(self.positions, dtype=float).reshape(-1, 2)
            colrow = np.rint(pos / self.effective_spacing()).astype(int)
            return colrow[:, ::-1].copy()
        holes = {tuple(h) for h in self.holes}
        idx = [(r, c) for r in range(self.rows) for c in range(self.cols) if (r, c) not in holes]
        return np.asarray(idx, dtype=int).reshape(-1, 2)

    def cell_positions(self) -> np.ndarray:
        """(n, 2) cell positions in metres, in cell order."""
        if self.positions is not None:
            return np.asarray(self.positions, dtype=float).reshape(-1, 2)
        idx = self.cell_indices()
        return self.spacing * idx[:, ::-1].astype(float)

    def effective_spacing(self) -> float:
        """The lattice spacing: ``spacing`` if given, else (explicit positions) median NN distance."""
        if self.positions is None or "spacing" in self.model_fields_set:
            return float(self.spacing)
        pos = np.asarray(self.positions, dtype=float).reshape(-1, 2)
        if len(pos) < 2:
            return float(self.spacing)
        d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
        np.fill_diagonal(d, np.inf)
        return float(np.median(d.min(axis=1)))

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the cell positions, m."""
        pos = self.cell_positions()
        (xmin, ymin), (xmax, ymax) = pos.min(axis=0), pos.max(axis=0)
        return float(xmin), float(ymin), float(xmax), float(ymax)
