"""Benchmark: cell ticks per second of the emulated firmware against the shared-tick floor.

For 18, 1,000 and 10,000 cells, in one run, in virtual time (MockClock, autojump):

* **floor** — a bare trio loop: N tasks wait on one :class:`firmware.task.SharedTick`, the
  ticker fires it, the tasks do nothing. That is the cost of the design itself.
* **cells** — N :class:`firmware.task.CellRuntime` tasks running the built-in firmware on the
  real ``cellnet`` endpoints (idle network: localised cells, one kinematic-field command
  already received), with the orchestrator's per-tick work: encoder sampling, HAL latch,
  tick, and the vectorised motor step (10 plant steps of 1 ms per 10 ms RTI tick).

Prints cell ticks per second for both, their ratio, and emulated seconds per wall second.
Run: ``.venv/bin/python bench/cells_bench.py``.
"""

from __future__ import annotations

import math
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


async def floor(n: int, ticks: int) -> float:
    tick = SharedTick(T)

    async def idle(seen):
        while True:
            seen = await tick.wait(seen)

    async with trio.open_nursery() as nursery:
        for _ in range(n):
            nursery.start_soon(idle, 0)
        await trio.sleep(0)
        t0 = time.perf_counter()
        await tick.run(ticks=ticks)
        await trio.sleep(T / 2)
        wall = time.perf_counter() - t0
        nursery.cancel_scope.cancel()
    return wall


async def cells(rows: int, cols: int, ticks: int) -> float:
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
        loc.seed(indices[i], rotations[i], 1, 0.0)
        for p in loc.ports:
            dr, dc = STEP[port_direction(p, rotations[i])]
            loc.receive_ack(p, (indices[i][0] + dr, indices[i][1] + dc), 1, 0.0)
        fw.relay.pending.clear()
        fw._loc_next = loc.next_deadline()
        fw._relay_next = math.inf
        fw.on_message(rt.ctx, 0, cmd)
    net.advance(math.inf)
    for ep in net.endpoints:
        ep.poll(math.inf)
    tick = SharedTick(T, t0=T)
    async with trio.open_nursery() as nursery:
        nursery.start_soon(net.run)
        start_cells(nursery, runtimes, tick)
        await trio.sleep(0)
        t0 = time.perf_counter()
        for k in range(1, ticks + 1):
            await trio.sleep_until(k * T)
            hal.write_inputs(wheels.encoder_counts, None)
            hal.latch()
            tick.fire(k * T)
            await trio.sleep(T / 2)
            duty = hal.duty_fraction()
            for _ in range(10):
                wheels.step(duty, None, T / 10)
        wall = time.perf_counter() - t0
        nursery.cancel_scope.cancel()
    assert all(rt.firmware.reference_world != (0.0, 0.0) for rt in runtimes[:5])
    return wall


def main() -> None:
    print(f"RTI period {T * 1e3:.0f} ms; virtual time (MockClock autojump_threshold=0)")
    print(
        f"{'cells':>7} {'ticks':>6} {'floor cell-ticks/s':>19} {'cells cell-ticks/s':>19} "
        f"{'ratio':>6} {'emulated s / wall s':>20}"
    )
    for n, (rows, cols), ticks in SIZES:
        clock = trio.testing.MockClock(autojump_threshold=0)
        w_floor = trio.run(floor, n, ticks, clock=clock)
        clock = trio.testing.MockClock(autojump_threshold=0)
        w_cells = trio.run(cells, rows, cols, ticks, clock=clock)
        f = n * ticks / w_floor
        c = n * ticks / w_cells
        print(
            f"{n:>7} {ticks:>6} {f:>19,.0f} {c:>19,.0f} {f / c:>6.1f} {ticks * T / w_cells:>20.3f}"
        )


if __name__ == "__main__":
    main()
