"""The key types of the scenario schema: strict numbers, poses, grid indices, choices.

Rules of this module: every scenario key is typed with one of the aliases here (or a
section model), so each kind of value is checked the same way everywhere. Types are strict
— TOML gives an int or a float for a number, never a string, and ``mass = "1.0"`` is refused
— and NaN or infinity never pass (``Section`` sets ``allow_inf_nan=False``).

A key whose allowed values belong to another layer (the fault kinds of ``cellnet.faults``,
the open-loop fields of ``supervisor.openloop``) is typed :class:`Choices`: the owner's tuple
is imported only when a value is not among the ones listed here, so validating a file that
does not use them does not import that layer (nor, through it, trio).

:func:`unwrap` is the one place that looks inside these annotations; the error wording and
the reference generator both use it.
"""

from __future__ import annotations

import importlib
import types
import typing
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, Strict
from pydantic_core import PydanticCustomError, core_schema

__all__ = [
    "MAX_ITEMS",
    "Choices",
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

MAX_ITEMS = 10_000
"""Most entries of a list of tables or points (objects, faults, walls, a polygon's vertices,
a wall's points, waypoints, a crash's cells): beyond it a scenario is not a physical one,
and every check stays linear in what is listed (the cells and holes of an array have
their own bound, ``_array.MAX_CELLS``)."""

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


@dataclass(frozen=True)
class Choices:
    """Annotation of a string key with a fixed set of allowed values (``Annotated[str, ...]``).

    ``local`` are values named here; ``owner`` (``"module:NAME"``) names the tuple of the
    layer that defines the others, imported on first need. The allowed values are ``local``
    followed by the owner's, in order. A refused value is reported exactly as a pydantic
    ``Literal`` would report it (error type ``literal_error``)."""

    local: tuple[str, ...] = ()
    owner: str | None = None

    def values(self) -> tuple[str, ...]:
        """Every allowed value, in order (imports the owner)."""
        if self.owner is None:
            return self.local
        module, _, name = self.owner.partition(":")
        owned = getattr(importlib.import_module(module), name)
        return self.local + tuple(v for v in owned if v not in self.local)

    def check(self, value: Any) -> str:
        """``value`` if it is allowed, else a ``literal_error`` listing the allowed values."""
        if isinstance(value, str) and (value in self.local or value in self.values()):
            return value
        allowed = [repr(v) for v in self.values()]
        expected = (
            allowed[0] if len(allowed) == 1 else f"{', '.join(allowed[:-1])} or {allowed[-1]}"
        )
        raise PydanticCustomError(
            "literal_error", "Input should be {expected}", {"expected": expected}
        )

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> Any:
        return core_schema.no_info_plain_validator_function(self.check)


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
