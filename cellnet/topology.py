"""The four-neighbour topology of an actuator array.

Rules: everything that decides which cells are linked, through which of their own ports,
and the stable names of links and link directions lives here.

Theory of operation: cells sit on a square lattice at grid indices (row, col); array
direction N is +y (row + 1), E is +x (col + 1), S is row - 1, W is col - 1 (docs/architecture.md:
x along columns, y along rows). A cell may be mounted turned by k quarter turns CCW
(``rotations[i] = k`` in 0..3); its ports carry its OWN labels, so own port P faces array
direction ``(P - k) % 4`` and array direction d is own port ``(d + k) % 4`` (a CCW turn
moves the cell's N toward the array's W). Two cells are linked when they are lattice
neighbours; cells on edges and beside holes simply have fewer links. Links are numbered in
a canonical order (sorted by the lower cell index, then the higher), so link ids — and the
names of link directions, ``"link:R,C:P"`` for the direction leaving cell (R, C) through its
own port P — do not depend on the order of ``indices`` beyond cell numbering.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .messages import Port

__all__ = ["Link", "Topology", "array_direction", "own_port"]

_STEP = {Port.N: (1, 0), Port.E: (0, 1), Port.S: (-1, 0), Port.W: (0, -1)}  # (drow, dcol)
_PORTS = tuple(Port)  # Port(k) for k = 0..3, without an Enum call


def array_direction(port: int, rotation: int) -> Port:
    """The array direction faced by own port ``port`` of a cell turned ``rotation`` x 90° CCW."""
    return _PORTS[(int(port) - int(rotation)) % 4]


def own_port(direction: int, rotation: int) -> Port:
    """The own port of a cell turned ``rotation`` x 90° CCW that faces array ``direction``."""
    return _PORTS[(int(direction) + int(rotation)) % 4]


@dataclass(frozen=True, slots=True)
class Link:
    """A full-duplex link between own port ``port_a`` of cell ``a`` and ``port_b`` of ``b``
    (``a < b``)."""

    id: int
    a: int
    port_a: Port
    b: int
    port_b: Port


def _pairs(indices: Any) -> list[tuple[int, int]]:
    """``indices`` as (row, col) pairs of Python ints, each checked."""
    try:
        rows = [tuple(rc) for rc in indices]
    except TypeError:
        raise ValueError("indices must be a sequence of (row, col) pairs") from None
    idx: list[tuple[int, int]] = []
    for i, rc in enumerate(rows):
        if len(rc) != 2 or not all(
            isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in rc
        ):
            raise ValueError(f"indices[{i}] must be a (row, col) pair of ints, got {rc!r}")
        idx.append((int(rc[0]), int(rc[1])))
    return idx


class Topology:
    """Cells at grid indices with mounting rotations, and the links between neighbours."""

    def __init__(self, indices: Sequence[tuple[int, int]], rotations: Sequence[int]) -> None:
        self.indices: tuple[tuple[int, int], ...] = tuple(indices)
        self.rotations: tuple[int, ...] = tuple(rotations)
        self._at = {rc: i for i, rc in enumerate(self.indices)}
        nbrs: list[dict[Port, tuple[int, Port]]] = [{} for _ in self.indices]
        pairs = []
        for a, (r, c) in enumerate(self.indices):
            for d in (Port.N, Port.E):  # each link once, from its S/W end
                dr, dc = _STEP[d]
                b = self._at.get((r + dr, c + dc))
                if b is None:
                    continue
                pa = own_port(d, self.rotations[a])
                pb = own_port((d + 2) % 4, self.rotations[b])
                nbrs[a][pa] = (b, pb)
                nbrs[b][pb] = (a, pa)
                pairs.append((a, pa, b, pb) if a < b else (b, pb, a, pa))
        pairs.sort(key=lambda p: (p[0], p[2]))
        self.links: tuple[Link, ...] = tuple(Link(i, *p) for i, p in enumerate(pairs))
        self._nbrs = [dict(sorted(n.items())) for n in nbrs]

    @classmethod
    def from_grid(cls, indices: Any, rotations: Sequence[int] | None = None) -> Topology:
        """Topology of cells at grid ``indices`` ((n, 2) ints, (row, col)), each turned
        ``rotations[i]`` quarter turns CCW (ints 0..3; default all 0)."""
        if (
            isinstance(indices, np.ndarray)
            and indices.ndim == 2
            and indices.shape[1] == 2
            and indices.dtype.kind in "iu"
        ):  # (n, 2) integers (a layout's indices): every pair is valid, as Python ints
            idx = list(map(tuple, indices.tolist()))
        else:
            idx = _pairs(indices)
        if len(set(idx)) != len(idx):
            raise ValueError("indices must not contain duplicate (row, col) pairs")
        if rotations is None:
            rot = [0] * len(idx)
        else:
            rot = list(rotations)
            if len(rot) != len(idx):
                raise ValueError(
                    f"rotations must have one entry per cell ({len(idx)}), got {len(rot)}"
                )
            for i, k in enumerate(rot):
                if isinstance(k, bool) or not isinstance(k, numbers.Integral) or not 0 <= k <= 3:
                    raise ValueError(f"rotations[{i}] must be a quarter-turn count 0..3, got {k!r}")
            rot = [int(k) for k in rot]
        return cls(idx, rot)

    @classmethod
    def from_layout(cls, layout: Any, rotations: Sequence[int] | None = None) -> Topology:
        """Topology of anything with an ``indices`` (n, 2) attribute (e.g. plant.ArrayLayout)."""
        return cls.from_grid(getattr(layout, "indices"), rotations)  # noqa: B009

    @property
    def n_cells(self) -> int:
        return len(self.indices)

    def __len__(self) -> int:
        return len(self.indices)

    def _check_cell(self, cell: int) -> int:
        if type(cell) is int and 0 <= cell < len(self.indices):  # the common case
            return cell
        if isinstance(cell, bool) or not isinstance(cell, numbers.Integral):
            raise ValueError(f"cell must be an int, got {cell!r}")
        if not 0 <= cell < len(self.indices):
            raise ValueError(f"cell must be in [0, {len(self.indices) - 1}], got {cell}")
        return int(cell)

    def cell_at(self, row: int, col: int) -> int | None:
        """The cell at grid index (row, col), or None (hole or outside)."""
        return self._at.get((int(row), int(col)))

    def neighbours(self, cell: int) -> dict[Port, tuple[int, Port]]:
        """``{own port: (neighbour cell, neighbour's own port)}`` for each link of ``cell``."""
        return dict(self._nbrs[self._check_cell(cell)])

    def ports(self, cell: int) -> tuple[Port, ...]:
        """The own ports of ``cell`` that have a link, in order N, E, S, W."""
        return tuple(self._nbrs[self._check_cell(cell)])

    def array_direction(self, cell: int, port: int) -> Port:
        return array_direction(port, self.rotations[self._check_cell(cell)])

    def port_towards(self, cell: int, direction: int) -> Port:
        """The own port of ``cell`` facing array ``direction``."""
        return own_port(direction, self.rotations[self._check_cell(cell)])

    def link_between(self, a: int, b: int) -> Link | None:
        a, b = sorted((self._check_cell(a), self._check_cell(b)))
        for p, (other, _) in self._nbrs[a].items():
            if other == b:
                for link in self.links:
                    if link.a == a and link.b == b and link.port_a == p:
                        return link
        return None

    def direction_name(self, cell: int, port: int) -> str:
        """Stable name of the link direction leaving ``cell`` through own ``port``."""
        r, c = self.indices[cell]
        return f"link:{r},{c}:{(port if type(port) is Port else Port(port)).name}"
