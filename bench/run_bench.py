"""Benchmark of whole runs: every issue-6 target measured in one run, one table.

Run: ``.venv/bin/python bench/run_bench.py [--quick] [--rows NAME,NAME...]`` (~3-4 min).

Every row runs in its own subprocess (``--row NAME``; the child prints one JSON line), so
the peak memory of a row (``ru_maxrss`` of that child: imports included, ~100 MiB) and its
heap state do not pollute the others. Rows:

* ``demo18`` — the shipped demo ``scenarios/mdms18_closed_loop.toml`` as it is (full
  emulation: built-in firmware with localisation, 9600-baud network, camera, plant and
  motors), until it stops (``at_target``, ~5 s). Target >= 100 emulated s / wall s.
* ``grid10x10`` — the same closed loop on a 10 x 10 array (100 cells), 3 s.
* ``grid32x32`` — 1,000-ish cells (32 x 32 = 1,024) with two boxes, full emulation, 6 s
  (localisation, every result in at ~2.8 s; then closed-loop control: two Command floods per
  30 Hz control period, each crossing all ~4,000 link directions, ~176,000 frames per
  emulated second). Target >= 1.
* ``grid100x100`` — 10,000 cells, one box, full emulation, 0.5 s. Target: runs, < 2 GiB.
* ``*_direct`` — the same run with ``cell_executor = "direct"`` (the world task runs every
  cell's tick itself, in cell order, instead of one trio task per cell; same trace bytes):
  what the per-cell trio scheduling costs.
* ``plant_scaling`` — the cost of one hardware step as the emulation does it
  (``Plant.step`` with wheel speeds that change at every step + ``Plant.cell_forces``), one
  box at rest-ish in the middle of a 10 x 10 and of a 100 x 100 array. Target: ratio
  (10,000 / 100 cells) <= 1.5.
* ``ideal_*`` — the shipped open-loop scenarios (``actuators = "ideal"``) through the
  orchestrator, full duration. Target >= 1000.

Columns: ``emul/wall`` = emulated seconds per wall second of the whole run (the trio run
only: scenario parsing and imports excluded, array construction included);
``floor x`` = efficiency against the floor: the bare trio floor (``bench/cells_bench.py``'s
:func:`floor`: the same number of tasks woken from one :class:`firmware.task.SharedTick`,
doing nothing), measured in the same subprocess right before the run, in cell-ticks per
second, divided by the run's cell-ticks per second counting *all* of the run's wall time (the building of
the array included: notes give it separately, with the ratio without it)
(target <= 2); Short rows are run several times (``REPEATS``; ideal rows 5 times) and the fastest run
kept, since the machine may be shared. ``cells x`` = the same but counting only the wall
time spent from firing
the tick until every cell has finished it (cell tasks + trio scheduling + their network
sends); ``peak MiB`` = ``ru_maxrss`` of the row's subprocess. The notes also give the
ratio per second of the process's CPU time (``time.process_time``: without the time the
process waited for a CPU or the hypervisor gave the CPU to someone else), to tell a slow
run from a busy machine.
"""

from __future__ import annotations

import argparse
import copy
import gc
import json
import math
import resource
import subprocess
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

SCEN = ROOT / "scenarios"

TARGETS = {
    "demo18": ">= 100",
    "demo18_direct": "(option)",
    "grid10x10": "(table)",
    "grid10x10_direct": "(option)",
    "grid32x32": ">= 1",
    "grid32x32_direct": "(option)",
    "grid100x100": "< 2 GiB",
    "grid100x100_direct": "(option)",
    "plant_scaling": "<= 1.5",
    "ideal_elliptic_orientable": ">= 1000",
    "ideal_elliptic_unorientable": ">= 1000",
    "ideal_squeeze": ">= 1000",
}
ROWS = list(TARGETS)
REPEATS = {"demo18": 3, "grid10x10": 2}  # runs per row (fastest kept); others: 1


def peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# --------------------------------------------------------------------------- scenarios


def _toml(name: str) -> dict:
    with open(SCEN / name, "rb") as fh:
        return tomllib.load(fh)


def grid_scenario(rows: int, cols: int, boxes: int, duration: float):
    """The demo's closed loop (kinematic field, camera) on a rows x cols array."""
    from supervisor.scenario import parse_scenario

    d = copy.deepcopy(_toml("mdms18_closed_loop.toml"))
    d["run"]["duration"] = duration
    d["array"].update(rows=rows, cols=cols)
    sp = d["array"]["spacing"]
    cx, cy = sp * (cols - 1) / 2, sp * (rows - 1) / 2
    d["network"] = {"baud": 38400, "gateway": [rows // 2, cols // 2]}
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


def scenario_for(row: str):
    from supervisor.scenario import load_scenario

    row = row.removesuffix("_direct")
    if row == "demo18":
        return load_scenario(None)
    if row == "grid10x10":
        return grid_scenario(10, 10, 1, 3.0)
    if row == "grid32x32":
        return grid_scenario(32, 32, 2, 6.0)
    if row == "grid100x100":
        return grid_scenario(100, 100, 1, 0.5)
    name = {
        "ideal_elliptic_orientable": "open_loop_elliptic_orientable.toml",
        "ideal_elliptic_unorientable": "open_loop_elliptic_unorientable.toml",
        "ideal_squeeze": "open_loop_squeeze.toml",
    }[row]
    return load_scenario(SCEN / name)


# --------------------------------------------------------------------------- floor


def floor_rate(n: int, ticks: int) -> float:
    """Bare shared-tick floor in cell-ticks per second (bench/cells_bench.py's floor)."""
    import trio
    import trio.testing
    from cells_bench import floor

    best = math.inf
    for _ in range(2):
        clock = trio.testing.MockClock(autojump_threshold=0)
        wall, _ = trio.run(floor, n, ticks, clock=clock)
        best = min(best, wall)
    return n * ticks / best


# --------------------------------------------------------------------------- rows


def run_full(row: str) -> dict:
    from supervisor import emulated, orchestrator
    from supervisor.runspec import RunSpec

    sc = scenario_for(row)
    spec = RunSpec.from_scenario(sc)
    if row.endswith("_direct"):
        spec = spec.replace(cell_executor="direct")
    n = spec.layout.n_cells
    rti = float(spec.rti_period or 0.01)
    ticks_floor = max(20, min(2000, int(40000 / n)))
    floor = floor_rate(n, ticks_floor)
    gc.collect()

    # measure the time the cells take per tick: wrap fire_tick (fire -> barrier done)
    acc = {"cells": 0.0, "ticks": 0}
    orig = emulated.EmulatedArray.fire_tick

    async def timed_fire_tick(self, t):
        w0 = time.perf_counter()
        await orig(self, t)
        acc["cells"] += time.perf_counter() - w0
        acc["ticks"] += 1

    orig_init = emulated.EmulatedArray.__init__

    def timed_init(self, *a, **kw):
        w0 = time.perf_counter()
        orig_init(self, *a, **kw)
        acc["build"] = acc.get("build", 0.0) + time.perf_counter() - w0

    emulated.EmulatedArray.fire_tick = timed_fire_tick
    emulated.EmulatedArray.__init__ = timed_init
    best = None
    try:
        # the machine is shared: short rows are repeated and the fastest run kept
        for _ in range(REPEATS.get(row.removesuffix("_direct"), 1)):
            acc.update(cells=0.0, ticks=0, build=0.0)
            c0 = time.process_time()
            t0 = time.perf_counter()
            res = orchestrator.run(spec, progress=False)
            wall = time.perf_counter() - t0
            acc["cpu"] = time.process_time() - c0
            if best is None or wall < best[0]:
                best = (wall, res, dict(acc))
    finally:
        emulated.EmulatedArray.fire_tick = orig
        emulated.EmulatedArray.__init__ = orig_init
    wall, res, acc = best
    sim = res.sim_time_s
    ticks = acc["ticks"]
    run_rate = n * ticks / wall
    cell_rate = n * ticks / acc["cells"] if acc["cells"] else math.nan
    return {
        "row": row,
        "cells": n,
        "sim_s": sim,
        "wall_s": wall,
        "ratio": sim / wall,
        "floor_x": floor / run_rate,
        "cells_x": floor / cell_rate,
        "floor_rate": floor,
        "ticks": ticks,
        "rti": rti,
        "stop": res.stop_reason,
        "build_s": acc.get("build", 0.0),
        "ratio_run": sim / (wall - acc.get("build", 0.0)),
        "ratio_cpu": sim / acc["cpu"],
        "localised": f"{res.localisation.get('cells_correct')}/{n}",
        "peak_mib": peak_mib(),
    }


def run_ideal(row: str) -> dict:
    from supervisor import orchestrator

    sc = scenario_for(row)
    orchestrator.run(sc, progress=False, duration=0.5)  # warm-up (imports, caches)
    best = None
    cpu = None
    for _ in range(5):
        c0 = time.process_time()
        t0 = time.perf_counter()
        res = orchestrator.run(sc, progress=False)
        wall = time.perf_counter() - t0
        c = time.process_time() - c0
        best = wall if best is None else min(best, wall)
        cpu = c if cpu is None else min(cpu, c)
    return {
        "row": row,
        "cells": res.layout.n_cells,
        "sim_s": res.sim_time_s,
        "wall_s": best,
        "ratio": res.sim_time_s / best,
        "ratio_cpu": res.sim_time_s / cpu,
        "stop": res.stop_reason,
        "peak_mib": peak_mib(),
    }


def plant_step_cost(rows: int, cols: int, steps: int) -> float:
    """Seconds per hardware step: Plant.step(V_i) + cell_forces, V changing every step."""
    import numpy as np

    import plant

    sp = 0.12
    lay = plant.ArrayLayout.grid(rows, cols, sp)
    box = plant.RigidObject("box", plant.Shape.rectangle(0.372, 0.252), 1.0)
    cx, cy = sp * (cols - 1) / 2, sp * (rows - 1) / 2
    p = plant.Plant(lay, [box], [(cx + 0.01, cy + 0.02, 0.3)], mu=5.0, dt=1e-3)
    P = lay.positions
    base = np.zeros_like(P)
    base[:, 0] = -0.2 * (P[:, 0] - cx)  # an elliptic-like restoring field ...
    base[:, 1] = -0.3 * (P[:, 1] - cy)
    rot = np.stack([-(P[:, 1] - cy), P[:, 0] - cx], axis=1)
    Vs = [base + 0.05 * math.sin(0.01 * i) * rot for i in range(64)]  # ... that changes
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for i in range(steps):
            p.step(Vs[i % 64])
            p.cell_forces  # noqa: B018 - the emulation reads it every step
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def run_plant_scaling(row: str) -> dict:
    small = plant_step_cost(10, 10, 2000)
    big = plant_step_cost(100, 100, 2000)
    return {
        "row": row,
        "cells": "100/10000",
        "us_small": small * 1e6,
        "us_big": big * 1e6,
        "ratio": big / small,
        "peak_mib": peak_mib(),
    }


def run_row(row: str) -> dict:
    if row == "plant_scaling":
        return run_plant_scaling(row)
    if row.startswith("ideal_"):
        return run_ideal(row)
    return run_full(row)


# --------------------------------------------------------------------------- table


def fmt(r: dict) -> str:
    row = r["row"]
    tgt = TARGETS.get(row, "")
    if "error" in r:
        return f"{row:<28} {'':>9} ERROR: {r['error']}"
    if row == "plant_scaling":
        note = f"{r['us_small']:.1f} us/step @100, {r['us_big']:.1f} us/step @10000"
        return (
            f"{row:<28} {r['cells']:>9} {r['ratio']:>10.2f} {'':>8} {'':>8} "
            f"{r['peak_mib']:>9.0f} {tgt:>9}  {note}"
        )
    fl = f"{r['floor_x']:.2f}" if "floor_x" in r else ""
    cl = f"{r['cells_x']:.2f}" if "cells_x" in r else ""
    note = f"{r['sim_s']:.2f} s emulated in {r['wall_s']:.2f} s, stop={r['stop']}"
    if "ratio_cpu" in r:  # per second of this process's CPU time: what host load hides
        note += f", {r['ratio_cpu']:.3g}x per CPU s"
    if "localised" in r:
        note += f", localised {r['localised']}"
    if r.get("build_s", 0.0) > 0.05:
        note += f"; build {r['build_s']:.2f} s, {r['ratio_run']:.3f}x without it"
    return (
        f"{row:<28} {r['cells']:>9} {r['ratio']:>10.2f} {fl:>8} {cl:>8} "
        f"{r['peak_mib']:>9.0f} {tgt:>9}  {note}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--row", help="(internal) run one row, print JSON")
    ap.add_argument("--rows", help="comma-separated subset of rows")
    ap.add_argument("--json", help="also write the results to this JSON file")
    args = ap.parse_args()
    if args.row:
        print(json.dumps(run_row(args.row)))
        return
    rows = args.rows.split(",") if args.rows else ROWS
    print(
        "mdms run benchmark — virtual time (MockClock); one subprocess per row; "
        "emul/wall = emulated s per wall s"
    )
    print(
        f"{'scenario':<28} {'cells':>9} {'emul/wall':>10} {'floor x':>8} {'cells x':>8} "
        f"{'peak MiB':>9} {'target':>9}  notes"
    )
    results = []
    t_all = time.perf_counter()
    for row in rows:
        proc = subprocess.run(
            [sys.executable, __file__, "--row", row], capture_output=True, text=True, cwd=ROOT
        )
        try:
            r = json.loads(proc.stdout.strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            r = {"row": row, "error": tail}
        results.append(r)
        print(fmt(r), flush=True)
    print(
        f"(plant_scaling: emul/wall column = cost ratio 10,000 / 100 cells; "
        f"floor x / cells x: target <= 2; total {time.perf_counter() - t_all:.0f} s)"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
