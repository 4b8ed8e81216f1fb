"""Which cells lie under an object (the paper's "set of supports", §2 and §3.5).

Theory of operation
-------------------
The object's outline at pose ``(x, y, theta)`` is the polygon of
:meth:`plant.RigidObject.world_vertices`. Its axis-aligned bounding box is handed to
:meth:`plant.ArrayLayout.cells_in_box` (a bucket-grid lookup, so the cost does not
depend on the size of the array). The candidate cells are mapped into the object frame
(``q = R(-theta) (p - (x, y)) + cm``) and tested against the object-frame polygon.

Boundary rule
-------------
A cell is under the object if its position lies in the *closed* polygon grown by
``SUPPORT_TOL`` = 1e-9 m: cells exactly on an edge or a vertex count as supports, cells
more than 1e-9 m outside do not. For convex shapes the test is "signed distance to
every edge line >= -SUPPORT_TOL" (a mitred offset); for non-convex shapes it is
"inside (even-odd rule) or within SUPPORT_TOL of an edge". The two rules differ only
within 1e-9 m of a convex corner.

The cells returned here are the geometric supports. Whether each of them carries load
(lift-off, eq. 13 remark) is decided by :func:`plant.normal_forces`.
"""

from __future__ import annotations

import numpy as np

from .layout import ArrayLayout
from .shapes import RigidObject, _pose

__all__ = ["SUPPORT_TOL", "supports"]

SUPPORT_TOL = 1e-9
"""Boundary tolerance of the support test, metres (see module docstring)."""


class _Outline:
    """Per-object precomputed edge data for the support test (object frame)."""

    __slots__ = ("a", "cm", "convex", "e", "e2", "nrm", "offsets")

    def __init__(self, obj: RigidObject) -> None:
        v = np.asarray(obj.shape.vertices, dtype=float)
        self.cm = np.asarray(obj.cm, dtype=float)
        self.a = v  # edge start points
        self.e = np.roll(v, -1, axis=0) - v  # edge vectors (CCW)
        self.e2 = (self.e**2).sum(axis=1)
        length = np.sqrt(self.e2)
        # inward unit normal of a CCW polygon edge: rotate the edge by +90 degrees
        self.nrm = np.stack([-self.e[:, 1], self.e[:, 0]], axis=1) / length[:, None]
        self.offsets = (self.nrm * v).sum(axis=1)
        self.convex = obj.shape.convex

    def boundary_distance(self, q: np.ndarray) -> np.ndarray:
        """Distance of object-frame points ``q`` (c, 2) to the outline's edges."""
        ax, ay = self.a[:, 0], self.a[:, 1]
        qx, qy = q[:, :1], q[:, 1:]
        t = np.clip(((qx - ax) * self.e[:, 0] + (qy - ay) * self.e[:, 1]) / self.e2, 0.0, 1.0)
        dx = qx - ax - t * self.e[:, 0]
        dy = qy - ay - t * self.e[:, 1]
        return np.sqrt((dx * dx + dy * dy).min(axis=1))

    def crossing(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Boundary rule and its smooth crossing function at object-frame points q (c, 2).

        Returns ``(under, v)``: ``under`` is :meth:`inside` (the boundary rule) and ``v``
        a signed distance-like value with ``v >= 0`` exactly where ``under`` holds and
        ``|v|`` the distance (metres, 1-Lipschitz in q) to where the rule flips. Convex:
        ``v = min over edges of the signed edge distance + SUPPORT_TOL`` (the mitred
        offset of the rule itself; its sign *is* the rule, by Sterbenz's lemma the sum
        is exact near the flip). Non-convex: ``+-(distance to the boundary) + SUPPORT_TOL``
        with the sign of the even-odd test, forced to agree with the rule. Used to
        certify cells (``|dq| < |v|``: no flip) and to locate support switches.
        """
        if self.convex:
            v = (q @ self.nrm.T - self.offsets).min(axis=1) + SUPPORT_TOL
            return v >= 0.0, v
        under = self.inside(q)
        dist = self.boundary_distance(q)
        ax, ay = self.a[:, 0], self.a[:, 1]
        bx, by = ax + self.e[:, 0], ay + self.e[:, 1]
        qx, qy = q[:, :1], q[:, 1:]
        straddle = (ay > qy) != (by > qy)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = ax + (qy - ay) * (bx - ax) / (by - ay)
        odd = (np.count_nonzero(straddle & (qx < xint), axis=1) % 2) == 1
        v = np.where(odd, dist, -dist) + SUPPORT_TOL
        v = np.where(under, np.abs(v), -np.maximum(np.abs(v), 1e-300))
        return under, v

    def inside(self, q: np.ndarray) -> np.ndarray:
        """Boolean mask: object-frame points ``q`` (c, 2) under the closed outline."""
        if self.convex:
            sd = q @ self.nrm.T - self.offsets  # (c, m) signed distance, >= 0 inside
            return np.all(sd >= -SUPPORT_TOL, axis=1)
        ax, ay = self.a[:, 0], self.a[:, 1]
        bx, by = ax + self.e[:, 0], ay + self.e[:, 1]
        qx, qy = q[:, :1], q[:, 1:]
        straddle = (ay > qy) != (by > qy)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = ax + (qy - ay) * (bx - ax) / (by - ay)
        crossings = np.count_nonzero(straddle & (qx < xint), axis=1)
        inside = (crossings % 2) == 1
        t = ((qx - ax) * self.e[:, 0] + (qy - ay) * self.e[:, 1]) / self.e2
        t = np.clip(t, 0.0, 1.0)
        dx = qx - ax - t * self.e[:, 0]
        dy = qy - ay - t * self.e[:, 1]
        near = np.any(dx * dx + dy * dy <= SUPPORT_TOL * SUPPORT_TOL, axis=1)
        return inside | near


_OUTLINE_CACHE: dict[int, tuple[RigidObject, _Outline]] = {}


def _outline(obj: RigidObject) -> _Outline:
    hit = _OUTLINE_CACHE.get(id(obj))
    if hit is not None and hit[0] is obj:
        return hit[1]
    o = _Outline(obj)
    if len(_OUTLINE_CACHE) > 256:
        _OUTLINE_CACHE.clear()
    _OUTLINE_CACHE[id(obj)] = (obj, o)
    return o


def _supports_xyt(
    layout: ArrayLayout, outline: _Outline, x: float, y: float, th: float
) -> np.ndarray:
    """Fast path used by the integrator (no validation)."""
    ct, st = np.cos(th), np.sin(th)
    d = outline.a - outline.cm
    wx = ct * d[:, 0] - st * d[:, 1] + x
    wy = st * d[:, 0] + ct * d[:, 1] + y
    tol = SUPPORT_TOL
    cand = layout.cells_in_box(wx.min() - tol, wy.min() - tol, wx.max() + tol, wy.max() + tol)
    if cand.size == 0:
        return cand
    p = layout.positions[cand]
    px = p[:, 0] - x
    py = p[:, 1] - y
    q = np.empty((cand.size, 2))
    q[:, 0] = ct * px + st * py + outline.cm[0]
    q[:, 1] = -st * px + ct * py + outline.cm[1]
    return cand[outline.inside(q)]


def _supports_with_clearance(
    layout: ArrayLayout, outline: _Outline, x: float, y: float, th: float, margin: float
) -> tuple[np.ndarray, float]:
    """Supports and the clearance: the smallest distance from any cell within ``margin``
    of the outline's bounding box to the outline's boundary, minus 2 SUPPORT_TOL
    (inf if there is none). While every point of the object moves less than the
    clearance (and less than ``margin``) the set of supports cannot change."""
    ct, st = np.cos(th), np.sin(th)
    d = outline.a - outline.cm
    wx = ct * d[:, 0] - st * d[:, 1] + x
    wy = st * d[:, 0] + ct * d[:, 1] + y
    cand = layout.cells_in_box(
        wx.min() - margin, wy.min() - margin, wx.max() + margin, wy.max() + margin
    )
    if cand.size == 0:
        return cand, np.inf
    p = layout.positions[cand]
    px = p[:, 0] - x
    py = p[:, 1] - y
    q = np.empty((cand.size, 2))
    q[:, 0] = ct * px + st * py + outline.cm[0]
    q[:, 1] = -st * px + ct * py + outline.cm[1]
    clearance = float(outline.boundary_distance(q).min()) - 2.0 * SUPPORT_TOL
    return cand[outline.inside(q)], clearance


def supports(layout: ArrayLayout, obj: RigidObject, pose) -> np.ndarray:
    """Sorted indices of the cells under ``obj`` at ``pose = (x, y, theta)`` of its CM.

    Uses :meth:`ArrayLayout.cells_in_box` (never scans the whole array). Boundary
    rule: closed polygon grown by ``SUPPORT_TOL`` (module docstring).
    """
    if not isinstance(layout, ArrayLayout):
        raise ValueError(f"layout: must be a plant.ArrayLayout, got {type(layout).__name__}")
    if not isinstance(obj, RigidObject):
        raise ValueError(f"obj: must be a plant.RigidObject, got {type(obj).__name__}")
    x, y, th = _pose(pose)
    return _supports_xyt(layout, _outline(obj), x, y, th)
