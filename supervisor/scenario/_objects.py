"""``[[object]]``: one rigid object riding on the array.

Rules of this module: the keys of an object table, its outline in its own frame and its
own goals live here; what makes an object valid is in ``_rules.py``
(:data:`~supervisor.scenario._rules.OBJECT_RULES`), and the ``plant.RigidObject`` it
becomes is built by ``_convert.py``. Objects without a name are called ``box`` (one
object) or ``box0``, ``box1``, ... (:func:`default_object_names`).
"""

from __future__ import annotations

from functools import cached_property
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from supervisor.scenario._errors import raise_problems
from supervisor.scenario._rules import OBJECT_RULES, check
from supervisor.scenario._types import MAX_ITEMS, Name, Pose, PosFloat, Section, Vec2

__all__ = ["ObjectSpec", "default_object_names"]


class ObjectSpec(Section):
    """``[[object]]``: one rigid object riding on the array."""

    name: Name = Field(
        "box", description="name used in trace.csv and summary.json; default box (box0, box1..)"
    )
    shape: Literal["rectangle", "polygon"] = Field(
        "rectangle", description="rectangle (give size) or polygon (give vertices)"
    )
    size: tuple[PosFloat, PosFloat] | None = Field(
        None, description="rectangle [width, height], m; width along the object's x-axis"
    )
    vertices: list[Vec2] | None = Field(
        None,
        max_length=MAX_ITEMS,
        description="polygon vertices [x, y] in the object frame, m (any orientation)",
    )
    mass: PosFloat = Field(1.0, description="mass of the object, kg")
    inertia: PosFloat | None = Field(
        None, description="moment of inertia about the CM, kg m^2; default uniform density"
    )
    cm: Vec2 | None = Field(
        None, description="centre of mass in the object frame, m; default the centroid"
    )
    pose: Pose = Field(
        ..., description="initial pose [x, y, theta] of the CM: m, m, rad (CCW from x)"
    )
    target: Pose | None = Field(
        None, description="this object's target [x, y, theta] (m, m, rad); default control.target"
    )
    waypoints: list[Pose] | None = Field(
        None,
        max_length=MAX_ITEMS,
        description="poses [x, y, theta] to visit in order (the last is the target); "
        "not together with target",
    )

    @model_validator(mode="after")
    def _check(self) -> ObjectSpec:
        raise_problems(check(OBJECT_RULES, obj=self))
        return self

    def outline(self) -> np.ndarray:
        """(m, 2) outline vertices in the object frame, m (rectangle centred on the origin)."""
        if self.shape == "rectangle":
            w, h = self.size
            return np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
        return np.asarray(self.vertices, dtype=float).reshape(-1, 2)

    def rigid_object(self):
        """The ``plant.RigidObject`` of this table (built once; ValueError if the plant
        refuses the outline)."""
        return self._rigid

    @cached_property
    def _rigid(self):
        from supervisor.scenario._convert import rigid_object

        return rigid_object(self)

    def goals(self) -> list[tuple[float, float, float]]:
        """This object's own goals: its waypoints, or [target], or [] (use control.target)."""
        if self.waypoints is not None:
            return [tuple(map(float, w)) for w in self.waypoints]
        if self.target is not None:
            return [tuple(map(float, self.target))]
        return []


def default_object_names(data: Any) -> Any:
    """The raw scenario with a name for every object table that has none (box, or box0..)."""
    if isinstance(data, dict) and isinstance(data.get("object"), list):
        objs = data["object"]
        if any(isinstance(o, dict) and "name" not in o for o in objs):
            single = len(objs) == 1
            filled = [
                {**o, "name": "box" if single else f"box{i}"}
                if isinstance(o, dict) and "name" not in o
                else o
                for i, o in enumerate(objs)
            ]
            data = {**data, "object": filled}
    return data
