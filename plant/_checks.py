"""Argument checks shared by the plant modules: one clear ``ValueError`` naming the argument.

Every public plant function validates what it is given with these (DESIGN.md: bad input gets a
message that names what is wrong and where); the hot paths of the integrator call none of them.
"""

from __future__ import annotations

import math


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
