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


@settings(max_examples=60, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(-np.pi, np.pi))
def test_object_and_world_frames_are_inverse_maps(x, y, th):
    """plant.frames: to_object undoes to_world; the scalar form is the vectorised one."""
    from plant.frames import point_to_object, to_object, to_world

    ol = ELL.outline
    ct, st_ = np.cos(th), np.sin(th)
    wx, wy = to_world(ol.rel, x, y, ct, st_)
    assert np.allclose(np.stack([wx, wy], 1), ELL.world_vertices((x, y, th)), rtol=0, atol=1e-15)
    q = to_object(np.stack([wx, wy], 1), x, y, ct, st_, ol.cm)
    assert np.allclose(q, ol.vertices, rtol=0, atol=1e-12)
    for (px, py), qq in zip(np.stack([wx, wy], 1).tolist(), q.tolist(), strict=True):
        assert point_to_object(px, py, x, y, float(ct), float(st_), *ol.cm.tolist()) == tuple(qq)


def test_outline_is_built_once_per_object():
    """The support test's edge data lives on the object (no module-level cache)."""
    import plant.supports

    assert BOX.outline is BOX.outline and BOX.outline.convex and not ELL.outline.convex
    assert not any(isinstance(v, dict) for k, v in vars(plant.supports).items() if k.isupper())
    assert not BOX.outline.normals.flags.writeable
