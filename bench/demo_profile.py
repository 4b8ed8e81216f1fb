"""Where a full emulation's wall time goes, per emulated millisecond (the demo by default).

Run: ``.venv/bin/python bench/demo_profile.py [ROW] [--root CHECKOUT]`` (ROW: a full-
emulation row of bench/run_bench.py, default ``demo18``; ``--root``: measure the packages
of another checkout, e.g. a ``git worktree`` of the base commit, with this script).

The run is made as ``mdms run`` makes it (bench/run_bench.py's ``cli_run``), once to warm
up, three times untouched (the fastest is the reference figure), then once with the world's
parts wrapped in timers (each wrapper adds well under a microsecond per call):

* ``tick`` — :meth:`EmulatedArray.fire_tick`: the network advanced to the tick, the
  hardware latched (``latch``, shown on its own too), every cell's firmware tick with
  trio's scheduling of the cell tasks, and their sends;
* ``hardware`` — motors and plant between boundaries (``EmulatedHardware.advance``, or per
  plant step ``EmulatedHardware.step`` on a checkout without it), and ``wheel sync``;
* ``camera`` / ``supervise`` — the supervisor PC: exposures, the controller, commands;
* ``watch`` — the at-target stop rule (``TargetWatch.update``);
* ``trace`` — the recorder's samples;
* ``world`` — what is left: the world task's own loop, trio's run loop and the world's
  wake-ups.
"""

from __future__ import annotations

import argparse
import inspect
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("row", nargs="?", default="demo18")
    ap.add_argument("--root", default=str(HERE.parent), help="the checkout to measure")
    args = ap.parse_args()
    os.environ["MDMS_BENCH_ROOT"] = str(Path(args.root).resolve())  # run_bench's packages
    sys.path.insert(0, str(HERE))
    import run_bench as rb

    import supervisor.camera as cam
    import supervisor.emulated as em
    import supervisor.hardware as hwm
    import supervisor.pc as pcm
    import supervisor.runloop as rl
    from supervisor.runspec import RunSpec

    spec = RunSpec.from_scenario(rb.scenario_for(args.row))
    rb.cli_run(spec)  # warm-up
    best = None
    for _ in range(3):
        t0 = time.perf_counter()
        res = rb.cli_run(spec)
        w = time.perf_counter() - t0
        best = w if best is None else min(best, w)

    acc: dict[str, float] = {}

    def wrap(cls, name: str, key: str) -> None:
        f = getattr(cls, name, None)
        if f is None:
            return
        if inspect.iscoroutinefunction(f):

            async def g(*a, **k):
                t0 = time.perf_counter()
                r = await f(*a, **k)
                acc[key] = acc.get(key, 0.0) + time.perf_counter() - t0
                return r
        else:

            def g(*a, **k):
                t0 = time.perf_counter()
                r = f(*a, **k)
                acc[key] = acc.get(key, 0.0) + time.perf_counter() - t0
                return r

        setattr(cls, name, g)

    parts = [
        (em.EmulatedArray, "fire_tick", "tick"),
        (hwm.EmulatedHardware, "latch", "  latch (in tick)"),
        (hwm.EmulatedHardware, "advance", "hardware"),
        (hwm.EmulatedHardware, "sync", "wheel sync"),
        (cam.Camera, "observe", "camera"),
        (pcm.SupervisorPC, "supervise", "supervise"),
        (rl.TargetWatch, "update", "watch"),
        (rl.Recorder, "sample", "trace"),
    ]
    if not hasattr(hwm.EmulatedHardware, "advance"):
        parts.append((hwm.EmulatedHardware, "step", "hardware"))
    for cls, name, key in parts:
        wrap(cls, name, key)
    t0 = time.perf_counter()
    rb.cli_run(spec)
    wrapped = time.perf_counter() - t0
    ms = res.sim_time_s * 1e3
    print(
        f"{args.row} at {args.root}: {res.sim_time_s:.3f} s emulated, stop={res.stop_reason}; "
        f"{best:.3f} s wall = {best / ms * 1e6:.1f} us per emulated ms "
        f"(wrapped run {wrapped / ms * 1e6:.1f})"
    )
    rest = wrapped
    for key, v in acc.items():
        print(f"  {key:<22} {v / ms * 1e6:7.1f} us/ms")
        if not key.startswith(" "):
            rest -= v
    print(f"  {'world':<22} {rest / ms * 1e6:7.1f} us/ms")


if __name__ == "__main__":
    main()
