"""Four-neighbour topology from grid indices, holes and mounting rotations."""

from __future__ import annotations

import numpy as np
import pytest

from cellnet import Port, Topology, array_direction, own_port, rng

STEP = {0: (1, 0), 1: (0, 1), 2: (-1, 0), 3: (0, -1)}  # array N, E, S, W as (drow, dcol)


def grid(rows, cols, holes=()):
    return [(r, c) for r in range(rows) for c in range(cols) if (r, c) not in holes]


def test_full_grid_link_counts():
    rows, cols = 3, 6
    topo = Topology.from_grid(grid(rows, cols))
    assert len(topo.links) == rows * (cols - 1) + cols * (rows - 1)
    corner = topo.cell_at(0, 0)
    assert topo.ports(corner) == (Port.N, Port.E)
    assert topo.neighbours(corner) == {
        Port.N: (topo.cell_at(1, 0), Port.S),
        Port.E: (topo.cell_at(0, 1), Port.W),
    }
    mid = topo.cell_at(1, 2)
    assert len(topo.ports(mid)) == 4


def test_holes_remove_links():
    topo = Topology.from_grid(grid(3, 3, holes=[(1, 1)]))
    assert topo.cell_at(1, 1) is None
    assert len(topo.links) == 12 - 4
    assert topo.ports(topo.cell_at(0, 1)) == (Port.E, Port.W)


def test_rotations_relabel_ports_consistently():
    g = rng(3, "test-topology")
    idx = grid(5, 5, holes=[(2, 2), (0, 4)])
    rot = [int(k) for k in g.integers(0, 4, len(idx))]
    topo = Topology.from_grid(idx, rot)
    for a, (r, c) in enumerate(idx):
        for p, (b, q) in topo.neighbours(a).items():
            d = (p - rot[a]) % 4  # array direction of own port p
            dr, dc = STEP[d]
            assert idx[b] == (r + dr, c + dc)
            # the neighbour's port q faces back, the opposite array direction
            assert (q - rot[b]) % 4 == (d + 2) % 4
            assert topo.neighbours(b)[q] == (a, p)
            assert topo.array_direction(a, p) == d
            assert topo.port_towards(a, d) == p
    # a cell turned a quarter turn CCW: its own E faces array N
    assert array_direction(Port.E, 1) == Port.N
    assert own_port(Port.N, 1) == Port.E


def test_link_names_are_stable_and_unique():
    topo = Topology.from_grid(grid(3, 4))
    names = {topo.direction_name(link.a, link.port_a) for link in topo.links}
    names |= {topo.direction_name(link.b, link.port_b) for link in topo.links}
    assert len(names) == 2 * len(topo.links)
    shuffled = list(np.random.default_rng(0).permutation(grid(3, 4)))
    topo2 = Topology.from_grid([tuple(int(v) for v in rc) for rc in shuffled])
    names2 = {topo2.direction_name(link.a, link.port_a) for link in topo2.links}
    names2 |= {topo2.direction_name(link.b, link.port_b) for link in topo2.links}
    assert names == names2


def test_from_layout_duck_typed():
    class L:
        indices = np.array(grid(2, 2))

    assert Topology.from_layout(L()).n_cells == 4


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"indices": [(0, 0), (0, 0)]}, "duplicate"),
        ({"indices": [(0, 0.5)]}, r"indices\[0\]"),
        ({"indices": [(0, 0)], "rotations": [4]}, r"rotations\[0\]"),
        ({"indices": [(0, 0)], "rotations": [0, 1]}, "rotations"),
        ({"indices": 5}, "indices"),
    ],
)
def test_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Topology.from_grid(**kwargs)
    with pytest.raises(ValueError, match="cell"):
        Topology.from_grid([(0, 0)]).neighbours(3)


@pytest.mark.parametrize("dtype", [np.int64, np.int32, np.uint16])
def test_an_integer_array_of_indices_is_the_list_of_pairs(dtype):
    """Indices given as an (n, 2) integer array (a layout's, checked as a whole) make the
    topology the same pairs give as Python ints (checked one by one): indices, their
    types, links, neighbours, direction names."""
    gen = np.random.default_rng(3)
    pairs = [(r, c) for r in range(7) for c in range(6) if gen.random() > 0.2]
    rot = [int(k) for k in gen.integers(0, 4, len(pairs))]
    fast = Topology.from_grid(np.array(pairs, dtype=dtype), rot)
    plain = Topology.from_grid(pairs, rot)
    assert fast.indices == plain.indices and fast.links == plain.links
    assert all(type(v) is int for rc in fast.indices for v in rc)
    for i in range(len(pairs)):
        assert fast.neighbours(i) == plain.neighbours(i)
        assert fast.ports(i) == plain.ports(i)
        for p in fast.ports(i):
            assert fast.direction_name(i, p) == plain.direction_name(i, int(p))
    with pytest.raises(ValueError, match="duplicate"):
        Topology.from_grid(np.array([(0, 0), (0, 0)], dtype=dtype))
    for bad in (np.array([(0, 0.5)]), np.array([(True, False)]), np.zeros((2, 3), dtype=int)):
        with pytest.raises(ValueError, match=r"indices\[0\] must be a \(row, col\) pair of ints"):
            Topology.from_grid(bad)


def test_port_arithmetic_and_cell_checks():
    """own_port / array_direction are Port((d ± k) % 4) for any ints and IntEnums; a cell
    index is accepted as an int or a numpy int in range and refused otherwise."""
    for d in [*range(-5, 9), Port.W]:
        for k in [*range(-4, 8), np.int64(2)]:
            assert own_port(d, k) is Port((int(d) + int(k)) % 4)
            assert array_direction(d, k) is Port((int(d) - int(k)) % 4)
    t = Topology.from_grid([(0, 0), (0, 1), (1, 0)])
    assert t.ports(np.int64(1)) == t.ports(1) == (Port.W,)
    for bad, text in [
        (3, r"in \[0, 2\]"),
        (-1, r"in \[0, 2\]"),
        (True, "must be an int"),
        (1.0, "int"),
    ]:
        with pytest.raises(ValueError, match=text):
            t.ports(bad)
    with pytest.raises(ValueError):
        t.direction_name(0, 7)
