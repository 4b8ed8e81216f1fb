"""Benchmark: cell ticks per second of the emulated firmware against the shared-tick floor.

For 18, 1,000 and 10,000 cells, in one run, in virtual time (MockClock, autojump):

* **floor** — the bare design: N trio tasks served by one :class:`firmware.task.SharedTick`
  exactly as :func:`firmware.task.run_cell` is (``await tick.serve(fn)``: parked with trio's
  low-level ``wait_task_rescheduled``, all rescheduled by one ``fire``), the same ticker loop
  as the cells run fires it, and the handler does nothing.
* **cells** — N :func:`firmware.task.run_cell` tasks running the built-in firmware on the
  real ``cellnet`` endpoints (idle network: localised cells, one kinematic-field command
  already received, so every tick does the built-in firmware's real work: poll the inbox,
  presence edge check, timers, two 16-bit PI updates on the encoder differences, the duty
  register writes), with the orchestrator's per-tick HAL work (encoder sampling into the
  pending registers, latch) and the vectorised motor step (10 plant steps of 1 ms per 10 ms
  RTI tick).

Both sides run the identical ticker (sleep until the boundary, fire, sleep half a period),
each size twice, interleaved, best run kept (the machine is shared). Columns:

* ``floor`` / ``cells`` — cell-ticks per second; ``cells`` counts the wall time of the cell
  tasks and the HAL latch but not the motor model (plant work, reported separately in
  ``motor ms/tick``); ``ratio`` = floor ÷ cells (target ≤ 2), ``ratio+motor`` the same with
  the motor step included;
* ``emulated s / wall s`` — the whole loop, motor included;
* ``peak MiB`` — peak resident set of the process so far (ru_maxrss).

Run: ``.venv/bin/python bench/cells_bench.py``.
"""

from __future__ import annotations

import gc
import math
import resource
import sys
import time
from pathlib import Path

import numpy as np
import trio
import trio.testing

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cellnet import Network, Topology
from cellnet.messages import Command, RotMode
from firmware import BuiltinFirmware, CellConfig, HalBank, SharedTick
from firmware.localisation import STEP, port_direction
from firmware.task import make_runtimes, start_cells
from plant.motor import MotorParams, WheelBank

T = 0.01
SIZES = ((18, (3, 6), 3000), (1000, (25, 40), 300), (10000, (100, 100), 40))
REPEATS = 2


async def ticker(tick: SharedTick, ticks: int, before=None, after=None) -> float:
    """Fire ``ticks`` ticks at k·T; wall time of the loop (``before``/``after`` hooks).

    Before timing, every task has started and the heap built so far is moved out of the
    cyclic GC's reach (``gc.freeze``, undone after): trio's per-wake-up allocations trigger
    collections, and a full one traverses every cell object (~44 GC-tracked objects per
    cell; at 10,000 cells that alone cost ~20 % of the tick loop). Both sides get the same
    treatment; an orchestrator should do the same once its array is built.
    """
    await trio.sleep(0)
    gc.collect()
    gc.freeze()
    t0 = time.perf_counter()
    for k in range(1, ticks + 1):
        await trio.sleep_until(k * T)
        if before is not None:
            before()
        tick.fire(k * T)
        await trio.sleep(T / 2)  # every woken task has run
        if after is not None:
            after()
    wall = time.perf_counter() - t0
    gc.unfreeze()
    return wall


async def floor(n: int, ticks: int) -> tuple[float, float]:
    tick = SharedTick(T, t0=T)

    def idle(now, count):  # run_cell without the runtime.step call
        pass

    async with trio.open_nursery() as nursery:
        for _ in range(n):
            nursery.start_soon(tick.serve, idle, 0)
        wall = await ticker(tick, ticks)
        nursery.cancel_scope.cancel()
    assert tick.count == ticks
    return wall, 0.0


def build_cells(rows: int, cols: int):
    indices = [(r, c) for r in range(rows) for c in range(cols)]
    rng = np.random.default_rng(0)
    rotations = [int(k) for k in rng.integers(0, 4, len(indices))]
    topo = Topology.from_grid(indices, rotations)
    n = topo.n_cells
    net = Network(topo, baud=9600)
    hal = HalBank(n)
    cfg = CellConfig(cell=0, spacing=0.12, rti_period=T, command_timeout=1e9)
    runtimes = make_runtimes(n, BuiltinFirmware, hal, net.endpoints, cfg)
    wheels = WheelBank(n, MotorParams(), rotations=np.array(rotations))
    cmd = Command(
        seq=1,
        object_id=0,
        pose=(cols * 0.06, rows * 0.06, 0.0),
        velocity=(0.05, 0.02),
        rot_mode=RotMode.KINEMATIC,
        rot_command=0.5,
    )
    for i, rt in enumerate(runtimes):  # power on, then an idle localised steady state
        rt.step(0.0)
        fw = rt.firmware
        loc = fw.loc
        # the localiser learns its place (its actions are dropped: no frame is sent, the
        # result is not relayed) and every neighbour acknowledges: no timer is left
        (r, c), h = indices[i], rotations[i]
        loc.seed((r, c), h, 1, 0.0)
        for p in loc.ports:
            dr, dc = STEP[port_direction(p, h)]
            loc.receive_ack(p, (r + dr, c + dc), 1, 0.0)
        assert loc.next_deadline() is None and fw.relay.next_due() == math.inf
        fw.on_message(rt.ctx, 0, cmd)  # field evaluated; the next tick re-derives timers
    net.advance(math.inf)
    for ep in net.endpoints:
        ep.poll(math.inf)
    return net, hal, runtimes, wheels


async def cells(rows: int, cols: int, ticks: int) -> tuple[float, float]:
    net, hal, runtimes, wheels = build_cells(rows, cols)
    tick = SharedTick(T, t0=T)
    motor = [0.0]

    def before():
        hal.write_inputs(wheels.encoder_counts, None)
        hal.latch()

    def after():
        t = time.perf_counter()
        duty = hal.duty_fraction()
        for _ in range(10):
            wheels.step(duty, None, T / 10)
        motor[0] += time.perf_counter() - t

    async with trio.open_nursery() as nursery:
        nursery.start_soon(net.run)
        start_cells(nursery, runtimes, tick)
        wall = await ticker(tick, ticks, before, after)
        nursery.cancel_scope.cancel()
    # every cell ran every tick and did real work
    assert all(rt.ctx.tick == ticks for rt in runtimes)
    assert all(rt.firmware.reference_world != (0.0, 0.0) for rt in runtimes)
    assert np.count_nonzero(hal.duty) > len(runtimes)
    return wall, motor[0]


def peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    print(f"RTI period {T * 1e3:.0f} ms; virtual time (MockClock autojump_threshold=0)")
    print(
        f"{'cells':>7} {'ticks':>6} {'floor':>10} {'cells':>10} {'ratio':>6} "
        f"{'motor ms/tick':>14} {'ratio+motor':>12} {'emulated s / wall s':>20} {'peak MiB':>9}"
    )
    for n, (rows, cols), ticks in SIZES:
        best_f = best_c = None
        for _ in range(REPEATS):
            clock = trio.testing.MockClock(autojump_threshold=0)
            wf, _ = trio.run(floor, n, ticks, clock=clock)
            clock = trio.testing.MockClock(autojump_threshold=0)
            wc, wm = trio.run(cells, rows, cols, ticks, clock=clock)
            best_f = wf if best_f is None else min(best_f, wf)
            if best_c is None or wc < best_c[0]:
                best_c = (wc, wm)
        wc, wm = best_c
        f = n * ticks / best_f
        c = n * ticks / (wc - wm)
        full = n * ticks / wc
        print(
            f"{n:>7} {ticks:>6} {f:>10,.0f} {c:>10,.0f} {f / c:>6.2f} {wm / ticks * 1e3:>14.3f} "
            f"{f / full:>12.2f} {ticks * T / wc:>20.3f} {peak_mib():>9.0f}"
        )


if __name__ == "__main__":
    main()
