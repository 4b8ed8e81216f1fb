"""Benchmark of ``mdms sweep``: parallel efficiency and the engine's per-run overhead.

Run: ``.venv/bin/python bench/sweep_bench.py [--jobs N] [--runs N] [--tiny N]
[--engine joblib|dask|both]`` (~1-2 min on two cores).

Two measurements, both through :func:`supervisor.sweep.run` exactly as ``mdms sweep`` runs:

* **Parallel efficiency** on runs of about 1 s or more: ``--runs`` seeds of the shipped
  demo (``scenarios/mdms18_closed_loop.toml``, full emulation, until it stops at its
  target). First every run alone, one after another in this process
  (:func:`supervisor.sweep.runner.execute`, imports warmed up first): the sum of those
  single-run wall times, ``T1``. Then the same runs as a sweep on ``W`` workers, wall time
  ``Tw``. Efficiency = ``(T1 / W) / Tw`` (goal >= 0.8 on two cores). ``cold`` includes
  the workers' start and their imports (the Dask LocalCluster is started before the
  clock runs); ``warm`` is a second sweep of new seeds on the same workers.
* **Engine overhead per run**: ``--tiny`` runs that do almost nothing (an ideal-actuator
  open-loop scenario for 10 ms), on a warm pool. Overhead per run =
  ``(W * Tw - sum of the runs' own wall times in the workers) / n``: the worker time not
  spent inside :func:`~supervisor.sweep.runner.execute` — dispatch, pickling, the result's
  way back, the journal (goal <= 50 ms locally).

The machine may be shared: the load average before and after, the *stretch* — the mean
wall time of a run inside the sweep over its mean alone (1.0 when the workers had their
cores to themselves) — and the *core share* — the runs' CPU time over their wall time (1.0
when a worker never waited for a CPU) — are printed with the figures, to tell a slow
engine from a busy machine; ``cpu x`` is the runs' CPU time in the sweep over their CPU
time alone (1.0: the workers did no more work than a lone run), ``main cpu`` the CPU
seconds the ``mdms sweep`` process itself used meanwhile.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from supervisor.sweep import driver  # noqa: E402
from supervisor.sweep.engines import make_engine  # noqa: E402
from supervisor.sweep.plan import make_plan  # noqa: E402
from supervisor.sweep.runner import Task, execute  # noqa: E402
from supervisor.sweep.spec import loads_sweep  # noqa: E402

DEMO = ROOT / "scenarios" / "mdms18_closed_loop.toml"
TINY = """
[scenario.run]
duration = 0.01
[scenario.array]
rows = 3
cols = 3
spacing = 0.12
[scenario.plant]
actuators = "ideal"
[[scenario.object]]
size = [0.25, 0.25]
mass = 1.0
pose = [0.12, 0.12, 0.1]
[scenario.control]
mode = "open-loop"
field = "elliptic"
[scenario.sensing]
source = "ideal"
"""


def demo_sweep(n: int, seed: int):
    return loads_sweep(
        f'[sweep]\nscenario = "{DEMO}"\nseed = {seed}\nseeds = {n}\nmetrics = ["reached_target"]\n',
        "bench_demo",
    )


def tiny_sweep(n: int, seed: int):
    return loads_sweep(
        f'[sweep]\nseed = {seed}\nseeds = {n}\nmetrics = ["final.box.x"]\n' + TINY, "bench_tiny"
    )


def singles(sweep) -> tuple[list[float], float, float]:
    """Each run of the sweep alone, in this process: the wall times, the share of a core
    the process got (CPU time / wall time) and the CPU time."""
    plan = make_plan(sweep)
    out, cpu = [], 0.0
    for r in plan.runs:
        t0 = time.perf_counter()
        o = execute(Task(r.run_hash, sweep.base_name, r.scenario))
        out.append(time.perf_counter() - t0)
        cpu += o.cpu_s
        assert o.status == "ok", o.message
    return out, cpu / sum(out), cpu


def timed_sweep(sweep, engine, jobs: int):
    """Wall time of the sweep and its runs' own wall times (timings.csv)."""
    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), time.process_time()
        res = driver.run(sweep, out=tmp, engine=engine, jobs=jobs, plots=False)
        wall, main_cpu = time.perf_counter() - t0, time.process_time() - c0
        import csv

        with open(Path(tmp) / "timings.csv") as f:
            rows = list(csv.DictReader(f))
    assert res.status == "complete", res.message
    inner = [float(r["wall_s"]) for r in rows]
    cpu = sum(float(r["cpu_s"]) for r in rows)
    return wall, inner, cpu / sum(inner), cpu, main_cpu


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv=None) -> int:
    import joblib

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=joblib.cpu_count())
    ap.add_argument("--runs", type=int, default=8, help="demo runs for the efficiency")
    ap.add_argument("--tiny", type=int, default=60, help="tiny runs for the overhead")
    ap.add_argument("--engine", choices=("joblib", "dask", "both"), default="both")
    args = ap.parse_args(argv)
    W = args.jobs
    engines = ["joblib", "dask"] if args.engine == "both" else [args.engine]
    print(f"cores {os.cpu_count()}, workers W = {W}, load average before {load()}")

    singles(tiny_sweep(2, 99))  # warm up this process's imports
    t_demo, share1, cpu1 = singles(demo_sweep(args.runs, 1))
    T1 = sum(t_demo)
    print(
        f"single runs alone: {args.runs} demo runs, {min(t_demo):.2f}-{max(t_demo):.2f} s each, "
        f"sum T1 = {T1:.2f} s, core share {share1:.2f}"
    )
    print(
        f"{'engine':8s} {'case':6s} {'Tw (s)':>8s} {'T1/W (s)':>9s} {'efficiency':>10s} "
        f"{'stretch':>8s} {'core share':>10s} {'cpu x':>6s} {'main cpu':>8s}"
    )
    for eng in engines:
        engine = make_engine(eng, W)  # cold: the first sweep starts the workers' imports
        try:
            for case, seed in (("cold", 1), ("warm", 2)):
                sweep = demo_sweep(args.runs, seed)
                if case == "cold":
                    t1, c1 = T1, cpu1
                else:
                    walls, _, c1 = singles(sweep)
                    t1 = sum(walls)
                wall, inner, share, cpu, main_cpu = timed_sweep(sweep, engine, W)
                stretch = (sum(inner) / len(inner)) / (t1 / args.runs)
                print(
                    f"{eng:8s} {case:6s} {wall:8.2f} {t1 / W:9.2f} {t1 / W / wall:10.2f} "
                    f"{stretch:8.2f} {share:10.2f} {cpu / c1:6.2f} {main_cpu:8.2f}"
                )
        finally:
            engine.close()
    print(f"engine overhead per run ({args.tiny} runs of 10 ms emulated, warm pool):")
    for eng in engines:
        engine = make_engine(eng, W)  # one engine for both sweeps: the second one is warm
        try:
            timed_sweep(tiny_sweep(W * 2, 7), engine, W)
            wall, inner, *_ = timed_sweep(tiny_sweep(args.tiny, 8), engine, W)
        finally:
            engine.close()
        over = (W * wall - sum(inner)) / args.tiny
        print(
            f"  {eng:8s} sweep {wall:6.2f} s, runs' own time {sum(inner):6.2f} s -> "
            f"{1000 * over:6.1f} ms per run (goal <= 50)"
        )
    print(f"load average after {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
