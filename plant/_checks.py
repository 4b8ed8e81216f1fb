"""Argument checks shared by the plant modules: one clear ``ValueError`` naming the argument.

Every public plant function validates what it is given with these (docs/architecture.md: bad input gets a
message that names what is wrong and where); the hot paths of the integrator call none of them.
"""

from __future__ import annotations

import math

import numpy as np


def number(value, name: str) -> float:
    """``value`` as a finite float, or ``ValueError("<name>: ...")``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    return x


def positive(value, name: str, what: str = "positive and finite") -> float:
    """``value`` as a finite float > 0, or ``ValueError("<name>: must be <what>, got ...")``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number, got {value!r}") from None
    if not math.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name}: must be {what}, got {value!r}")
    return x


def weight(value) -> float:
    """An object's weight W (newtons, > 0)."""
    return positive(value, "weight")


def finite_vector(value, size: int, name: str, shape_msg: str, values_msg: str) -> np.ndarray:
    """``value`` flattened to ``size`` finite floats, or ``ValueError``: ``"<name>: must be
    <shape_msg>, got ..."`` if it is not numbers, ``"<name>: must be <values_msg>, got ..."``
    if it has the wrong size or is not finite."""
    try:
        a = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be {shape_msg}, got {value!r}") from None
    if a.shape != (size,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be {values_msg}, got {value!r}")
    return a


def vec2(value, name: str) -> np.ndarray:
    """A finite 2-vector (a position or a velocity) as a (2,) float array."""
    return finite_vector(value, 2, name, "a 2-vector", "two finite numbers")


def pose(value) -> tuple[float, float, float]:
    """A pose ``(x, y, theta)`` of finite numbers as three floats."""
    p = finite_vector(value, 3, "pose", "(x, y, theta)", "three finite numbers (x, y, theta)")
    return float(p[0]), float(p[1]), float(p[2])


def cell_positions(value, name: str = "cells") -> np.ndarray:
    """An (n, 2) float array of finite cell positions."""
    try:
        P = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be an (n, 2) array of cell positions") from None
    if P.ndim != 2 or P.shape[1] != 2:
        raise ValueError(f"{name}: must have shape (n, 2), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError(f"{name}: must be finite")
    return P


def velocities(value, n: int, name: str = "V") -> np.ndarray:
    """An (n, 2) float array of finite velocities (wheel speeds, slip signs)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be an (n, 2) array of velocities") from None
    if a.shape != (n, 2):
        raise ValueError(f"{name}: must have shape ({n}, 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite")
    return a
