"""The key types of the scenario schema: strict numbers, poses, grid indices.

Rules of this module: every scenario key is typed with one of the aliases here (or a
section model), so each kind of value is checked the same way everywhere. Types are strict
— TOML gives an int or a float for a number, never a string, and ``mass = "1.0"`` is refused
— and NaN or infinity never pass (``Section`` sets ``allow_inf_nan=False``).

:func:`unwrap` is the one place that looks inside these annotations; the error wording and
the reference generator both use it.
"""

from __future__ import annotations

import types
import typing
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, Strict

__all__ = [
    "Float",
    "Index",
    "Name",
    "NonNegFloat",
    "NonNegInt",
    "PosFloat",
    "PosInt",
    "Pose",
    "Prob",
    "Section",
    "Vec2",
    "is_model",
    "unwrap",
]

Float = Annotated[float, Strict()]
PosFloat = Annotated[float, Strict(), Field(gt=0)]
NonNegFloat = Annotated[float, Strict(), Field(ge=0)]
NonNegInt = Annotated[int, Strict(), Field(ge=0)]
PosInt = Annotated[int, Strict(), Field(gt=0)]
Prob = Annotated[float, Strict(), Field(ge=0, le=1)]
Vec2 = tuple[Float, Float]
Pose = tuple[Float, Float, Float]
Index = tuple[NonNegInt, NonNegInt]
Name = Annotated[str, Strict(), Field(min_length=1, max_length=64)]


class Section(BaseModel):
    """Base of every scenario table: unknown keys refused, immutable, finite numbers only."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def unwrap(tp: Any) -> Any:
    """Strip Annotated / Optional to get at a model class or a list/tuple."""
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            models = [a for a in args if _is_model_or_container(a)]
            tp = models[0] if models else args[0]
        else:
            return tp


def is_model(tp: Any) -> bool:
    """Whether ``tp`` is a pydantic model class (a scenario section)."""
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _is_model_or_container(tp: Any) -> bool:
    tp = unwrap(tp)
    return is_model(tp) or typing.get_origin(tp) in (list, tuple)
