"""The object frame and the world frame of a pose: the two maps between them.

Rules
-----
- Everything that turns points between an object's own frame and the array (world)
  frame lives here; the shapes, the support test, the step-end certificates and the
  switch location all call these functions.
- A pose ``(x, y, theta)`` puts the object-frame point ``cm`` (the centre of mass) at
  ``(x, y)`` and turns the object frame by ``theta`` (radians, counter-clockwise):

      world point          p = R(theta) (q - cm) + (x, y)
      object-frame point   q = R(-theta) (p - (x, y)) + cm

- The caller passes ``ct, st = cos(theta), sin(theta)``, computed once per pose (the
  support test and the switch location with numpy, the certificates with :mod:`math`:
  each caller keeps its own, so that the rule it evaluates is always the same float
  arithmetic). The functions are pure arithmetic; ``x, y, ct, st`` may also be arrays,
  one entry per point (many poses at once).
"""

from __future__ import annotations

import numpy as np

__all__ = ["point_to_object", "rotate", "to_object", "to_world"]


def rotate(vx, vy, ct, st):
    """``R(theta) v``: the object-frame direction ``v = (vx, vy)`` in world axes."""
    return ct * vx - st * vy, st * vx + ct * vy


def to_world(d: np.ndarray, x, y, ct, st) -> tuple[np.ndarray, np.ndarray]:
    """World coordinates ``(wx, wy)`` of the object-frame offsets ``d = q - cm`` (m, 2)."""
    wx, wy = rotate(d[:, 0], d[:, 1], ct, st)
    return wx + x, wy + y


def to_object(P: np.ndarray, x, y, ct, st, cm) -> np.ndarray:
    """Object-frame coordinates (c, 2) of the world points ``P`` (c, 2)."""
    px = P[:, 0] - x
    py = P[:, 1] - y
    q = np.empty((len(P), 2))
    q[:, 0] = ct * px + st * py + cm[0]
    q[:, 1] = -st * px + ct * py + cm[1]
    return q


def point_to_object(
    px: float, py: float, x: float, y: float, ct: float, st: float, cm0: float, cm1: float
) -> tuple[float, float]:
    """:func:`to_object` of one world point ``(px, py)`` in plain floats."""
    dx = px - x
    dy = py - y
    return ct * dx + st * dy + cm0, -st * dx + ct * dy + cm1
