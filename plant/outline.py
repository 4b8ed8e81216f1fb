"""An object's outline prepared for the support test: the boundary rule and its crossing function.

Rules
-----
- Everything that decides whether a point of the object frame is "under the object"
  lives here: the support test (:func:`plant.supports`), the integrator's step-end
  certificates and its switch location all evaluate this rule and nothing else.
- Boundary rule: a point is under the object if it lies in the *closed* polygon grown
  by ``SUPPORT_TOL`` = 1e-9 m: points exactly on an edge or a vertex count, points more
  than 1e-9 m outside do not. Convex outlines: "signed distance to every edge line
  >= -SUPPORT_TOL" (a mitred offset). Non-convex outlines: "inside (even-odd rule) or
  within SUPPORT_TOL of an edge". The two differ only within 1e-9 m of a convex corner.
- The outline is built once per :class:`plant.RigidObject` (its ``outline``
  attribute) and never changes.

Theory of operation
-------------------
The vertices are stored counter-clockwise in the object frame, so the inward normal of
edge ``e`` is ``e`` turned by +90 degrees. The crossing function (:meth:`Outline.crossing`)
is a signed, 1-Lipschitz distance-like value ``v`` with ``v >= 0`` exactly where the
rule holds and ``|v|`` the distance to where it flips: the integrator certifies that a
cell cannot flip while it moves less than ``|v|`` relative to the object, and finds
the instant a cell crosses as a root of ``v`` (paper §3.5: the supports change when a
cell enters or leaves the outline).
"""

from __future__ import annotations

import numpy as np

from .frames import to_world

__all__ = ["SUPPORT_TOL", "Outline"]

SUPPORT_TOL = 1e-9
"""Boundary tolerance of the support test, metres (see the module docstring)."""


class Outline:
    """Edge data of one object's outline in its own frame (built once per object).

    Attributes: ``vertices`` (m, 2) edge start points (counter-clockwise), ``cm`` (2,)
    the centre of mass, ``rel`` = ``vertices - cm``, ``edges`` (m, 2) edge vectors,
    ``edge_len2`` their squared lengths, ``normals`` (m, 2) inward unit normals,
    ``offsets`` (m,) ``normals . vertices`` (a point q has the signed edge distances
    ``normals @ q - offsets``, >= 0 inside), ``convex``, ``radius`` / ``radius_sq``
    the largest distance from the CM to a vertex (and its square).
    """

    __slots__ = (
        "cm",
        "convex",
        "edge_len2",
        "edges",
        "normals",
        "offsets",
        "radius",
        "radius_sq",
        "rel",
        "vertices",
    )

    def __init__(self, vertices, cm, convex: bool) -> None:
        v = np.asarray(vertices, dtype=float)
        self.cm = np.asarray(cm, dtype=float)
        self.vertices = v
        self.rel = v - self.cm
        self.edges = np.roll(v, -1, axis=0) - v  # CCW
        self.edge_len2 = (self.edges**2).sum(axis=1)
        length = np.sqrt(self.edge_len2)
        # inward unit normal of a CCW polygon edge: rotate the edge by +90 degrees
        self.normals = np.stack([-self.edges[:, 1], self.edges[:, 0]], axis=1) / length[:, None]
        self.offsets = (self.normals * v).sum(axis=1)
        self.convex = bool(convex)
        r2 = ((v - self.cm) ** 2).sum(axis=1).max()
        self.radius_sq = float(r2)
        self.radius = float(np.sqrt(r2))
        for a in (self.rel, self.edges, self.edge_len2, self.normals, self.offsets):
            a.setflags(write=False)  # shared by every user of the object

    def world_box(self, x, y, ct, st) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the outline at a pose (``ct, st`` = cos, sin)."""
        wx, wy = to_world(self.rel, x, y, ct, st)
        return wx.min(), wy.min(), wx.max(), wy.max()

    def _edge_dist2(self, q: np.ndarray) -> np.ndarray:
        """(c, m) squared distances of object-frame points ``q`` (c, 2) to each edge."""
        ax, ay = self.vertices[:, 0], self.vertices[:, 1]
        ex, ey = self.edges[:, 0], self.edges[:, 1]
        qx, qy = q[:, :1], q[:, 1:]
        t = np.clip(((qx - ax) * ex + (qy - ay) * ey) / self.edge_len2, 0.0, 1.0)
        dx = qx - ax - t * ex
        dy = qy - ay - t * ey
        return dx * dx + dy * dy

    def _odd(self, q: np.ndarray) -> np.ndarray:
        """Even-odd rule: True where a ray from ``q`` (c, 2) towards +x crosses an odd
        number of edges."""
        ax, ay = self.vertices[:, 0], self.vertices[:, 1]
        bx, by = ax + self.edges[:, 0], ay + self.edges[:, 1]
        qx, qy = q[:, :1], q[:, 1:]
        straddle = (ay > qy) != (by > qy)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = ax + (qy - ay) * (bx - ax) / (by - ay)
        return (np.count_nonzero(straddle & (qx < xint), axis=1) % 2) == 1

    def boundary_distance(self, q: np.ndarray) -> np.ndarray:
        """Distance of object-frame points ``q`` (c, 2) to the outline's edges."""
        return np.sqrt(self._edge_dist2(q).min(axis=1))

    def inside(self, q: np.ndarray) -> np.ndarray:
        """The boundary rule: boolean mask of object-frame points ``q`` (c, 2) under the
        closed outline grown by ``SUPPORT_TOL``."""
        if self.convex:
            sd = q @ self.normals.T - self.offsets  # (c, m) signed distance, >= 0 inside
            return np.all(sd >= -SUPPORT_TOL, axis=1)
        near = np.any(self._edge_dist2(q) <= SUPPORT_TOL * SUPPORT_TOL, axis=1)
        return self._odd(q) | near

    def crossing(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Boundary rule and its crossing function at object-frame points q (c, 2).

        Returns ``(under, v)``: ``under`` is :meth:`inside` (the boundary rule) and ``v``
        a signed distance-like value with ``v >= 0`` exactly where ``under`` holds and
        ``|v|`` the distance (metres, 1-Lipschitz in q) to where the rule flips. Convex:
        ``v = min over edges of the signed edge distance + SUPPORT_TOL`` (the mitred
        offset of the rule itself; its sign *is* the rule, and by Sterbenz's lemma the
        sum is exact near the flip). Non-convex: ``+-(distance to the boundary) +
        SUPPORT_TOL`` with the sign of the even-odd test, forced to agree with the rule.
        """
        if self.convex:
            v = (q @ self.normals.T - self.offsets).min(axis=1) + SUPPORT_TOL
            return v >= 0.0, v
        d2 = self._edge_dist2(q)
        odd = self._odd(q)
        under = odd | np.any(d2 <= SUPPORT_TOL * SUPPORT_TOL, axis=1)
        dist = np.sqrt(d2.min(axis=1))
        v = np.where(odd, dist, -dist) + SUPPORT_TOL
        v = np.where(under, np.abs(v), -np.maximum(np.abs(v), 1e-300))
        return under, v
