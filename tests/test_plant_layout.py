"""plant.layout: lattice conventions, explicit lists, bucket-grid lookup vs brute force."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant import ArrayLayout


def test_grid_convention_and_holes():
    L = ArrayLayout.grid(3, 4, 0.1, holes=[(0, 1), (2, 3)])
    assert L.n_cells == len(L) == 10
    for (r, c), p in zip(L.indices, L.positions, strict=True):
        assert p == pytest.approx([0.1 * c, 0.1 * r])
    assert L.cell_at(0, 1) is None and L.cell_at(2, 3) is None
    i = L.cell_at(1, 2)
    assert tuple(L.indices[i]) == (1, 2)
    assert L.bounds == pytest.approx((0.0, 0.0, 0.3, 0.2))


def test_mdms18_is_3_by_6():
    L = ArrayLayout.mdms18()
    assert L.n_cells == 18 and L.spacing == 0.12
    assert set(map(tuple, L.indices)) == {(r, c) for r in range(3) for c in range(6)}
    assert L.positions[L.cell_at(2, 5)] == pytest.approx([0.6, 0.24])


def test_from_positions_spacing_and_indices():
    pos = np.array([[0.0, 0.0], [0.2, 0.0], [0.0, 0.2], [0.2, 0.2], [0.4, 0.0]])
    L = ArrayLayout.from_positions(pos)
    assert L.spacing == pytest.approx(0.2)
    assert L.cell_at(0, 2) == 4 and L.cell_at(1, 1) == 3
    with pytest.raises(ValueError, match="indices"):
        ArrayLayout.from_positions([[0, 0], [0.01, 0.0], [1, 1]], spacing=1.0)


def test_immutable():
    L = ArrayLayout.mdms18()
    with pytest.raises(AttributeError):
        L.spacing = 1.0
    with pytest.raises(ValueError):
        L.positions[0, 0] = 1.0


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(rows=0, cols=3, spacing=0.1), "rows"),
        (dict(rows=2, cols=-1, spacing=0.1), "cols"),
        (dict(rows=2, cols=2, spacing=0.0), "spacing"),
        (dict(rows=2, cols=2, spacing=0.1, holes=[(5, 0)]), "holes"),
    ],
)
def test_grid_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ArrayLayout.grid(**kwargs)


def test_from_positions_validation():
    with pytest.raises(ValueError, match="positions"):
        ArrayLayout.from_positions(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="positions"):
        ArrayLayout.from_positions([[0, 0], [0, 0], [1, 0]])
    with pytest.raises(ValueError, match="positions"):
        ArrayLayout.from_positions([[0, np.nan], [1, 0]])


def _brute(L, box):
    p = L.positions
    m = (p[:, 0] >= box[0]) & (p[:, 0] <= box[2]) & (p[:, 1] >= box[1]) & (p[:, 1] <= box[3])
    return np.flatnonzero(m)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=2, max_size=60, unique=True),
    st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(0, 3), st.floats(0, 3)),
)
def test_cells_in_box_matches_brute_force_explicit(points, box):
    pos = np.unique(np.round(np.array(points), 6), axis=0)
    if len(pos) < 2:
        return
    L = ArrayLayout.from_positions(pos, indices=np.stack([np.arange(len(pos))] * 2, 1))
    b = (box[0], box[1], box[0] + box[2], box[1] + box[3])
    assert np.array_equal(L.cells_in_box(*b), _brute(L, b))


def test_cells_in_box_lattice_edges_inclusive():
    L = ArrayLayout.grid(10, 10, 0.1)
    x0, y0 = L.positions[L.cell_at(3, 2)]
    x1 = L.positions[L.cell_at(3, 4)][0]
    got = L.cells_in_box(x0, y0, x1, y0)  # degenerate box on cell centres: inclusive
    assert np.array_equal(got, _brute(L, (x0, y0, x1, y0)))
    assert len(got) == 3
    assert L.cells_in_box(5, 5, 6, 6).size == 0
    assert L.cells_in_box(1, 1, 0, 0).size == 0
