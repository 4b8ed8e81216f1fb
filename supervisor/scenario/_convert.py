"""From validated sections to the objects of the lower layers.

Rules of this module: everything that turns a scenario section into an object of
``plant``, ``cellnet`` or ``firmware`` lives here, and each lower layer is imported inside
the function that needs it, so validating a file costs only pydantic, numpy and (for the
support check) ``plant``. The :class:`~supervisor.scenario.Scenario` methods
(``layout()``, ``rigid_objects()``, ``faults_records()``) and
``CellSection.firmware_class()`` are the public face of these functions.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from typing import Any

import numpy as np

from supervisor.scenario._errors import ScenarioError

__all__ = ["fault_records", "firmware_class", "layout_of", "rigid_object", "wall_pieces"]


def layout_of(array) -> Any:
    """``plant.ArrayLayout`` of an ``[array]`` section (cells in ``array.cell_indices()`` order)."""
    import plant

    if array.positions is None:
        holes = [tuple(h) for h in array.holes]
        return plant.ArrayLayout.grid(array.rows, array.cols, array.spacing, holes=holes)
    spacing = array.spacing if "spacing" in array.model_fields_set else None
    return plant.ArrayLayout.from_positions(
        np.asarray(array.positions, dtype=float),
        indices=None if array.indices is None else np.asarray(array.indices, dtype=int),
        spacing=spacing,
    )


def rigid_object(obj) -> Any:
    """``plant.RigidObject`` of an ``[[object]]`` table."""
    import plant

    if obj.shape == "rectangle":
        shape = plant.Shape.rectangle(*obj.size)
    else:
        shape = plant.Shape.polygon(np.asarray(obj.vertices, dtype=float))
    kwargs: dict[str, Any] = {"name": obj.name, "shape": shape, "mass": obj.mass}
    if obj.cm is not None:
        kwargs["cm"] = np.asarray(obj.cm, dtype=float)
    if obj.inertia is not None:
        kwargs["J"] = obj.inertia
    return plant.RigidObject(**kwargs)


def wall_pieces(wall) -> list:
    """The ``plant.Wall`` pieces of a ``[[wall]]`` table (module docstring of ``_walls``):
    its convex polygon, or one ``thickness``-wide rectangle per segment."""
    import plant
    from plant.contacts import convex_hull

    pts = np.asarray(wall.points, dtype=float).reshape(-1, 2)
    kw = {"restitution": wall.restitution, "friction": wall.friction, "name": wall.name}
    if wall.closed and len(convex_hull(pts)) == len(pts):
        return [plant.Wall(pts, **kw)]
    seg = list(itertools.pairwise(pts))
    if wall.closed:
        seg.append((pts[-1], pts[0]))
    return [plant.Wall.segment(p, q, wall.thickness, **kw) for p, q in seg]


def fault_records(faults: Iterable[Any]) -> list:
    """``[[faults]]`` tables as ``cellnet.Fault`` records, one to one, in order."""
    from cellnet.faults import Fault

    return [Fault.from_dict(f.record_dict()) for f in faults]


def firmware_class(spec: str) -> type:
    """The firmware class named by ``cell.firmware``, resolved by the project's one loader
    (:func:`firmware.api.load_firmware`); a :class:`ScenarioError` naming ``cell.firmware``
    if it cannot be loaded."""
    from firmware.api import load_firmware

    try:
        return load_firmware(spec)
    except ValueError as exc:
        raise ScenarioError([f"cell.firmware: {exc}"]) from exc
