"""How the number of gateways (``[network] gateways``) moves localisation on large arrays.

Run: ``.venv/bin/python bench/gateways_bench.py [--sizes 32,100] [--g 1,2,4,5]
[--duration 32=6,100=3] [--repeat N] [--json FILE]``.

Each configuration is bench/run_bench.py's grid row (:func:`grids.grid_scenario`: the
demo's closed loop, 38,400 baud, one box on 100 x 100 and two on 32 x 32) with ``g x g``
gateways on a regular lattice (:func:`grids.gateway_lattice`; ``g = 1`` is the row's own
middle gateway, so that line is the bench row itself, longer). For each it prints the
emulated time at which the supervisor had every cell's localisation result
(``converged_at_s``; ``-`` if not within the run), the results in at the end of the run,
the busiest link's utilisation, the run's wall time and emulated seconds per wall second,
and, where every result came in, the wall time of the same run stopped there (``wall to
all in``: what localising the array costs, without the control phase after it). Every run
is its own subprocess (``--one ROWS G DURATION``: one JSON line), so one run's heap does not
slow the next; with ``--repeat N`` each is run N times and the fastest wall time kept (the
emulated figures are the same every time).

Why it matters: with one gateway every result crosses the one gateway link (at 38,400 baud
about 22 s of airtime for 10,000 cells, batched) and the localisation wave needs ~100 hops
(one RTI tick each) to cross a 100 x 100 array; with ``g x g`` gateways the waves start at
every gateway and each link carries about ``1 / g^2`` of the results.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def one(rows: int, g: int, duration: float) -> dict:
    """Run one configuration in this process; its figures."""
    from grids import gateway_lattice, grid_scenario

    from supervisor import orchestrator
    from supervisor.runspec import RunSpec

    boxes = 1 if rows >= 100 else 2
    gws = gateway_lattice(rows, rows, g)
    sc = grid_scenario(rows, rows, boxes, duration, gateways=gws if g > 1 else None)
    spec = RunSpec.from_scenario(sc)
    w0 = time.perf_counter()
    res = orchestrator.run(spec, progress=False)
    wall = time.perf_counter() - w0
    loc = res.localisation
    util = res.network.get("utilisation", {}) if isinstance(res.network, dict) else {}
    return {
        "rows": rows,
        "gateways": len(gws),
        "duration_s": duration,
        "sim_time_s": float(res.sim_time_s),
        "converged_at_s": loc.get("converged_at_s"),
        "cells_correct": loc.get("cells_correct"),
        "cells_total": loc.get("cells_total"),
        "utilisation_max": util.get("max"),
        "busiest": util.get("busiest"),
        "wall_s": wall,
        "speed": float(res.sim_time_s) / wall if wall > 0 else None,
    }


def _fastest(rows: int, g: int, duration: float, repeat: int) -> dict:
    """The figures of ``repeat`` subprocess runs of one configuration, the fastest wall's."""
    best = None
    for _ in range(max(1, repeat)):
        cmd = [sys.executable, str(Path(__file__).resolve()), "--one", str(rows), str(g)]
        cmd.append(repr(float(duration)))
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        if best is None or r["wall_s"] < best["wall_s"]:
            best = r
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="32,100", help="array sides, comma-separated")
    ap.add_argument("--g", default="1,2,4,5", help="gateways per side (g x g), comma-separated")
    ap.add_argument(
        "--duration", default="32=6,100=3", help="emulated seconds per size, SIZE=S,..."
    )
    ap.add_argument("--repeat", type=int, default=1, help="runs per figure (fastest kept)")
    ap.add_argument("--json", default=None, help="also write every row to this file")
    ap.add_argument("--one", nargs=3, metavar=("ROWS", "G", "DURATION"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        rows, g, dur = int(args.one[0]), int(args.one[1]), float(args.one[2])
        print(json.dumps(one(rows, g, dur)))
        return 0
    durations = {int(k): float(v) for k, v in (p.split("=") for p in args.duration.split(","))}
    out = []
    head = (
        f"{'array':>9} {'gws':>4} {'run s':>6} {'all in at s':>11} {'results in':>13} "
        f"{'util max':>8} {'wall s':>7} {'emu s/wall s':>12} {'wall to all in':>14}"
    )
    print(head)
    for rows in (int(s) for s in args.sizes.split(",")):
        for g in (int(s) for s in args.g.split(",")):
            r = _fastest(rows, g, durations.get(rows, 3.0), args.repeat)
            r["wall_to_all_in_s"] = None
            if r["converged_at_s"] is not None:  # the same run, stopped once all are in
                r["wall_to_all_in_s"] = _fastest(rows, g, r["converged_at_s"] + 0.005, args.repeat)[
                    "wall_s"
                ]
            out.append(r)
            conv = "-" if r["converged_at_s"] is None else f"{r['converged_at_s']:.3f}"
            to_all = "-" if r["wall_to_all_in_s"] is None else f"{r['wall_to_all_in_s']:.1f}"
            got = f"{r['cells_correct']}/{r['cells_total']}"
            print(
                f"{rows:>4}x{rows:<4} {r['gateways']:>4} {r['sim_time_s']:>6.2f} {conv:>11} "
                f"{got:>13} {r['utilisation_max'] or 0:>8.2f} {r['wall_s']:>7.1f} "
                f"{r['speed']:>12.3f} {to_all:>14}",
                flush=True,
            )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
