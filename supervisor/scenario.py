"""Scenario files: the TOML schema of DESIGN.md, validated, with every problem reported at once.

Theory of operation
-------------------
A scenario is a TOML file with the sections ``[run]``, ``[array]``, ``[plant]``,
``[[object]]`` (one table per object), ``[control]``, ``[sensing]``, ``[network]``,
``[[faults]]`` and ``[cell]``. Each section is a pydantic v2 model with ``extra="forbid"``;
every field carries its meaning and unit in its ``Field(description=...)`` (the reference in
``docs/reference.md`` is generated from these descriptions by :func:`scenario_reference`).

Validation happens in three layers, and all problems of all layers are collected before
anything is reported:

1. TOML syntax (:mod:`tomllib`): one problem naming the line and column.
2. Per-key checks by pydantic: types (strict — ``mass = "1.0"`` is a string, not a number),
   ranges (mass, sizes, ``mu``, ``dt``, durations > 0; probabilities in [0, 1]), allowed
   values, unknown keys; and per-section model validators for physical nonsense inside one
   section (a colinear layout, a hole outside the grid, a fault window ending before it
   starts, a field that does not belong to the control mode, a polygon with zero area).
3. Cross-section checks (:func:`_cross_problems`) that need several sections at once: the
   gateway must be a cell, initial poses, targets and waypoints must lie over the array
   (inside the bounding box of the cell positions), a closed-loop run needs a target for every
   object, rates must not be faster than the plant step. When some sections failed layer 2,
   the sections that did validate are still cross-checked, so one ``mdms validate`` shows
   everything that is wrong.

Each problem is one line ``key.path[0].sub: what is wrong``, with the TOML key names
(``object[0].size``, ``faults[1].end``); an unknown key gets the nearest valid name suggested
(:func:`difflib.get_close_matches`), and so does a misspelt choice (``field = "kinematik"``).

Geometry follows DESIGN.md: cell (row 0, col 0) at the origin, x along columns and y along
rows, a cell's position is ``spacing * (col, row)``; ``holes`` and ``gateway`` are
``[row, col]``; angles are radians counter-clockwise from the x-axis; all units SI.

The model maps onto the lower layers with :meth:`Scenario.layout` (``plant.ArrayLayout``),
:meth:`Scenario.rigid_objects` (``plant.RigidObject``) and :meth:`Scenario.faults_records`
(the records of ``cellnet.faults``). Those imports happen inside the methods, so validating
a file needs only pydantic and numpy.
"""

from __future__ import annotations

import contextlib
import difflib
import importlib
import re
import tomllib
import types
import typing
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from supervisor.errors import UserError

__all__ = [
    "DEFAULT_SCENARIO",
    "SCENARIO_DIR",
    "ArraySection",
    "CellSection",
    "ControlSection",
    "FaultSpec",
    "Gains",
    "NetworkSection",
    "ObjectSpec",
    "PlantSection",
    "RunSection",
    "Scenario",
    "ScenarioError",
    "SensingSection",
    "Tolerance",
    "load_scenario",
    "loads_scenario",
    "parse_scenario",
    "scenario_reference",
    "validate_file",
]

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"
DEFAULT_SCENARIO = SCENARIO_DIR / "mdms18_closed_loop.toml"

CLOSED_LOOP_FIELDS = ("computed", "kinematic")
OPEN_LOOP_FIELDS = ("elliptic", "squeeze", "uniform", "radial")
FAULT_KINDS = ("drop", "delay", "duplicate", "reorder", "corrupt", "link_down", "crash")

# ---------------------------------------------------------------------------------------------
# Errors


class ScenarioError(UserError):
    """A scenario that cannot be used; ``.problems`` holds one line per problem."""

    def __init__(self, problems: Sequence[str], source: str | None = None) -> None:
        self.problems = list(problems)
        self.source = source
        where = f" {source}" if source else ""
        n = len(self.problems)
        head = f"invalid scenario{where} ({n} problem{'s' if n != 1 else ''})"
        super().__init__("\n".join([head, *("  " + p for p in self.problems)]))


class _Located(ValueError):
    """Raised by model validators: problems as (relative key path, message) pairs."""

    def __init__(self, problems: list[tuple[tuple[str | int, ...], str]]) -> None:
        self.problems = problems
        super().__init__("; ".join(f"{_fmt_loc(p)}: {m}" for p, m in problems))


def _fmt_loc(loc: Iterable[str | int]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


# ---------------------------------------------------------------------------------------------
# Field types (strict: TOML gives int or float for numbers, never strings)

Float = Annotated[float, Strict()]
PosFloat = Annotated[float, Strict(), Field(gt=0)]
NonNegFloat = Annotated[float, Strict(), Field(ge=0)]
Int = Annotated[int, Strict()]
PosInt = Annotated[int, Strict(), Field(gt=0)]
Prob = Annotated[float, Strict(), Field(ge=0, le=1)]
Vec2 = tuple[Float, Float]
Pose = tuple[Float, Float, Float]
Index = tuple[Annotated[int, Strict(), Field(ge=0)], Annotated[int, Strict(), Field(ge=0)]]
Name = Annotated[str, Strict(), Field(min_length=1, max_length=64)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


# ---------------------------------------------------------------------------------------------
# Sections


class RunSection(_Section):
    """``[run]``: how long, which seed, how often the trace is sampled."""

    duration: PosFloat = Field(20.0, description="simulated run time limit, s")
    seed: Annotated[int, Strict(), Field(ge=0)] = Field(
        1, description="seed of every random stream (camera noise, link faults), integer >= 0"
    )
    trace_rate: PosFloat = Field(
        100.0, description="trace.csv sampling rate, Hz (at most 1/plant.dt)"
    )


class ArraySection(_Section):
    """``[array]``: where the cells are — a rows × cols grid with holes, or an explicit list."""

    rows: Annotated[int, Strict(), Field(ge=1, le=1000)] | None = Field(
        None, description="number of rows of the grid (along y); required unless positions"
    )
    cols: Annotated[int, Strict(), Field(ge=1, le=1000)] | None = Field(
        None, description="number of columns of the grid (along x); required unless positions"
    )
    spacing: PosFloat = Field(
        0.12,
        description="lattice spacing, m; cell (row, col) sits at spacing * (col, row) "
        "(with explicit positions: default the median nearest-neighbour distance)",
    )
    holes: list[Index] = Field(
        default_factory=list, description="grid places without a cell, list of [row, col]"
    )
    positions: list[Vec2] | None = Field(
        None, description="explicit cell positions instead of a grid, list of [x, y] in m"
    )
    indices: list[Index] | None = Field(
        None,
        description="grid index [row, col] of each explicit position (neighbour links); "
        "default: rounded position / spacing",
    )
    rotations: list[Annotated[int, Strict(), Field(ge=0, le=3)]] | None = Field(
        None,
        description="mounting rotation of each cell in quarter turns CCW (0..3), in cell "
        "order (row-major, holes skipped); default all 0",
    )

    @model_validator(mode="after")
    def _check(self) -> ArraySection:
        problems: list[tuple[tuple[str | int, ...], str]] = []
        if self.positions is None:
            for key in ("rows", "cols"):
                if getattr(self, key) is None:
                    problems.append(((key,), "missing required key (or give positions)"))
            if self.indices is not None:
                problems.append((("indices",), "only allowed together with positions"))
            if problems:
                raise _Located(problems)
            seen = set()
            for i, (r, c) in enumerate(self.holes):
                if r >= self.rows or c >= self.cols:
                    problems.append(
                        (
                            ("holes", i),
                            f"[{r}, {c}] is outside the {self.rows} x {self.cols} grid "
                            f"(rows 0..{self.rows - 1}, cols 0..{self.cols - 1})",
                        )
                    )
                elif (r, c) in seen:
                    problems.append((("holes", i), f"[{r}, {c}] is listed twice"))
                seen.add((r, c))
        else:
            for key in ("rows", "cols", "holes"):
                if key in self.model_fields_set:
                    problems.append(((key,), "not allowed together with positions"))
            pos = np.asarray(self.positions, dtype=float).reshape(-1, 2)
            if len(np.unique(pos, axis=0)) < len(pos):
                problems.append((("positions",), "two cells at the same position"))
            if self.indices is not None:
                if len(self.indices) != len(self.positions):
                    problems.append(
                        (
                            ("indices",),
                            f"has {len(self.indices)} entries but positions has "
                            f"{len(self.positions)}",
                        )
                    )
                elif len(set(self.indices)) < len(self.indices):
                    problems.append((("indices",), "two cells with the same [row, col]"))
            elif len(np.unique(self.cell_indices(), axis=0)) < len(pos):
                problems.append(
                    (
                        ("indices",),
                        "missing: rounding position / spacing gives two cells the same "
                        "[row, col]; list the indices explicitly",
                    )
                )
        pos = self.cell_positions()
        if len(pos) < 3 or np.linalg.matrix_rank(pos - pos.mean(axis=0), tol=1e-9) < 2:
            where = "positions" if self.positions is not None else "rows"
            problems.append(
                (
                    (where,),
                    f"the {len(pos)} cells lie on one line; an object needs supports that "
                    "are not colinear (eq. 8-13), so the array must be two-dimensional",
                )
            )
        if self.rotations is not None and len(self.rotations) != len(pos):
            problems.append(
                (
                    ("rotations",),
                    f"has {len(self.rotations)} entries but the array has {len(pos)} cells",
                )
            )
        if problems:
            raise _Located(problems)
        return self

    # -- geometry, numpy only (no plant import), used by validation and by layout()

    def cell_indices(self) -> np.ndarray:
        """(n, 2) int grid index (row, col) of each cell, in cell order."""
        if self.positions is not None:
            if self.indices is not None:
                return np.asarray(self.indices, dtype=int).reshape(-1, 2)
            pos = np.asarray(self.positions, dtype=float).reshape(-1, 2)
            colrow = np.rint(pos / self.effective_spacing()).astype(int)
            return colrow[:, ::-1].copy()
        holes = {tuple(h) for h in self.holes}
        idx = [(r, c) for r in range(self.rows) for c in range(self.cols) if (r, c) not in holes]
        return np.asarray(idx, dtype=int).reshape(-1, 2)

    def cell_positions(self) -> np.ndarray:
        """(n, 2) cell positions in metres, in cell order."""
        if self.positions is not None:
            return np.asarray(self.positions, dtype=float).reshape(-1, 2)
        idx = self.cell_indices()
        return self.spacing * idx[:, ::-1].astype(float)

    def effective_spacing(self) -> float:
        """The lattice spacing: ``spacing`` if given, else (explicit positions) median NN distance."""
        if self.positions is None or "spacing" in self.model_fields_set:
            return float(self.spacing)
        pos = np.asarray(self.positions, dtype=float).reshape(-1, 2)
        if len(pos) < 2:
            return float(self.spacing)
        d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
        np.fill_diagonal(d, np.inf)
        return float(np.median(d.min(axis=1)))

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the cell positions, m."""
        pos = self.cell_positions()
        (xmin, ymin), (xmax, ymax) = pos.min(axis=0), pos.max(axis=0)
        return float(xmin), float(ymin), float(xmax), float(ymax)


class PlantSection(_Section):
    """``[plant]``: friction model, integration step, and whether the actuators are emulated."""

    friction: Literal["viscous", "coulomb", "no-slip"] = Field(
        "viscous", description="traction model: viscous (eq. 14), coulomb or no-slip (eq. 24-28)"
    )
    mu: PosFloat = Field(
        5.0,
        description="friction coefficient: s/m for viscous (traction = mu N (V - v)), "
        "dimensionless for coulomb",
    )
    dt: PosFloat = Field(0.001, description="plant integration step, s")
    actuators: Literal["emulated", "ideal"] = Field(
        "emulated",
        description="emulated: firmware, PI wheel loops, motors and network; ideal: wheels "
        "exactly at the field's speeds, no firmware, no network",
    )


class ObjectSpec(_Section):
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
        None, description="polygon vertices [x, y] in the object frame, m (any orientation)"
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
        description="poses [x, y, theta] to visit in order (the last is the target); "
        "not together with target",
    )

    @model_validator(mode="after")
    def _check(self) -> ObjectSpec:
        problems: list[tuple[tuple[str | int, ...], str]] = []
        if self.shape == "rectangle":
            if self.size is None:
                problems.append((("size",), "missing required key for shape = 'rectangle'"))
            if self.vertices is not None:
                problems.append((("vertices",), "only allowed with shape = 'polygon'"))
        else:
            if self.size is not None:
                problems.append((("size",), "only allowed with shape = 'rectangle'"))
            if self.vertices is None:
                problems.append((("vertices",), "missing required key for shape = 'polygon'"))
            else:
                msg = _polygon_problem(np.asarray(self.vertices, dtype=float).reshape(-1, 2))
                if msg:
                    problems.append((("vertices",), msg))
        if self.target is not None and self.waypoints is not None:
            problems.append((("waypoints",), "give either target or waypoints, not both"))
        if self.waypoints is not None and len(self.waypoints) == 0:
            problems.append((("waypoints",), "must list at least one pose"))
        if not problems and self.cm is not None:
            v = self.outline()
            lo, hi = v.min(axis=0), v.max(axis=0)
            if np.any(np.asarray(self.cm) < lo) or np.any(np.asarray(self.cm) > hi):
                problems.append((("cm",), "lies outside the object's outline"))
        if problems:
            raise _Located(problems)
        return self

    def outline(self) -> np.ndarray:
        """(m, 2) outline vertices in the object frame, m (rectangle centred on the origin)."""
        if self.shape == "rectangle":
            w, h = self.size
            return np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
        return np.asarray(self.vertices, dtype=float).reshape(-1, 2)

    def goals(self) -> list[tuple[float, float, float]]:
        """This object's own goals: its waypoints, or [target], or [] (use control.target)."""
        if self.waypoints is not None:
            return [tuple(map(float, w)) for w in self.waypoints]
        if self.target is not None:
            return [tuple(map(float, self.target))]
        return []


def _polygon_problem(v: np.ndarray) -> str | None:
    if len(v) < 3:
        return f"a polygon needs at least 3 vertices, got {len(v)}"
    m = len(v)
    for i in range(m):
        a, b = v[i], v[(i + 1) % m]
        for j in range(i + 1, m):
            if j == i or (j + 1) % m == i or j == (i + 1) % m:
                continue
            c, d = v[j], v[(j + 1) % m]
            if _segments_cross(a, b, c, d):
                return f"the polygon is not simple: edge {i} crosses edge {j}"
    x, y = v[:, 0], v[:, 1]
    area = 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    scale = float(np.ptp(v, axis=0).max()) ** 2
    if abs(area) <= 1e-12 * max(scale, 1e-30):
        return "the polygon has zero area"
    return None


def _segments_cross(a, b, c, d) -> bool:
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    d1, d2 = orient(c, d, a), orient(c, d, b)
    d3, d4 = orient(a, b, c), orient(a, b, d)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


class Gains(_Section):
    """``control.gains``: proportional gains of the position and orientation loops (eq. 67-70)."""

    kf: NonNegFloat = Field(40.0, description="position loop gain K_f, N/m (eq. 67)")
    ktheta: NonNegFloat = Field(2.0, description="orientation loop gain K_theta, N m/rad (eq. 70)")


class Tolerance(_Section):
    """``control.tolerance``: when an object counts as at its target (stop condition)."""

    position: PosFloat = Field(0.005, description="distance of the CM from the target, m")
    theta: PosFloat = Field(0.02, description="orientation error, rad")
    speed: PosFloat = Field(0.005, description="CM speed below which the object is at rest, m/s")


class ControlSection(_Section):
    """``[control]``: the manipulation field and, for closed loop, the feedback law."""

    mode: Literal["closed-loop", "open-loop"] = Field(
        "closed-loop", description="closed-loop (supervisor feedback, §4) or open-loop (§3)"
    )
    field: Literal["computed", "kinematic", "elliptic", "squeeze", "uniform", "radial"] = Field(
        "kinematic",
        description="closed-loop rotational field: computed (eq. 59) | kinematic (eq. 65); "
        "open-loop field: elliptic (eq. 35) | squeeze (§3.5) | uniform | radial; "
        "default kinematic (closed) / elliptic (open)",
    )
    target: Pose | None = Field(
        None,
        description="target [x, y, theta] (m, m, rad) for objects without their own; "
        "open loop: its x, y is the field centre (default the array's centre)",
    )
    gains: Gains = Field(default_factory=Gains, description="closed-loop gains {kf, ktheta}")
    k: tuple[Float, Float] = Field(
        (-20.0, -40.0),
        description="elliptic field spring constants [k_sxx, k_syy], N/m, both < 0 (eq. 35, 38); "
        "k_syy < k_sxx orients long objects along x",
    )
    alpha: PosFloat = Field(
        1.0, description="kinematic rotational field scale alpha, 1/(N s) (eq. 65)"
    )
    v_max: PosFloat | None = Field(
        None, description="wheel-speed saturation of the fields, m/s; default none"
    )
    rate: PosFloat = Field(
        30.0, description="supervisor control (broadcast) rate, Hz (at most 1/plant.dt)"
    )
    tolerance: Tolerance = Field(
        default_factory=Tolerance, description="at-target tolerance {position, theta, speed}"
    )
    speed: PosFloat = Field(
        0.1, description="open-loop squeeze and radial fields: wheel speed, m/s"
    )
    velocity: Vec2 | None = Field(
        None, description="open-loop uniform field: wheel velocity [vx, vy], m/s (required)"
    )

    @model_validator(mode="before")
    @classmethod
    def _default_field(cls, data: Any) -> Any:
        if isinstance(data, dict) and "field" not in data:
            mode = data.get("mode", "closed-loop")
            if mode == "open-loop":
                data = {**data, "field": "elliptic"}
        return data

    @field_validator("field")
    @classmethod
    def _field_for_mode(cls, v: str, info: ValidationInfo) -> str:
        mode = info.data.get("mode")
        allowed = {"closed-loop": CLOSED_LOOP_FIELDS, "open-loop": OPEN_LOOP_FIELDS}.get(mode)
        if allowed is not None and v not in allowed:
            raise ValueError(
                f"'{v}' is not allowed for mode = '{mode}' (allowed: {' | '.join(allowed)})"
            )
        return v

    @field_validator("k")
    @classmethod
    def _k_negative(cls, v: tuple[float, float], info: ValidationInfo) -> tuple[float, float]:
        if info.data.get("mode") == "open-loop" and info.data.get("field") == "elliptic":
            bad = [f"{n} = {x:g}" for n, x in zip(("k_sxx", "k_syy"), v, strict=True) if x >= 0]
            if bad:
                raise ValueError(
                    f"{', '.join(bad)} N/m: both must be < 0 for a stable equilibrium (eq. 38)"
                )
        return v

    @model_validator(mode="after")
    def _check(self) -> ControlSection:
        problems: list[tuple[tuple[str | int, ...], str]] = []
        if self.mode == "open-loop" and self.field == "uniform" and self.velocity is None:
            problems.append((("velocity",), "missing required key for field = 'uniform'"))
        if problems:
            raise _Located(problems)
        return self


class SensingSection(_Section):
    """``[sensing]``: how the supervisor sees the objects."""

    source: Literal["camera", "ideal"] = Field(
        "camera",
        description="camera: emulated overhead camera (rate, latency, noise); ideal: the true "
        "pose at every plant step with no latency",
    )
    rate: PosFloat = Field(30.0, description="camera frame rate, Hz (at most 1/plant.dt)")
    latency: NonNegFloat = Field(0.02, description="camera latency, s")
    noise: tuple[NonNegFloat, NonNegFloat, NonNegFloat] = Field(
        (0.001, 0.001, 0.005),
        description="camera noise standard deviations [x, y, theta]: m, m, rad (Gaussian)",
    )


class NetworkSection(_Section):
    """``[network]``: the serial links between cells and the supervisor's gateway."""

    baud: PosInt = Field(9600, description="baud rate of the links between cells, bit/s")
    gateway: Index = Field(
        (0, 0), description="cell [row, col] the supervisor PC is wired to (must be a cell)"
    )
    gateway_baud: PosInt = Field(
        9600, description="baud rate of the supervisor-gateway link, bit/s; default baud"
    )

    @model_validator(mode="before")
    @classmethod
    def _default_gateway_baud(cls, data: Any) -> Any:
        if isinstance(data, dict) and "gateway_baud" not in data and "baud" in data:
            data = {**data, "gateway_baud": data["baud"]}
        return data


def _rc_pair(v: Any, what: str, integral: bool = True) -> tuple:
    num = (int,) if integral else (int, float)
    if (
        not isinstance(v, (list, tuple))
        or len(v) != 2
        or not all(isinstance(x, num) and not isinstance(x, bool) for x in v)
    ):
        kind = "integers" if integral else "numbers"
        raise ValueError(f"{what} must be a [row, col] pair of {kind}, got {_short(v)}")
    return tuple(v)


class FaultSpec(_Section):
    """``[[faults]]``: one fault-injection rule, active during [start, end) (``cellnet.faults.Fault``)."""

    kind: Literal["drop", "delay", "duplicate", "reorder", "corrupt", "link_down", "crash"] = Field(
        ...,
        description="drop | delay | duplicate | reorder | corrupt (bits flipped; the CRC-16 "
        "rejects the frame) | link_down (links dead; a set of them, or a cut, is a partition) "
        "| crash (cells off, firmware reboots at end)",
    )
    links: Any = Field(
        "all",
        description='links affected, both directions: "all" (every link and the gateway link) '
        '| "gateway" | a list of [[row, col], [row, col]] neighbour pairs | '
        "{ cut = [[r0, c0], [r1, c1]] } (the links crossing the line through two points in "
        "(row, col) grid coordinates)",
    )
    start: NonNegFloat = Field(0.0, description="start of the fault window, s")
    end: NonNegFloat | None = Field(
        None, description="end of the fault window, s (> start); default: end of the run"
    )
    p: Prob | None = Field(
        None,
        description="probability per frame, 0..1 (required for drop (bernoulli), duplicate, "
        "reorder, corrupt)",
    )
    model: Literal["bernoulli", "gilbert_elliott"] = Field(
        "bernoulli", description="drop model: bernoulli (p) or gilbert_elliott (two-state chain)"
    )
    p_gb: Prob = Field(0.0, description="gilbert_elliott: good -> bad probability per frame")
    p_bg: Prob = Field(1.0, description="gilbert_elliott: bad -> good probability per frame")
    loss_good: Prob = Field(0.0, description="gilbert_elliott: loss probability in good state")
    loss_bad: Prob = Field(1.0, description="gilbert_elliott: loss probability in bad state")
    delay: NonNegFloat = Field(
        0.0,
        description="delay: extra delay per frame, s; reorder: hold-back time, s "
        "(default three frame times)",
    )
    jitter: NonNegFloat = Field(0.0, description="delay: jitter scale, s")
    distribution: Literal["uniform", "exponential", "normal"] = Field(
        "uniform", description="delay: jitter distribution"
    )
    bits: Annotated[int, Strict(), Field(ge=1, le=16)] = Field(
        1, description="corrupt: bits flipped within one 16-bit window (1..16)"
    )
    cells: list[Index] = Field(
        default_factory=list, description="crash: the cells [row, col] that crash (required)"
    )

    @field_validator("links", mode="before")
    @classmethod
    def _links(cls, v: Any) -> Any:
        if isinstance(v, str):
            if v not in ("all", "gateway"):
                hint = _suggest(v, ["all", "gateway"])
                raise ValueError(
                    f'must be "all", "gateway", a list of [[row, col], [row, col]] pairs or '
                    f"{{ cut = [[r0, c0], [r1, c1]] }}, got {v!r}{hint}"
                )
            return v
        if isinstance(v, dict):
            if set(v) != {"cut"}:
                extra = sorted(set(v) - {"cut"})
                raise ValueError(
                    f"a links table takes only the key 'cut', got {extra or sorted(v)}"
                    + (_suggest(extra[0], ["cut"]) if extra else "")
                )
            pts = v["cut"]
            if not isinstance(pts, (list, tuple)) or len(pts) != 2:
                raise ValueError("links.cut must be two [row, col] points")
            p0 = _rc_pair(pts[0], "cut[0]", integral=False)
            p1 = _rc_pair(pts[1], "cut[1]", integral=False)
            if p0 == p1:
                raise ValueError("the two cut points must differ")
            return {"cut": (p0, p1)}
        if isinstance(v, (list, tuple)):
            out = []
            for i, pair in enumerate(v):
                if not isinstance(pair, (list, tuple)) or len(pair) != 2:
                    raise ValueError(f"[{i}] must be a pair [[row, col], [row, col]]")
                a = _rc_pair(pair[0], f"[{i}][0]")
                b = _rc_pair(pair[1], f"[{i}][1]")
                if abs(a[0] - b[0]) + abs(a[1] - b[1]) != 1:
                    raise ValueError(f"[{i}]: {list(a)} and {list(b)} are not grid neighbours")
                out.append((a, b))
            return tuple(out)
        raise ValueError(
            f'must be "all", "gateway", a list of [[row, col], [row, col]] pairs or '
            f"{{ cut = [[r0, c0], [r1, c1]] }}, got {_short(v)}"
        )

    @field_validator("end")
    @classmethod
    def _end_after_start(cls, v: float | None, info: ValidationInfo) -> float | None:
        start = info.data.get("start")
        if v is not None and start is not None and v <= start:
            raise ValueError(f"{v:g} s is not after start = {start:g} s")
        return v

    @model_validator(mode="after")
    def _check(self) -> FaultSpec:
        problems: list[tuple[tuple[str | int, ...], str]] = []
        needs_p = self.kind in ("duplicate", "reorder", "corrupt") or (
            self.kind == "drop" and self.model == "bernoulli"
        )
        if needs_p and self.p is None:
            problems.append((("p",), f"missing required key for kind = '{self.kind}'"))
        if self.kind == "crash" and not self.cells:
            problems.append((("cells",), "missing required key for kind = 'crash'"))
        if self.kind != "crash" and self.cells:
            problems.append((("cells",), "only used by kind = 'crash'"))
        if self.kind == "delay" and self.delay <= 0 and self.jitter <= 0:
            problems.append((("delay",), "kind = 'delay' needs delay > 0 or jitter > 0"))
        if self.model == "gilbert_elliott" and self.p_gb + self.p_bg <= 0:
            problems.append((("p_bg",), "p_gb + p_bg must be > 0 for the gilbert_elliott model"))
        if problems:
            raise _Located(problems)
        return self

    def pairs(self) -> list[tuple[tuple[int, int], tuple[int, int]]]:
        """The explicit link pairs (empty for "all", "gateway" or a cut)."""
        return list(self.links) if isinstance(self.links, tuple) else []

    def record_dict(self) -> dict[str, Any]:
        """The table as keyword arguments of ``cellnet.faults.Fault`` (same names)."""
        d = self.model_dump()
        d["p"] = 0.0 if self.p is None else self.p
        d["cells"] = tuple(tuple(c) for c in self.cells)
        return d


class CellSection(_Section):
    """``[cell]``: what runs on every cell's microcontroller."""

    firmware: Annotated[str, Strict()] = Field(
        "firmware.builtin:BuiltinFirmware",
        description='firmware class as "module:Class" (a firmware.api.CellFirmware subclass)',
    )
    rti_period: PosFloat = Field(0.01, description="real-time interrupt (firmware tick) period, s")
    executor: Literal["tasks", "direct"] = Field(
        "tasks",
        description='how the cells\' ticks run: "tasks" = one trio task per cell woken by the '
        'shared RTI tick; "direct" = the world task runs every cell\'s tick itself in cell '
        "order (same results, about twice as fast on large arrays)",
    )

    @field_validator("firmware")
    @classmethod
    def _firmware_format(cls, v: str) -> str:
        if not re.fullmatch(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*", v):
            raise ValueError(f'must look like "package.module:ClassName", got {v!r}')
        return v

    def firmware_class(self) -> type:
        """Import and return the firmware class; ScenarioError naming ``cell.firmware`` if not."""
        module, _, cls = self.firmware.partition(":")
        try:
            obj = getattr(importlib.import_module(module), cls)
        except ImportError as exc:
            raise ScenarioError([f"cell.firmware: cannot import module {module!r}: {exc}"]) from exc
        except AttributeError as exc:
            raise ScenarioError([f"cell.firmware: module {module!r} has no {cls!r}"]) from exc
        if not isinstance(obj, type):
            raise ScenarioError([f"cell.firmware: {self.firmware!r} is not a class"])
        return obj


# ---------------------------------------------------------------------------------------------
# The scenario


class Scenario(_Section):
    """A whole scenario file. ``objects`` is the TOML ``[[object]]`` list."""

    name: Name = Field("scenario", description="scenario name; default the file's stem")
    description: Annotated[str, Strict()] = Field(
        "", description="one-line description; default the file's first '# ' comment line"
    )
    run: RunSection = Field(default_factory=RunSection, description="[run]")
    array: ArraySection = Field(..., description="[array]")
    plant: PlantSection = Field(default_factory=PlantSection, description="[plant]")
    objects: list[ObjectSpec] = Field(
        ...,
        validation_alias="object",
        serialization_alias="object",
        min_length=1,
        description="[[object]] tables",
    )
    control: ControlSection = Field(default_factory=ControlSection, description="[control]")
    sensing: SensingSection = Field(default_factory=SensingSection, description="[sensing]")
    network: NetworkSection = Field(default_factory=NetworkSection, description="[network]")
    faults: list[FaultSpec] = Field(default_factory=list, description="[[faults]] tables")
    cell: CellSection = Field(default_factory=CellSection, description="[cell]")

    @model_validator(mode="before")
    @classmethod
    def _default_names(cls, data: Any) -> Any:
        return _fill_object_names(data)

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        problems = _cross_problems(
            run=self.run,
            array=self.array,
            plant=self.plant,
            objects=list(enumerate(self.objects)),
            control=self.control,
            sensing=self.sensing,
            network=self.network,
            faults=list(enumerate(self.faults)),
            cell=self.cell,
        )
        if problems:
            raise _Located(problems)
        return self

    # -- conveniences for the orchestrator and the outputs

    @property
    def n_cells(self) -> int:
        return len(self.array.cell_positions())

    def initial_poses(self) -> np.ndarray:
        """(k, 3) initial poses [x, y, theta] of the objects' CMs."""
        return np.array([o.pose for o in self.objects], dtype=float).reshape(-1, 3)

    def goals(self) -> list[list[tuple[float, float, float]]]:
        """Per object, the poses to reach in order (waypoints, own target, or control.target).

        Empty for an object with no goal at all (open loop without a target)."""
        out = []
        ct = self.control.target
        for o in self.objects:
            g = o.goals()
            if not g and ct is not None:
                g = [tuple(map(float, ct))]
            out.append(g)
        return out

    def targets(self) -> list[tuple[float, float, float] | None]:
        """Per object, the final target pose (last goal), or None."""
        return [g[-1] if g else None for g in self.goals()]

    def field_centre(self) -> tuple[float, float]:
        """Open-loop field centre: control.target's x, y, else the centre of the array's bounds."""
        if self.control.target is not None:
            return float(self.control.target[0]), float(self.control.target[1])
        xmin, ymin, xmax, ymax = self.array.bounds()
        return 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)

    def gateway_cell(self) -> int:
        """Index (in cell order) of the gateway cell."""
        idx = self.array.cell_indices()
        hit = np.flatnonzero((idx == np.asarray(self.network.gateway)).all(axis=1))
        return int(hit[0])

    def with_overrides(self, *, seed: int | None = None, duration: float | None = None) -> Scenario:
        """A re-validated copy with ``run.seed`` / ``run.duration`` replaced (CLI overrides)."""
        run = self.run.model_dump()
        if seed is not None:
            run["seed"] = seed
        if duration is not None:
            run["duration"] = duration
        data = self.model_dump(by_alias=True, exclude_unset=False)
        data["run"] = run
        try:
            return Scenario.model_validate(data)
        except ValidationError as exc:
            problems = _format_errors(exc)
            problems = [
                p.replace("run.seed", "--seed").replace("run.duration", "--duration")
                if p.startswith(("run.seed", "run.duration"))
                else p
                for p in problems
            ]
            raise ScenarioError(problems, self.name) from None

    def layout(self):
        """The array as a ``plant.ArrayLayout`` (cells in the order of ``array.cell_indices()``)."""
        return Scenario.layout_of(self.array)

    @staticmethod
    def layout_of(a: ArraySection):
        """``plant.ArrayLayout`` of an ``[array]`` section."""
        import plant

        if a.positions is None:
            holes = [tuple(h) for h in a.holes]
            return plant.ArrayLayout.grid(a.rows, a.cols, a.spacing, holes=holes)
        spacing = a.spacing if "spacing" in a.model_fields_set else None
        return plant.ArrayLayout.from_positions(
            np.asarray(a.positions, dtype=float),
            indices=None if a.indices is None else np.asarray(a.indices, dtype=int),
            spacing=spacing,
        )

    def rigid_objects(self) -> list:
        """The ``[[object]]`` tables as ``plant.RigidObject`` instances, in order."""
        import plant

        return [_rigid_object(plant, o) for o in self.objects]

    def faults_records(self) -> list:
        """The ``[[faults]]`` tables as ``cellnet.faults`` records, one to one, in order."""
        from cellnet.faults import Fault

        return [Fault.from_dict(f.record_dict()) for f in self.faults]


def _fill_object_names(data: Any) -> Any:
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


# ---------------------------------------------------------------------------------------------
# Cross-section checks


def _cross_problems(
    *,
    run: RunSection | None,
    array: ArraySection | None,
    plant: PlantSection | None,
    objects: list[tuple[int, ObjectSpec]],
    control: ControlSection | None,
    sensing: SensingSection | None,
    network: NetworkSection | None,
    faults: list[tuple[int, FaultSpec]],
    cell: CellSection | None,
) -> list[tuple[tuple[str | int, ...], str]]:
    """Checks that need more than one section; sections that did not validate are None/absent."""
    problems: list[tuple[tuple[str | int, ...], str]] = []

    if array is not None:
        xmin, ymin, xmax, ymax = array.bounds()
        span = f"the cells span x {xmin:g}..{xmax:g} m, y {ymin:g}..{ymax:g} m"
        eps = 1e-9

        def off(p) -> bool:
            return not (xmin - eps <= p[0] <= xmax + eps and ymin - eps <= p[1] <= ymax + eps)

        for i, o in objects:
            if off(o.pose):
                problems.append(
                    (
                        ("object", i, "pose"),
                        f"({o.pose[0]:g}, {o.pose[1]:g}) is off the array; {span}",
                    )
                )
            if o.target is not None and off(o.target):
                problems.append(
                    (
                        ("object", i, "target"),
                        f"({o.target[0]:g}, {o.target[1]:g}) is off the array; {span}",
                    )
                )
            for j, w in enumerate(o.waypoints or []):
                if off(w):
                    problems.append(
                        (
                            ("object", i, "waypoints", j),
                            f"({w[0]:g}, {w[1]:g}) is off the array; {span}",
                        )
                    )
        if control is not None and control.target is not None and off(control.target):
            t = control.target
            problems.append(
                (("control", "target"), f"({t[0]:g}, {t[1]:g}) is off the array; {span}")
            )

        idx = {tuple(map(int, rc)) for rc in array.cell_indices()}
        if network is not None and tuple(network.gateway) not in idx:
            r, c = network.gateway
            problems.append(
                (
                    ("network", "gateway"),
                    f"[{r}, {c}] is not a cell of the array (a hole or off the grid)",
                )
            )
        for i, f in faults:
            for j, rc in enumerate(f.cells):
                if tuple(rc) not in idx:
                    problems.append(
                        (("faults", i, "cells", j), f"{list(rc)} is not a cell of the array")
                    )
            if f.pairs():
                for j, pair in enumerate(f.pairs()):
                    for rc in pair:
                        if tuple(rc) not in idx:
                            problems.append(
                                (
                                    ("faults", i, "links", j),
                                    f"{list(rc)} is not a cell of the array",
                                )
                            )
                            break

        on_array = [(i, o) for i, o in objects if not off(o.pose)]
        problems.extend(_support_problems(array, on_array))

    names: dict[str, int] = {}
    for i, o in objects:
        if o.name in names:
            problems.append(
                (
                    ("object", i, "name"),
                    f"{o.name!r} is already the name of object[{names[o.name]}]",
                )
            )
        else:
            names[o.name] = i

    if control is not None and control.mode == "closed-loop" and control.target is None:
        for i, o in objects:
            if not o.goals():
                problems.append(
                    (
                        ("object", i, "target"),
                        "missing: closed-loop control needs object target/waypoints or "
                        "control.target",
                    )
                )

    if plant is not None:
        step_rate = 1.0 / plant.dt
        if run is not None:
            if plant.dt >= run.duration:
                problems.append(
                    (("plant", "dt"), f"{plant.dt:g} s is not shorter than run.duration")
                )
            if run.trace_rate > step_rate * (1 + 1e-9):
                problems.append(
                    (
                        ("run", "trace_rate"),
                        f"{run.trace_rate:g} Hz is faster than 1/plant.dt = {step_rate:g} Hz",
                    )
                )
        if control is not None and control.rate > step_rate * (1 + 1e-9):
            problems.append(
                (
                    ("control", "rate"),
                    f"{control.rate:g} Hz is faster than 1/plant.dt = {step_rate:g} Hz",
                )
            )
        if (
            sensing is not None
            and sensing.source == "camera"
            and sensing.rate > step_rate * (1 + 1e-9)
        ):
            problems.append(
                (
                    ("sensing", "rate"),
                    f"{sensing.rate:g} Hz is faster than 1/plant.dt = {step_rate:g} Hz",
                )
            )
        if (
            cell is not None
            and plant.actuators == "emulated"
            and cell.rti_period < plant.dt * (1 - 1e-9)
        ):
            problems.append(
                (
                    ("cell", "rti_period"),
                    f"{cell.rti_period:g} s is shorter than plant.dt = {plant.dt:g} s",
                )
            )
    return problems


def _support_problems(
    array: ArraySection, objects: list[tuple[int, ObjectSpec]]
) -> list[tuple[tuple[str | int, ...], str]]:
    """An object must be carried at its initial pose: >= 3 non-colinear supports with the CM
    inside their convex hull (eq. 8-13), checked with ``plant.supports``/``normal_forces``."""
    try:
        import plant
    except ImportError:  # pragma: no cover - plant is part of the project
        return []
    out: list[tuple[tuple[str | int, ...], str]] = []
    try:
        layout = Scenario.layout_of(array)
    except ValueError as exc:
        return [(("array",), str(exc))]
    for i, o in objects:
        try:
            obj = _rigid_object(plant, o)
            cells = plant.supports(layout, obj, o.pose)
            cm_xy = np.array(o.pose[:2], dtype=float)
            plant.normal_forces(layout.positions[cells], cm_xy, obj.weight)
        except plant.TipOffError as exc:
            out.append(
                (
                    ("object", i, "pose"),
                    f"the object is not carried by the array there ({exc.reason}); "
                    "it needs >= 3 non-colinear supports around its CM",
                )
            )
        except ValueError as exc:
            out.append((("object", i), str(exc)))
    return out


def _rigid_object(plant: Any, o: ObjectSpec) -> Any:
    if o.shape == "rectangle":
        shape = plant.Shape.rectangle(*o.size)
    else:
        shape = plant.Shape.polygon(np.asarray(o.vertices, dtype=float))
    kwargs: dict[str, Any] = {"name": o.name, "shape": shape, "mass": o.mass}
    if o.cm is not None:
        kwargs["cm"] = np.asarray(o.cm, dtype=float)
    if o.inertia is not None:
        kwargs["J"] = o.inertia
    return plant.RigidObject(**kwargs)


# ---------------------------------------------------------------------------------------------
# Formatting pydantic errors as one line per problem


_SECTION_MODELS: dict[str, type[BaseModel]] = {
    "run": RunSection,
    "array": ArraySection,
    "plant": PlantSection,
    "control": ControlSection,
    "sensing": SensingSection,
    "network": NetworkSection,
    "cell": CellSection,
}


def _unwrap(tp: Any) -> Any:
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


def _is_model_or_container(tp: Any) -> bool:
    tp = _unwrap(tp)
    return (isinstance(tp, type) and issubclass(tp, BaseModel)) or typing.get_origin(tp) in (
        list,
        tuple,
    )


def _keys_of(model: type[BaseModel]) -> list[str]:
    return [
        (f.validation_alias if isinstance(f.validation_alias, str) else name)
        for name, f in model.model_fields.items()
    ]


def _model_at(loc: Sequence[str | int]) -> type[BaseModel] | None:
    """The model class whose keys live at ``loc`` (a path of TOML keys and list indices)."""
    tp: Any = Scenario
    for part in loc:
        tp = _unwrap(tp)
        if isinstance(part, int):
            if typing.get_origin(tp) is list:
                tp = typing.get_args(tp)[0]
            elif typing.get_origin(tp) is tuple:
                args = typing.get_args(tp)
                tp = args[min(part, len(args) - 1)]
            else:
                return None
        else:
            if not (isinstance(tp, type) and issubclass(tp, BaseModel)):
                return None
            match = None
            for name, f in tp.model_fields.items():
                if part in (name, f.validation_alias):
                    match = f.annotation
            if match is None:
                return None
            tp = match
    tp = _unwrap(tp)
    return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def _suggest(word: str, choices: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _format_error(err: dict[str, Any]) -> list[str]:
    loc = tuple(err["loc"])
    kind = err["type"]
    ctx = err.get("ctx") or {}
    # model-validator problems carry their own relative paths
    if kind == "value_error" and isinstance(ctx.get("error"), _Located):
        return [f"{_fmt_loc(loc + rel)}: {msg}" for rel, msg in ctx["error"].problems]
    path = _fmt_loc(loc) or "(top level)"
    value = err.get("input")
    if kind == "extra_forbidden":
        parent = _model_at(loc[:-1])
        hint = _suggest(str(loc[-1]), _keys_of(parent)) if parent else ""
        if parent is Scenario:
            return [f"{path}: unknown section{hint}"]
        return [f"{path}: unknown key{hint}"]
    if kind == "missing":
        if loc and isinstance(loc[-1], int):
            return [f"{_fmt_loc(loc[:-1])}: too few values (item {loc[-1]} is missing)"]
        if len(loc) == 1 and loc[0] in ("array", "object"):
            table = "[[object]]" if loc[0] == "object" else "[array]"
            return [f"{path}: missing required section {table}"]
        return [f"{path}: missing required key"]
    if kind == "too_long":
        return [
            f"{path}: too many values ({ctx.get('actual_length')}, at most {ctx.get('max_length')})"
        ]
    if kind == "too_short":
        return [
            f"{path}: too few values ({ctx.get('actual_length')}, at least {ctx.get('min_length')})"
        ]
    if kind == "literal_error":
        choices = re.findall(r"'([^']*)'", str(ctx.get("expected", "")))
        hint = _suggest(str(value), choices) if isinstance(value, str) else ""
        return [f"{path}: {_short(value)} is not one of {', '.join(choices)}{hint}"]
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {
            "greater_than": ">",
            "greater_than_equal": ">=",
            "less_than": "<",
            "less_than_equal": "<=",
        }[kind]
        bound = next(iter(ctx.values())) if ctx else "?"
        return [f"{path}: must be {op} {bound}, got {_short(value)}"]
    if kind == "model_type" or kind == "dict_type":
        return [f"{path}: must be a table, got {_short(value)}"]
    if kind == "list_type":
        if len(loc) == 1 and loc[0] in ("object", "faults"):
            return [f"{path}: must be a list of tables — write [[{loc[0]}]], not [{loc[0]}]"]
        return [f"{path}: must be a list, got {_short(value)}"]
    if kind == "tuple_type":
        return [f"{path}: must be a list of numbers, got {_short(value)}"]
    if kind in ("float_type", "int_type", "string_type", "bool_type", "finite_number"):
        what = {
            "float_type": "a number",
            "int_type": "an integer",
            "string_type": "a string",
            "bool_type": "true or false",
            "finite_number": "a finite number",
        }[kind]
        return [f"{path}: must be {what}, got {_short(value)}"]
    msg = str(err.get("msg", "invalid"))
    msg = re.sub(r"^(Value error|Assertion failed), ", "", msg)
    msg = msg[:1].lower() + msg[1:]
    return [f"{path}: {msg}"]


def _format_errors(exc: ValidationError) -> list[str]:
    out: list[str] = []
    for err in exc.errors(include_url=False):
        for line in _format_error(err):
            if line not in out:
                out.append(line)
    return out


# ---------------------------------------------------------------------------------------------
# Loading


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
    filled = _fill_object_names(data).get("object")
    if isinstance(filled, list):
        for i, raw in enumerate(filled):
            with contextlib.suppress(ValidationError):
                objects.append((i, ObjectSpec.model_validate(raw)))
    faults: list[tuple[int, FaultSpec]] = []
    if isinstance(data.get("faults"), list):
        for i, raw in enumerate(data["faults"]):
            with contextlib.suppress(ValidationError):
                faults.append((i, FaultSpec.model_validate(raw)))
    problems = _cross_problems(objects=objects, faults=faults, **got)
    return [f"{_fmt_loc(loc)}: {msg}" for loc, msg in problems]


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
        problems = _format_errors(exc)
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


# ---------------------------------------------------------------------------------------------
# Reference documentation generated from the models


def _bounds_text(metadata: Iterable[Any]) -> str:
    ops = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}
    out = []
    for m in metadata:
        for inner in getattr(m, "metadata", None) or [m]:
            for attr, op in ops.items():
                v = getattr(inner, attr, None)
                if v is not None and type(inner).__name__.lower() == attr:
                    out.append(f"{op} {v:g}")
    return (" " + ", ".join(out)) if out else ""


def _type_text(tp: Any, metadata: Iterable[Any] = ()) -> str:
    if typing.get_origin(tp) is Annotated:
        base, *meta = typing.get_args(tp)
        return _type_text(base, [*metadata, *meta])
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return " or ".join(_type_text(a, metadata) for a in args)
    tp_u = _unwrap(tp)
    if tp_u in (float, int, str):
        return tp_u.__name__ + _bounds_text(metadata)
    origin = typing.get_origin(tp_u)
    if origin is Literal:
        return " \\| ".join(f'`"{a}"`' for a in typing.get_args(tp_u))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_text(a) for a in typing.get_args(tp_u) if a is not type(None))
    if origin is list:
        return f"list of {_type_text(typing.get_args(tp_u)[0])}"
    if origin is tuple:
        args = typing.get_args(tp_u)
        return f"[{', '.join(_type_text(a) for a in args)}]"
    if isinstance(tp_u, type) and issubclass(tp_u, BaseModel):
        return "table"
    if tp_u is Any:
        return "see meaning"
    return getattr(tp_u, "__name__", str(tp_u))


def _default_text(f: Any) -> str:
    if f.is_required():
        return "required"
    if f.default_factory is not None:
        v = f.default_factory()
        if isinstance(v, BaseModel):
            return "see below"
        return "`[]`" if v == [] else f"`{v!r}`"
    v = f.default
    if v is None:
        return "none"
    if isinstance(v, tuple):
        return "`[" + ", ".join(f"{x!r}" for x in v) + "]`"
    if isinstance(v, str):
        return f'`"{v}"`'
    return f"`{v!r}`"


def _cell(text: str | None) -> str:
    return (text or "").replace("|", "\\|")


def scenario_reference() -> str:
    """Markdown tables of every scenario key: meaning and unit, type/allowed values, default."""
    parts = []
    sections = [
        ("[run]", RunSection),
        ("[array]", ArraySection),
        ("[plant]", PlantSection),
        ("[[object]]", ObjectSpec),
        ("[control]", ControlSection),
        ("control.gains", Gains),
        ("control.tolerance", Tolerance),
        ("[sensing]", SensingSection),
        ("[network]", NetworkSection),
        ("[[faults]]", FaultSpec),
        ("[cell]", CellSection),
    ]
    top = [(k, f) for k, f in Scenario.model_fields.items() if k in ("name", "description")]
    parts.append(
        "#### top level\n\n| key | meaning, unit | type / allowed | default |\n|---|---|---|---|"
    )
    for k, f in top:
        parts.append(
            f"| `{k}` | {_cell(f.description)} | {_type_text(f.annotation, f.metadata)} "
            f"| {_default_text(f)} |"
        )
    for title, model in sections:
        doc = (model.__doc__ or "").strip().splitlines()[0].split(": ", 1)[-1]
        doc = doc[:1].upper() + doc[1:]
        parts.append(
            f"\n#### {title}\n\n{doc}\n\n| key | meaning, unit | type / allowed | default |\n|---|---|---|---|"
        )
        for k, f in model.model_fields.items():
            parts.append(
                f"| `{k}` | {_cell(f.description)} | {_type_text(f.annotation, f.metadata)} "
                f"| {_default_text(f)} |"
            )
    return "\n".join(parts) + "\n"
