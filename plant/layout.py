"""Array layouts: where the cells are, and a bucket grid to find them quickly.

Theory of operation
-------------------
An :class:`ArrayLayout` is an immutable list of cells. Cell ``i`` has a position
``positions[i] = (x, y)`` in metres and an integer grid index
``indices[i] = (row, col)``. For lattice layouts the convention of the whole project
holds: cell (row 0, col 0) sits at the origin, x grows along columns and y along
rows, so ``position = spacing * (col, row)``.

Finding the cells under an object (paper §2, "the set of supports") must not cost
time proportional to the size of the array: the integrator asks this question at every
time step (paper §3.5, "Compute which cells lie under the object"). The layout
therefore keeps a *bucket grid*: the plane is cut into square buckets of side
``bucket_size`` (the lattice spacing, enlarged for very sparse explicit layouts),
anchored so that lattice cells sit at bucket centres. ``table[by, bx, :]`` lists the
cells in bucket ``(bx, by)`` (padded with -1; for a lattice every bucket holds at most
one cell). :meth:`ArrayLayout.cells_in_box` slices the buckets that overlap the query
box and filters the candidates by their exact coordinates, so its cost is proportional
to the number of buckets in the box, independent of ``n_cells``.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ._checks import positive

__all__ = ["ArrayLayout", "median_nn_distance"]


def _check_spacing(spacing: float, name: str = "spacing") -> float:
    return positive(spacing, name, "a positive finite length in metres")


def median_nn_distance(pos: np.ndarray) -> float:
    """Median nearest-neighbour distance of the points ``pos`` ``(n, 2)``, n >= 2: a k-d
    tree query (``scipy.spatial.cKDTree``), ``O(n log n)`` time and ``O(n)`` memory; 0
    if half the points coincide with another."""
    from scipy.spatial import cKDTree

    pos = np.asarray(pos, dtype=float).reshape(-1, 2)
    d, _ = cKDTree(pos).query(pos, k=2)
    return float(np.median(d[:, 1]))


class ArrayLayout:
    """An immutable set of cells with positions, grid indices and a bucket-grid index.

    Build one with :meth:`grid`, :meth:`from_positions` or :meth:`mdms18`.

    Attributes
    ----------
    positions : (n, 2) float array, metres (read-only)
    indices : (n, 2) int array, ``(row, col)`` grid index of each cell (read-only)
    spacing : float, lattice spacing (for explicit lists: median nearest-neighbour
        distance unless given)
    """

    __slots__ = (
        "_bucket",
        "_by_index",
        "_nbx",
        "_nby",
        "_origin",
        "_table",
        "bounds",
        "indices",
        "positions",
        "spacing",
    )

    def __init__(self, positions: np.ndarray, indices: np.ndarray, spacing: float) -> None:
        # Private: use the classmethods, which validate their arguments.
        pos = np.array(positions, dtype=float, copy=True)
        idx = np.array(indices, dtype=np.int64, copy=True)
        pos.setflags(write=False)
        idx.setflags(write=False)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "spacing", float(spacing))
        object.__setattr__(self, "_by_index", None)
        if len(pos):
            lo = pos.min(axis=0)
            hi = pos.max(axis=0)
            bounds = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        else:
            lo = hi = np.zeros(2)
            bounds = (0.0, 0.0, 0.0, 0.0)
        object.__setattr__(self, "bounds", bounds)
        self._build_buckets(lo, hi)

    def __setattr__(self, name, value):
        raise AttributeError("ArrayLayout is immutable")

    def __reduce__(self):
        return (ArrayLayout, (np.array(self.positions), np.array(self.indices), self.spacing))

    # ------------------------------------------------------------------ builders
    @classmethod
    def grid(
        cls,
        rows: int,
        cols: int,
        spacing: float,
        holes: Iterable[tuple[int, int]] = (),
    ) -> ArrayLayout:
        """Regular square lattice of ``rows x cols`` cells, minus ``holes`` ``[(row, col)]``.

        Cell ``(row, col)`` is at ``spacing * (col, row)``; cells are numbered row-major
        (``i = row * cols + col`` when there are no holes).
        """
        for name, v in (("rows", rows), ("cols", cols)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name}: must be a positive integer, got {v!r}")
        s = _check_spacing(spacing)
        keep = np.ones((rows, cols), dtype=bool)
        for h in holes:
            try:
                r, c = (int(h[0]), int(h[1]))
                if len(h) != 2:
                    raise TypeError
            except (TypeError, ValueError, IndexError):
                raise ValueError(f"holes: each hole must be [row, col], got {h!r}") from None
            if not (0 <= r < rows and 0 <= c < cols):
                raise ValueError(f"holes: [{r}, {c}] is outside the {rows} x {cols} grid")
            keep[r, c] = False
        idx = np.argwhere(keep)  # row-major, holes skipped
        if len(idx) == 0:
            raise ValueError("holes: the holes remove every cell of the grid")
        pos = s * idx[:, ::-1].astype(float)
        return cls(pos, idx, s)

    @classmethod
    def from_positions(
        cls,
        positions,
        indices=None,
        spacing: float | None = None,
    ) -> ArrayLayout:
        """Explicit list of cell positions ``(n, 2)`` in metres.

        ``spacing`` defaults to the median nearest-neighbour distance. ``indices``
        (``(n, 2)`` ints, ``(row, col)``) default to ``round(y / spacing),
        round(x / spacing)``; they must be unique (a ValueError asks for explicit
        indices otherwise).
        """
        try:
            pos = np.asarray(positions, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("positions: must be an (n, 2) array of numbers") from None
        if pos.ndim != 2 or pos.shape[1] != 2 or pos.shape[0] < 1:
            raise ValueError(f"positions: must have shape (n, 2) with n >= 1, got {pos.shape}")
        if not np.all(np.isfinite(pos)):
            raise ValueError("positions: must be finite")
        if spacing is None:
            if len(pos) < 2:
                raise ValueError("spacing: must be given for a single-cell layout")
            s = median_nn_distance(pos)
            if s <= 0.0:
                raise ValueError("positions: cells must not coincide (median spacing is 0)")
        else:
            s = _check_spacing(spacing)
        uniq = np.unique(pos, axis=0)
        if len(uniq) != len(pos):
            raise ValueError("positions: two cells have the same position")
        if indices is None:
            idx = np.stack([np.rint(pos[:, 1] / s), np.rint(pos[:, 0] / s)], axis=1)
            idx = idx.astype(np.int64)
            if len(np.unique(idx, axis=0)) != len(idx):
                raise ValueError(
                    "indices: cannot derive unique (row, col) indices by rounding "
                    "position / spacing; pass indices explicitly"
                )
        else:
            try:
                idx_f = np.asarray(indices)
            except (TypeError, ValueError):
                raise ValueError("indices: must be an (n, 2) integer array") from None
            if idx_f.shape != pos.shape:
                raise ValueError(f"indices: must have shape {pos.shape}, got {idx_f.shape}")
            if not np.issubdtype(idx_f.dtype, np.integer) and (
                not np.all(np.isfinite(idx_f)) or np.any(idx_f != np.rint(idx_f))
            ):
                raise ValueError("indices: must be integers")
            idx = idx_f.astype(np.int64)
            if len(np.unique(idx, axis=0)) != len(idx):
                raise ValueError("indices: (row, col) indices must be unique")
        return cls(pos, idx, s)

    @classmethod
    def mdms18(cls, spacing: float = 0.12) -> ArrayLayout:
        """The 18-cell prototype of the paper (§1.1): 3 rows x 6 columns."""
        return cls.grid(3, 6, spacing)

    # ------------------------------------------------------------------ queries
    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return int(self.positions.shape[0])

    def __len__(self) -> int:
        return self.n_cells

    def __repr__(self) -> str:
        return (
            f"ArrayLayout(n_cells={self.n_cells}, spacing={self.spacing:g}, bounds={self.bounds})"
        )

    def cell_at(self, row: int, col: int) -> int | None:
        """Index of the cell with grid index ``(row, col)``, or None."""
        if self._by_index is None:
            d = {(int(r), int(c)): i for i, (r, c) in enumerate(self.indices)}
            object.__setattr__(self, "_by_index", d)
        return self._by_index.get((int(row), int(col)))

    def cells_in_box(self, xmin: float, ymin: float, xmax: float, ymax: float) -> np.ndarray:
        """Sorted indices of cells with ``xmin <= x <= xmax`` and ``ymin <= y <= ymax``.

        Bucket-grid lookup: the cost is proportional to the number of buckets the box
        overlaps, not to ``n_cells``.
        """
        if not (xmin <= xmax and ymin <= ymax):
            return np.empty(0, dtype=np.int64)
        b = self._bucket
        ox, oy = self._origin
        bx0 = max(int(np.floor((xmin - ox) / b)), 0)
        by0 = max(int(np.floor((ymin - oy) / b)), 0)
        bx1 = min(int(np.floor((xmax - ox) / b)), self._nbx - 1)
        by1 = min(int(np.floor((ymax - oy) / b)), self._nby - 1)
        if bx0 > bx1 or by0 > by1:
            return np.empty(0, dtype=np.int64)
        cand = self._table[by0 : by1 + 1, bx0 : bx1 + 1].ravel()
        cand = cand[cand >= 0]
        p = self.positions[cand]
        keep = (p[:, 0] >= xmin) & (p[:, 0] <= xmax) & (p[:, 1] >= ymin) & (p[:, 1] <= ymax)
        out = cand[keep]
        out.sort()
        return out

    # ------------------------------------------------------------------ internals
    def _build_buckets(self, lo: np.ndarray, hi: np.ndarray) -> None:
        n = len(self.positions)
        b = self.spacing
        # Anchor so that lattice cells sit at bucket centres (robust floor()).
        origin = lo - 0.5 * b
        while True:
            nbx = int(np.floor((hi[0] - origin[0]) / b)) + 1
            nby = int(np.floor((hi[1] - origin[1]) / b)) + 1
            if nbx * nby <= 4 * n + 16:
                break
            b *= 2.0
            origin = lo - 0.5 * b
        if n:
            bx = np.clip(np.floor((self.positions[:, 0] - origin[0]) / b).astype(int), 0, nbx - 1)
            by = np.clip(np.floor((self.positions[:, 1] - origin[1]) / b).astype(int), 0, nby - 1)
            flat = by * nbx + bx
            counts = np.bincount(flat, minlength=nbx * nby)
            k = int(counts.max())
            table = np.full((nby * nbx, k), -1, dtype=np.int64)
            order = np.argsort(flat, kind="stable")
            starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
            slot = np.arange(n) - starts[flat[order]]
            table[flat[order], slot] = order
            table = table.reshape(nby, nbx, k)
        else:
            table = np.full((1, 1, 1), -1, dtype=np.int64)
            nbx = nby = 1
        table.setflags(write=False)
        object.__setattr__(self, "_bucket", float(b))
        object.__setattr__(self, "_origin", (float(origin[0]), float(origin[1])))
        object.__setattr__(self, "_nbx", nbx)
        object.__setattr__(self, "_nby", nby)
        object.__setattr__(self, "_table", table)
