"""The grid shapes of the whole-run benchmarks: the demo's closed loop on larger arrays.

:func:`grid_scenario` is the one definition of bench/run_bench.py's ``grid*`` rows; the golden
trace digests (tests/golden/) run two of them too, so both always use the same shapes.
:func:`gateway_lattice` places several gateways (``[network] gateways``) regularly, for
bench/gateways_bench.py.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

SCEN = Path(__file__).resolve().parents[1] / "scenarios"


def _toml(name: str) -> dict:
    with open(SCEN / name, "rb") as fh:
        return tomllib.load(fh)


def gateway_lattice(rows: int, cols: int, g: int) -> list[list[int]]:
    """``g x g`` gateway cells [row, col] on a regular lattice: the centre cell of each of
    the ``g x g`` equal blocks the array is cut into (row ``(2i + 1) rows // 2g``, likewise
    for columns), row by row. ``g = 1`` is the middle cell, bench's one gateway."""
    if g < 1 or g > min(rows, cols):
        raise ValueError(f"g must be in 1..{min(rows, cols)}, got {g}")
    rs = [(2 * i + 1) * rows // (2 * g) for i in range(g)]
    cs = [(2 * j + 1) * cols // (2 * g) for j in range(g)]
    return [[r, c] for r in rs for c in cs]


def grid_scenario(rows: int, cols: int, boxes: int, duration: float, gateways: list | None = None):
    """The demo's closed loop (kinematic field, camera) on a rows x cols array: 38,400 baud,
    the gateway in the middle (or ``gateways``, [row, col] cells, e.g. from
    :func:`gateway_lattice`), one box (or two, side by side) moved 0.2 m in x."""
    from supervisor.scenario import parse_scenario

    d = copy.deepcopy(_toml("mdms18_closed_loop.toml"))
    d["run"]["duration"] = duration
    d["array"].update(rows=rows, cols=cols)
    sp = d["array"]["spacing"]
    cx, cy = sp * (cols - 1) / 2, sp * (rows - 1) / 2
    d["network"] = {"baud": 38400, "gateway": [rows // 2, cols // 2]}
    if gateways is not None:
        d["network"] = {"baud": 38400, "gateways": [list(g) for g in gateways]}
    d["control"].pop("target", None)
    objs = []
    if boxes == 1:
        objs.append(
            {
                "name": "box",
                "size": [0.372, 0.252],
                "mass": 1.0,
                "pose": [cx - 0.1, cy, 0.3],
                "target": [cx + 0.1, cy, 0.0],
            }
        )
    else:
        for j, dx in enumerate((-0.25 * cols * sp, 0.25 * cols * sp)):
            objs.append(
                {
                    "name": f"box{j}",
                    "size": [0.372, 0.252],
                    "mass": 1.0 + 0.2 * j,
                    "pose": [cx + dx - 0.1, cy, 0.3],
                    "target": [cx + dx + 0.1, cy, 0.0],
                }
            )
    d["object"] = objs
    return parse_scenario(d, name=f"grid{rows}x{cols}")
