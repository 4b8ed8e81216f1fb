"""Object shapes and rigid objects riding on the array.

Theory of operation
-------------------
A :class:`Shape` is a simple polygon given by its vertices in the *object frame*,
stored counter-clockwise. Its area, centroid and polar second moment of area are
computed exactly from the vertices with the shoelace formulas (Green's theorem):

    A    = 1/2 sum(x_i y_{i+1} - x_{i+1} y_i)
    c    = 1/(6A) sum((v_i + v_{i+1}) (x_i y_{i+1} - x_{i+1} y_i))
    I_o  = 1/12 sum((x_i y_{i+1} - x_{i+1} y_i)(x_i^2 + x_i x_{i+1} + x_{i+1}^2
                                               + y_i^2 + y_i y_{i+1} + y_{i+1}^2))

``polar_moment`` is the polar second moment about the centroid
(``I_o - A |c|^2``, m^4).

A :class:`RigidObject` adds mass, the centre of mass ``cm`` (object frame, default:
the centroid) and the rotational inertia ``J`` about the CM (default: uniform density
over the shape, ``J = m/A * (polar_moment + A |cm - c|^2)``). A pose
``(x, y, theta)`` always gives the world position of the CM and the rotation of the
object frame (radians, counter-clockwise); a vertex ``v`` is at
``R(theta) (v - cm) + (x, y)`` in the world (:mod:`plant.frames`). The bottom of the
object is the flat plane of the paper's model (§2, "The bottom of the object is flat").
"""

from __future__ import annotations

import numpy as np

from . import _checks as checks
from .frames import to_world
from .outline import Outline
from .simple_polygon import first_meeting

__all__ = ["GRAVITY", "RigidObject", "Shape", "convex_hull"]

GRAVITY = 9.81
"""Gravitational acceleration used for object weights, m/s^2."""


def convex_hull(P) -> np.ndarray:
    """The convex hull of the points P (k, 2), counter-clockwise (monotone chain; collinear
    points dropped): the hull of the array (:mod:`plant.support_sets`) and an object's
    collision outline (:mod:`plant.contacts`)."""
    pts = sorted({(float(x), float(y)) for x, y in P})

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


class Shape:
    """A simple polygon in the object frame (vertices stored counter-clockwise).

    Attributes: ``vertices`` (m, 2), ``area`` (m^2), ``centroid`` (2,),
    ``polar_moment`` (m^4, about the centroid), ``convex`` (bool), ``radius``
    (largest distance from the centroid to a vertex).
    """

    __slots__ = ("area", "centroid", "convex", "kind", "polar_moment", "radius", "vertices")

    def __init__(self, vertices, kind: str = "polygon") -> None:
        v = self._validate(vertices)
        x, y = v[:, 0], v[:, 1]
        xn, yn = np.roll(x, -1), np.roll(y, -1)
        cross = x * yn - xn * y
        a2 = cross.sum()
        if a2 < 0:
            v = v[::-1].copy()
            x, y = v[:, 0], v[:, 1]
            xn, yn = np.roll(x, -1), np.roll(y, -1)
            cross = x * yn - xn * y
            a2 = cross.sum()
        area = 0.5 * a2
        cx = ((x + xn) * cross).sum() / (3.0 * a2)
        cy = ((y + yn) * cross).sum() / (3.0 * a2)
        i_o = (cross * (x * x + x * xn + xn * xn + y * y + y * yn + yn * yn)).sum() / 12.0
        polar = i_o - area * (cx * cx + cy * cy)
        # convexity: every turn is a left turn (or straight)
        e = np.roll(v, -1, axis=0) - v
        turn = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        scale = float(np.abs(e).max()) ** 2
        convex = bool(np.all(turn >= -1e-12 * scale))
        v.setflags(write=False)
        c = np.array([cx, cy])
        c.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "area", float(area))
        object.__setattr__(self, "centroid", c)
        object.__setattr__(self, "polar_moment", float(polar))
        object.__setattr__(self, "convex", convex)
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "radius", float(np.sqrt(((v - c) ** 2).sum(axis=1)).max()))

    def __setattr__(self, name, value):
        raise AttributeError("Shape is immutable")

    def __reduce__(self):
        return (Shape, (np.array(self.vertices), self.kind))

    def __repr__(self) -> str:
        return f"Shape({self.kind}, {len(self.vertices)} vertices, area={self.area:g})"

    @staticmethod
    def _validate(vertices) -> np.ndarray:
        try:
            v = np.array(vertices, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("vertices: must be an (m, 2) array of numbers") from None
        if v.ndim != 2 or v.shape[1] != 2:
            raise ValueError(f"vertices: must have shape (m, 2), got {v.shape}")
        if v.shape[0] < 3:
            raise ValueError(f"vertices: a polygon needs at least 3 vertices, got {v.shape[0]}")
        if not np.all(np.isfinite(v)):
            raise ValueError("vertices: must be finite")
        e = np.roll(v, -1, axis=0) - v
        lengths = np.hypot(e[:, 0], e[:, 1])
        scale = float(lengths.max())
        if scale <= 0.0 or np.any(lengths <= 1e-12 * scale):
            raise ValueError("vertices: repeated consecutive vertices (zero-length edge)")
        x, y = v[:, 0], v[:, 1]
        a2 = float((x * np.roll(y, -1) - np.roll(x, -1) * y).sum())
        if abs(a2) <= 1e-12 * scale * scale:
            raise ValueError("vertices: degenerate polygon (zero area)")
        hit = first_meeting(v, 1e-12 * scale * scale)
        if hit is not None:
            i, j = hit
            raise ValueError(f"vertices: polygon is self-intersecting (edges {i} and {j} cross)")
        return v

    @classmethod
    def rectangle(cls, width: float, height: float) -> Shape:
        """Rectangle centred at the origin, ``width`` along the object x axis."""
        w = checks.positive(width, "width") / 2.0
        h = checks.positive(height, "height") / 2.0
        return cls([[-w, -h], [w, -h], [w, h], [-w, h]], kind="rectangle")

    @classmethod
    def polygon(cls, vertices) -> Shape:
        """Simple polygon, vertices in the object frame in either orientation."""
        return cls(vertices, kind="polygon")

    def world_vertices(self, pose, cm=None) -> np.ndarray:
        """World coordinates ``R(theta) (v - cm) + (x, y)`` of the vertices.

        ``pose = (x, y, theta)`` places the point ``cm`` of the object frame (default:
        the centroid) at ``(x, y)``.
        """
        x, y, th = checks.pose(pose)
        c = self.centroid if cm is None else np.asarray(cm, dtype=float)
        d = self.vertices - c
        out = np.empty_like(d)
        out[:, 0], out[:, 1] = to_world(d, x, y, np.cos(th), np.sin(th))
        return out


class RigidObject:
    """A rigid object: a :class:`Shape`, its mass, centre of mass and inertia.

    Parameters
    ----------
    name : str
    shape : Shape
    mass : float, kg (> 0)
    cm : (2,) object-frame centre of mass, default the centroid of the shape
    J : float, rotational inertia about the CM, kg m^2; default uniform density over
        the shape (parallel-axis theorem if ``cm`` is not the centroid)

    ``outline`` is the shape prepared for the support test (:class:`plant.outline.Outline`,
    edge data relative to ``cm``), built once here and shared by every user of the object.
    """

    __slots__ = ("J", "cm", "mass", "name", "outline", "shape")

    def __init__(self, name: str, shape: Shape, mass: float, cm=None, J: float | None = None):
        if not isinstance(name, str):
            raise ValueError(f"name: must be a string, got {name!r}")
        if not isinstance(shape, Shape):
            raise ValueError(f"shape: must be a plant.Shape, got {type(shape).__name__}")
        m = checks.positive(mass, "mass")
        if cm is None:
            c = np.array(shape.centroid, dtype=float)
        else:
            c = checks.finite_vector(
                cm, 2, "cm", "(x, y) in the object frame", "two finite numbers"
            )
        c.setflags(write=False)
        if J is None:
            d2 = float(((c - shape.centroid) ** 2).sum())
            inertia = m / shape.area * (shape.polar_moment + shape.area * d2)
        else:
            inertia = checks.positive(J, "J")
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "mass", m)
        object.__setattr__(self, "cm", c)
        object.__setattr__(self, "J", float(inertia))
        object.__setattr__(self, "outline", Outline(shape.vertices, c, shape.convex))

    def __setattr__(self, name, value):
        raise AttributeError("RigidObject is immutable")

    def __reduce__(self):
        return (RigidObject, (self.name, self.shape, self.mass, np.array(self.cm), self.J))

    def __repr__(self) -> str:
        return (
            f"RigidObject({self.name!r}, {self.shape!r}, mass={self.mass:g}, "
            f"cm=({self.cm[0]:g}, {self.cm[1]:g}), J={self.J:g})"
        )

    @property
    def weight(self) -> float:
        """Weight ``mass * GRAVITY``, N (the paper's W)."""
        return self.mass * GRAVITY

    def world_vertices(self, pose) -> np.ndarray:
        """World vertices of the outline at ``pose = (x, y, theta)`` of the CM."""
        return self.shape.world_vertices(pose, cm=self.cm)
