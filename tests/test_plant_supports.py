"""plant.supports: boundary rule and agreement with an independent point-in-polygon test."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path

from plant import SUPPORT_TOL, ArrayLayout, RigidObject, Shape, supports

GRID = ArrayLayout.grid(12, 12, 0.1)
BOX = RigidObject("box", Shape.rectangle(0.37, 0.25), 1.0)
ELL = RigidObject(
    "L", Shape.polygon([[0, 0], [0.4, 0], [0.4, 0.1], [0.1, 0.1], [0.1, 0.3], [0, 0.3]]), 1.0
)


def test_boundary_rule_closed_with_tolerance():
    L = ArrayLayout.grid(5, 5, 0.1)
    sq = RigidObject("sq", Shape.rectangle(0.2, 0.2), 1.0)
    # box exactly spanning x in [0.1, 0.3], y in [0.1, 0.3]: edge and corner cells count
    s = supports(L, sq, (0.2, 0.2, 0.0))
    assert len(s) == 9
    # 1e-10 m outside (< SUPPORT_TOL): still supports; 1e-6 m outside: not
    assert len(supports(L, sq, (0.2 + 1e-10, 0.2, 0.0))) == 9
    assert len(supports(L, sq, (0.2 + 1e-6, 0.2, 0.0))) == 6
    assert SUPPORT_TOL == 1e-9


def _distance_to_boundary(q, verts):
    a = verts
    e = np.roll(verts, -1, axis=0) - verts
    d = q[:, None, :] - a[None]
    t = np.clip((d * e).sum(-1) / (e * e).sum(-1), 0, 1)
    return np.linalg.norm(d - t[..., None] * e, axis=-1).min(axis=1)


@settings(max_examples=80, deadline=None)
@given(
    st.floats(0.2, 1.0), st.floats(0.2, 1.0), st.floats(-np.pi, np.pi), st.sampled_from([BOX, ELL])
)
def test_matches_independent_point_in_polygon(x, y, th, obj):
    got = supports(GRID, obj, (x, y, th))
    verts = obj.world_vertices((x, y, th))
    pts = GRID.positions
    inside = Path(verts).contains_points(pts)
    far = _distance_to_boundary(pts, verts) > 1e-7
    expect = np.flatnonzero(inside & far)
    assert set(expect) <= set(got)
    assert set(got) - set(expect) <= set(np.flatnonzero(~far))
    assert np.all(np.diff(got) > 0)


def test_validation():
    with pytest.raises(ValueError, match="pose"):
        supports(GRID, BOX, (0, 0))
    with pytest.raises(ValueError, match="layout"):
        supports(None, BOX, (0, 0, 0))
    with pytest.raises(ValueError, match="obj"):
        supports(GRID, "box", (0, 0, 0))
