"""plant.shapes: area, centroid and inertia against closed forms; validation."""

import numpy as np
import pytest

from plant import GRAVITY, RigidObject, Shape


def test_rectangle_inertia_closed_form():
    s = Shape.rectangle(0.37, 0.25)
    assert s.area == pytest.approx(0.37 * 0.25)
    assert s.centroid == pytest.approx([0, 0], abs=1e-15)
    o = RigidObject("box", s, 2.0)
    assert pytest.approx(2.0 * (0.37**2 + 0.25**2) / 12) == o.J
    assert o.weight == pytest.approx(2.0 * GRAVITY)


def test_polygon_orientation_and_l_shape_by_decomposition():
    cw = [[0, 0], [0, 3], [1, 3], [1, 1], [2, 1], [2, 0]]  # clockwise L
    s = Shape.polygon(cw)
    x, y = s.vertices[:, 0], s.vertices[:, 1]
    assert (x * np.roll(y, -1) - np.roll(x, -1) * y).sum() > 0  # stored CCW
    # L = [0,1]x[0,3] + [1,2]x[0,1]
    a1, c1 = 3.0, np.array([0.5, 1.5])
    a2, c2 = 1.0, np.array([1.5, 0.5])
    assert s.area == pytest.approx(4.0)
    c = (a1 * c1 + a2 * c2) / 4
    assert s.centroid == pytest.approx(c)
    i1 = a1 * (1 + 9) / 12 + a1 * ((c1 - c) ** 2).sum()
    i2 = a2 * (1 + 1) / 12 + a2 * ((c2 - c) ** 2).sum()
    assert s.polar_moment == pytest.approx(i1 + i2)
    assert not s.convex
    o = RigidObject("L", s, 4.0)
    assert pytest.approx(i1 + i2) == o.J  # density 1


def test_cm_offset_uses_parallel_axis():
    s = Shape.rectangle(1.0, 1.0)
    o = RigidObject("o", s, 3.0, cm=(0.2, 0.1))
    assert pytest.approx(3.0 * (2 / 12 + 0.05)) == o.J
    v = o.world_vertices((1.0, 2.0, np.pi / 2))
    # vertex (-0.5,-0.5) relative to cm is (-0.7,-0.6); rotated by 90deg -> (0.6,-0.7)
    assert v[0] == pytest.approx([1.6, 1.3])


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: Shape.rectangle(0, 1), "width"),
        (lambda: Shape.rectangle(1, -2), "height"),
        (lambda: Shape.polygon([[0, 0], [1, 0]]), "vertices"),
        (lambda: Shape.polygon([[0, 0], [1, 0], [2, 0]]), "vertices"),
        (lambda: Shape.polygon([[0, 0], [2, 2], [2, 0], [0, 1]]), "self-intersecting"),
        (lambda: Shape.polygon([[0, 0], [1, 0], [1, 0], [0, 1]]), "vertices"),
        (lambda: RigidObject("o", Shape.rectangle(1, 1), 0.0), "mass"),
        (lambda: RigidObject("o", Shape.rectangle(1, 1), 1.0, J=-1), "J"),
        (lambda: RigidObject(3, Shape.rectangle(1, 1), 1.0), "name"),
    ],
)
def test_validation(make, name):
    with pytest.raises(ValueError, match=name):
        make()
