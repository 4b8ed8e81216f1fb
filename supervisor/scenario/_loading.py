"""Reading a scenario: file, TOML text or parsed dict in, a :class:`Scenario` or every problem out.

Rules of this module: everything between a path (or text, or a dict) and a validated
:class:`~supervisor.scenario.Scenario` lives here, and nothing here decides validity (the
models and ``_rules.py`` do) or wording (``_errors.py``). Problems are collected, never
raised one at a time: :func:`validate_file` returns them, the ``load``/``loads``/``parse``
functions raise one :class:`ScenarioError` listing them all.

Theory of operation: three layers, all problems of all layers collected —

1. reading the file (missing, a directory, not UTF-8) and TOML syntax (:mod:`tomllib`):
   one problem naming the file, or the line and column;
2. the models (pydantic): every key's type and range, unknown keys, the checks inside one
   section, and, once every section validated, the checks across sections;
3. when some sections failed layer 2, the sections that did validate on their own are
   still cross-checked (:func:`_partial_cross_problems`), so one ``mdms validate`` shows
   everything that is wrong.

A scenario's ``name`` is the file stem and its ``description`` the file's first ``#``
comment line, unless the file sets them.
"""

from __future__ import annotations

import contextlib
import tomllib
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from supervisor.scenario._cross_rules import CROSS_RULES
from supervisor.scenario._errors import ScenarioError, format_errors, format_loc
from supervisor.scenario._faults import FaultSpec
from supervisor.scenario._objects import ObjectSpec, default_object_names
from supervisor.scenario._rules import check
from supervisor.scenario._scenario import Scenario
from supervisor.scenario._types import is_model
from supervisor.scenario._walls import WallSpec

__all__ = [
    "DEFAULT_SCENARIO",
    "SCENARIO_DIR",
    "load_scenario",
    "loads_scenario",
    "parse_scenario",
    "validate_file",
]

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"
DEFAULT_SCENARIO = SCENARIO_DIR / "mdms18_closed_loop.toml"


# the single-table sections, by key: run, array, plant, control, sensing, network, cell
_SECTION_MODELS: dict[str, type[BaseModel]] = {
    key: f.annotation for key, f in Scenario.model_fields.items() if is_model(f.annotation)
}


def _partial_cross_problems(data: dict[str, Any]) -> list[str]:
    """Cross-section checks on the sections that validate on their own."""
    got: dict[str, Any] = {}
    for key, model in _SECTION_MODELS.items():
        raw = data.get(key, {})
        try:
            got[key] = model.model_validate(raw)
        except ValidationError:
            got[key] = None
    if "array" not in data:
        got["array"] = None
    objects: list[tuple[int, ObjectSpec]] = []
    filled = default_object_names(data).get("object")
    if isinstance(filled, list):
        for i, raw in enumerate(filled):
            with contextlib.suppress(ValidationError):
                objects.append((i, ObjectSpec.model_validate(raw)))
    faults: list[tuple[int, FaultSpec]] = []
    if isinstance(data.get("faults"), list):
        for i, raw in enumerate(data["faults"]):
            with contextlib.suppress(ValidationError):
                faults.append((i, FaultSpec.model_validate(raw)))
    walls: list[tuple[int, WallSpec]] = []
    if isinstance(data.get("wall"), list):
        for i, raw in enumerate(data["wall"]):
            with contextlib.suppress(ValidationError):
                walls.append((i, WallSpec.model_validate(raw)))
    problems = check(CROSS_RULES, objects=objects, faults=faults, walls=walls, **got)
    return [f"{format_loc(loc)}: {msg}" for loc, msg in problems]


def _first_comment(text: str) -> str:
    for line in text.splitlines():
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            return s.lstrip("#").strip()
        break
    return ""


def _parse(data: Any, name: str, description: str = "") -> tuple[Scenario | None, list[str]]:
    if not isinstance(data, dict):
        return None, ["(top level): a scenario must be a TOML table"]
    data = dict(data)
    data.setdefault("name", name)
    if description:
        data.setdefault("description", description)
    try:
        return Scenario.model_validate(data), []
    except ValidationError as exc:
        problems = format_errors(exc, Scenario)
    for line in _partial_cross_problems(data):
        if line not in problems:
            problems.append(line)
    return None, problems


def _read(path: Path) -> tuple[str | None, list[str]]:
    try:
        return path.read_text(encoding="utf-8"), []
    except FileNotFoundError:
        return None, [f"{path}: no such file"]
    except IsADirectoryError:
        return None, [f"{path}: is a directory, not a scenario file"]
    except UnicodeDecodeError as exc:
        return None, [f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})"]
    except OSError as exc:
        return None, [f"{path}: cannot read: {exc.strerror or exc}"]


def _loads(text: str, name: str, source: str) -> tuple[Scenario | None, list[str]]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        return None, [f"{source}: invalid TOML: {exc}"]
    return _parse(data, name, _first_comment(text))


def parse_scenario(data: dict[str, Any], name: str = "scenario") -> Scenario:
    """Validate an already-parsed TOML document (a dict); ScenarioError listing every problem."""
    scenario, problems = _parse(data, name)
    if problems:
        raise ScenarioError(problems, name)
    return scenario


def loads_scenario(text: str, name: str = "scenario") -> Scenario:
    """Parse and validate scenario TOML text; ScenarioError listing every problem."""
    scenario, problems = _loads(text, name, name)
    if problems:
        raise ScenarioError(problems, name)
    return scenario


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load and validate a scenario file (None: the shipped demo ``mdms18_closed_loop.toml``).

    The scenario's ``name`` is the file stem unless the file sets ``name``.
    Raises :class:`ScenarioError` (a ``UserError``) with every problem found."""
    p = DEFAULT_SCENARIO if path is None else Path(path)
    text, problems = _read(p)
    if text is None:
        raise ScenarioError(problems, str(p))
    scenario, problems = _loads(text, p.stem, p.name)
    if problems:
        raise ScenarioError(problems, str(p))
    return scenario


def validate_file(path: str | Path) -> list[str]:
    """Every problem of a scenario file, one line each (``object[0].size: ...``); [] if valid."""
    p = Path(path)
    text, problems = _read(p)
    if text is None:
        return problems
    return _loads(text, p.stem, p.name)[1]
