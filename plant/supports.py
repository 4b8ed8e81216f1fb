"""Which cells lie under an object (the paper's "set of supports", §2 and §3.5).

Rules
-----
- The cells under an object are the cells whose positions satisfy the boundary rule of
  its outline (:mod:`plant.outline`: the closed polygon grown by ``SUPPORT_TOL``); cells
  exactly on an edge or a vertex count as supports.
- The cells returned here are the geometric supports. Whether each of them carries load
  (lift-off, eq. 13 remark) is decided by :func:`plant.normal_forces`.
- The lookup never scans the whole array: its cost does not depend on the array's size.

Theory of operation
-------------------
The outline's axis-aligned bounding box at pose ``(x, y, theta)`` is handed to
:meth:`plant.ArrayLayout.cells_in_box` (a bucket-grid lookup). The candidate cells are
mapped into the object frame (:func:`plant.frames.to_object`) and tested against the
object-frame outline (:meth:`plant.outline.Outline.inside`).
"""

from __future__ import annotations

import numpy as np

from ._checks import pose as as_pose
from .frames import to_object
from .layout import ArrayLayout
from .outline import SUPPORT_TOL, Outline
from .shapes import RigidObject

__all__ = ["SUPPORT_TOL", "supports", "supports_at"]


def supports_at(layout: ArrayLayout, outline: Outline, x: float, y: float, th: float) -> np.ndarray:
    """Sorted indices of the cells under ``outline`` at the pose ``(x, y, th)`` of its CM.

    The integrator's entry point: no argument validation (:func:`supports` validates)."""
    ct, st = np.cos(th), np.sin(th)
    tol = SUPPORT_TOL
    x0, y0, x1, y1 = outline.world_box(x, y, ct, st)
    cand = layout.cells_in_box(x0 - tol, y0 - tol, x1 + tol, y1 + tol)
    if cand.size == 0:
        return cand
    q = to_object(layout.positions[cand], x, y, ct, st, outline.cm)
    return cand[outline.inside(q)]


def supports(layout: ArrayLayout, obj: RigidObject, pose) -> np.ndarray:
    """Sorted indices of the cells under ``obj`` at ``pose = (x, y, theta)`` of its CM.

    Uses :meth:`ArrayLayout.cells_in_box` (never scans the whole array). Boundary
    rule: closed polygon grown by ``SUPPORT_TOL`` (:mod:`plant.outline`).
    """
    if not isinstance(layout, ArrayLayout):
        raise ValueError(f"layout: must be a plant.ArrayLayout, got {type(layout).__name__}")
    if not isinstance(obj, RigidObject):
        raise ValueError(f"obj: must be a plant.RigidObject, got {type(obj).__name__}")
    x, y, th = as_pose(pose)
    return supports_at(layout, obj.outline, x, y, th)
