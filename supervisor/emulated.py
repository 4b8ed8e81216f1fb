"""Full emulation: plant + motors + every cell's firmware + the network + the supervisor.

Theory of operation
-------------------
:class:`EmulatedArray` owns the whole emulated hardware of one run: the
:class:`plant.Plant` (if there are objects), the :class:`plant.WheelBank` of all motors,
the :class:`firmware.hal.HalBank` registers, one :class:`firmware.task.CellRuntime` per cell
(the user's or the built-in firmware), the :class:`cellnet.Network` and the supervisor's
side (localisation tracker, camera, controller). Its :meth:`world` coroutine is the single
world task of the orchestrator; the cells run as one trio task each, all waiting on one
:class:`firmware.task.SharedTick`.

Time. Simulated time ``t = i * dt`` is kept by the world task as an integer step count;
the network is given ``clock = lambda: world.now`` so every frame is stamped with simulated
time, whatever trio's clock says. Trio time is ``t0 + t``: the world sleeps until the next
boundary where anything can touch the network (an RTI tick or a supervisor control
instant), so other tasks (the network's own task, test code awaiting conditions) see
consistent time.

Per-tick sequence of the world task, at each plant-step boundary ``t_i = i dt``:

1. ``now = t_i``; the network is advanced to ``t_i`` (arrivals strictly before ``t_i``).
2. RTI boundary (every ``rti_period``): sample the hardware — encoder counts from the
   wheel bank, presence bits from the objects' true poses (:func:`plant.presence`'s rule;
   read from ``Plant.under``, which the plant keeps by the same rule) — into
   the pending HAL inputs; ``latch()`` (inputs become visible to firmware, the duty written
   in the previous tick becomes the applied duty); ``tick.fire(t_i)``; then wait until
   *every* cell task has finished this tick (``SharedTick.join``: a counter barrier), so no
   cell can lag into the next step whatever order trio runs them in. With ``RunSpec.cell_executor = "direct"``
   there are no cell tasks: the world task runs every cell's ``CellRuntime.step`` itself,
   in cell order — one of the orders the tasks could have run in, so the same results
   (tests/test_run_determinism.py), without trio's per-task wake-up and scheduling cost
   (at 1,024 cells about half of the whole run; bench/run_bench.py ``*_direct`` rows).
3. Camera: expose / deliver frames (sans-io, :mod:`supervisor.camera`).
4. Supervisor control instant (every ``1/control.rate``): the
   :class:`firmware.builtin.LocalisationDriver` takes the reports that arrived before
   ``t_i`` (localisation results — acknowledged — and conflicts into the
   :class:`firmware.localisation.LocalisationTracker`; anything else is kept in
   ``reports``), (re)sends the seed "you are at (row, col) with heading h" to the gateway
   and polls for missing cells; once the array is known (every cell's result in, or
   ``LOCALISATION_TIMEOUT``), the controller runs on the latest camera frame and one
   ``Command`` per object is broadcast through the gateway — no faster than the gateway
   link can carry them (a new set only once the previous set has left the link; queued
   commands would only grow stale).
5. Record the trace sample / wheel snapshot if due; check the stop conditions.
6. Motors and plant: ``wheels.step(duty, plant.cell_forces, dt)`` with the applied duty,
   then ``plant.step(wheels.surface_velocity)``. On large arrays (``segment_min_cells``)
   only the wheels that can be under an object this RTI period are stepped every plant
   step; the others (constant duty, no load) get their exact zero-order-hold solution
   once, over the elapsed time, whenever the bank is looked at or the world yields to
   trio (:meth:`EmulatedArray.begin_period`, :meth:`EmulatedArray.sync_hardware`).
7. ``await trio.sleep_until(t0 + t_{i+1})`` if ``t_{i+1}`` is a tick or control boundary
   (under a virtual clock with nothing else runnable and no earlier deadline, the clock is
   jumped there and the world only yields: what autojump would do, ~50 us cheaper).

Cost (issue 6, bench/run_bench.py): per 1 ms plant step of the 18-cell demo (~60 us, i.e.
~17x real time) the hardware is ~30 us of Python/numpy (plant RK4 + support check ~14 us,
cell forces ~10 us, wheel ZOH ~6 us: each 10-20 small numpy calls or ~150 float operations),
the cells' firmware ~12 us (+ ~7 us of trio wake-ups with one task per cell), the network
~3 us, the world loop ~8 us. 100x would mean 10 us per emulated millisecond for all of it;
the bare trio floor for 18 cell tasks is already ~5 us. What would reach it (a compiled
per-period hardware kernel, cells run by the world task with vectorised firmware) and why a
JIT compiler does not pay for itself on the demo is in the issue-6 notes
(bench/run_bench.py's docstring lists the measured rows).

Determinism: inputs to the firmware are latched registers and messages that arrived strictly
before the tick; outputs are pending registers applied at the next latch; the network orders
arrivals by (time, link-direction id, frame counter); the supervisor runs inside the world
task. Nothing depends on the order trio runs ready tasks in.
"""

from __future__ import annotations

import gc
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import trio
import trio.testing

from supervisor.camera import Camera, IdealSensor
from supervisor.controller import Controller
from supervisor.runspec import RunSpec

__all__ = ["CELL_EXECUTORS", "EmulatedArray", "emulated_world"]

#: ``"tasks"``: one trio task per cell, all woken by one :class:`firmware.task.SharedTick`
#: (DESIGN.md, Time; trio's scheduler picks their order, the results do not depend on it);
#: ``"direct"``: the world task calls every cell's ``CellRuntime.step`` itself, in cell order.
CELL_EXECUTORS = ("tasks", "direct")

#: If the supervisor has not heard from every cell after this long, control starts anyway
#: with what it knows (a permanently crashed cell must not stall the whole run).
LOCALISATION_TIMEOUT = 5.0
#: cyclic-GC thresholds while the world runs (see emulated_world)
_GC_THRESHOLDS = (50000, 20, 20)


class EmulatedArray:
    """The emulated hardware and the supervisor of one run (see the module docstring)."""

    #: arrays with at least this many cells step the unloaded wheels once per RTI period
    #: (:meth:`begin_period`); smaller ones step the whole bank every plant step
    segment_min_cells = 256
    #: True: step the whole bank with ``WheelBank.step`` every plant step (the plain
    #: scheme the fast paths are tested against)
    reference_hardware = False
    #: margin (x spacing) around each object's bounding box for the loaded sub-bank
    segment_margin = 1.0

    def __init__(
        self,
        spec: RunSpec,
        *,
        firmware: Any = None,
        faults: Any = None,
        control: bool = True,
        supervise: bool = True,
        queue_frames: int = 8,
        rx_buffer: int = 256,
        cell_config: Any = None,
        cell_executor: str | None = None,
    ) -> None:
        import cellnet
        import plant
        from firmware.api import CellConfig
        from firmware.builtin import LocalisationDriver
        from firmware.hal import HalBank
        from firmware.localisation import LocalisationTracker
        from firmware.task import SharedTick, crash_schedule, make_runtimes
        from plant.motor import MotorParams, WheelBank

        self.spec = spec
        layout = spec.layout
        self.layout = layout
        n = layout.n_cells
        self.n_cells = n
        self.now = 0.0
        self.step_index = 0
        rotations = spec.rotations
        self.rotations = (
            np.zeros(n, dtype=np.int64) if rotations is None else np.asarray(rotations, np.int64)
        )
        self.topology = cellnet.Topology.from_layout(layout, self.rotations.tolist())
        if faults is None:
            faults = _fault_records(spec)
        self.faults = list(faults)
        self.network = cellnet.Network(
            self.topology,
            baud=spec.baud,
            faults=[f for f in self.faults if _kind(f) != "crash"],
            seed=spec.seed,
            gateway=tuple(spec.gateway),
            gateway_baud=spec.gateway_baud,
            queue_frames=queue_frames,
            rx_buffer=rx_buffer,
            clock=lambda: self.now,
        )
        self.supervisor = self.network.supervisor
        self.gateway_cell = self.network.gateway_cell
        self.motor = MotorParams()
        self.wheels = WheelBank(n, self.motor, rotations=self.rotations)
        self.hal = HalBank(n)
        rti = float(spec.rti_period or 0.01)
        self.rti_period = rti
        if cell_config is None:
            kwargs = {
                "cell": 0,
                "spacing": float(layout.spacing),
                "rti_period": rti,
                "counts_per_metre": float(self.motor.counts_per_metre),
            }
            if spec.v_max is not None:
                kwargs["v_max"] = float(spec.v_max)
            cell_config = CellConfig(**kwargs)
        fw = firmware if firmware is not None else (spec.firmware or "builtin")
        crashes = crash_schedule(
            [f for f in self.faults if _kind(f) == "crash"], np.asarray(layout.indices)
        )
        self.runtimes = make_runtimes(n, fw, self.hal, self.network.endpoints, cell_config, crashes)
        self.tick = SharedTick(rti)
        executor = cell_executor if cell_executor is not None else spec.cell_executor
        if executor not in CELL_EXECUTORS:
            raise ValueError(
                f"cell_executor must be one of {', '.join(CELL_EXECUTORS)}, got {executor!r}"
            )
        self.cell_executor = executor
        self.tracker = LocalisationTracker(range(n), gateway=self.gateway_cell)
        gw = self.gateway_cell
        self.driver = LocalisationDriver(
            self.supervisor,
            self.tracker,
            tuple(int(v) for v in layout.indices[gw]),
            int(self.rotations[gw]),
        )
        self.reports: list[Any] = []
        self.control_enabled = control
        self.supervise_enabled = supervise
        self.control_started_at: float | None = None
        # plant and supervisor (only with objects)
        self.objects = list(spec.objects)
        self.plant = None
        if self.objects:
            self.plant = plant.Plant(
                layout,
                self.objects,
                np.asarray(spec.poses, dtype=float),
                mu=spec.mu,
                friction=spec.friction,
                dt=spec.dt,
            )
        self.controller: Controller | None = None
        self.sensor = None
        if control and self.objects and spec.closed_loop:
            self.controller = Controller.from_spec(spec)
            self.sensor = (
                IdealSensor()
                if spec.sensing == "ideal"
                else Camera(
                    rate=spec.camera_rate,
                    latency=spec.camera_latency,
                    noise=spec.camera_noise,
                    seed=spec.seed,
                    names=[o.name for o in self.objects],
                )
            )
        self.commands_sent = 0
        self.commands_refused = 0
        self._cmd_seq = 0
        self._next_free = 0.0
        self._airtime = _command_airtime(spec.gateway_baud or spec.baud)
        self._duty = np.zeros((n, 2))
        self._ticked = trio.Event()
        self._fast_wheels = hasattr(self.wheels, "step_fast")
        # segmented wheel stepping for large arrays (begin_period / sync_hardware)
        self._sub = None
        self._seg_steps = 0
        self._present = np.zeros(n, dtype=bool)
        self._all_cells = np.arange(n)
        self._dt = float(spec.dt)
        self._V = None
        self._rho = [
            float(np.sqrt(((o.shape.vertices - o.cm) ** 2).sum(axis=1).max())) for o in self.objects
        ]

    # ------------------------------------------------------------------ queries
    @property
    def localised(self) -> bool:
        """Has the supervisor heard a localisation result from every cell?"""
        return self.tracker.complete

    def cells_correct(self) -> int:
        """Cells whose *own* localisation state matches their true (row, col) and rotation."""
        ok = 0
        for i, rt in enumerate(self.runtimes):
            loc = getattr(rt.firmware, "loc", None)
            if loc is None or not getattr(loc, "localised", False):
                continue
            coord = tuple(int(v) for v in loc.coord)
            ok += coord == tuple(int(v) for v in self.layout.indices[i]) and (
                int(loc.heading) % 4 == int(self.rotations[i]) % 4
            )
        return ok

    def firmware(self, cell: int):
        """The firmware object of ``cell`` (None while crashed)."""
        return self.runtimes[cell].firmware

    @property
    def counters(self) -> dict[str, int]:
        return dict(self.network.counters)

    def messages(self) -> list:
        """Messages the supervisor received that are not localisation traffic (presence
        reports as ``firmware.builtin.PresenceChange``, anything else as the message)."""
        return list(self.reports)

    def localisation_summary(self) -> dict[str, Any]:
        s = self.tracker.summary(
            true_coords=[tuple(int(v) for v in rc) for rc in self.layout.indices],
            true_headings=[int(k) for k in self.rotations],
        )
        out = {
            "cells_total": int(s.get("cells_total", self.n_cells)),
            "cells_correct": int(s.get("cells_correct", 0)),
            "converged_at_s": s.get("converged_at_s"),
        }
        for key, val in s.items():
            out.setdefault(key, val)
        out["cells_correct_onboard"] = self.cells_correct()
        out["control_started_at_s"] = self.control_started_at
        return out

    # ------------------------------------------------------------------ tasks
    async def _cell_task(self, rt) -> None:
        # started before the first tick fires: seen = 0 catches tick 1 too
        await self.tick.serve(rt.step, 0)

    def start(self, nursery: trio.Nursery, *, network_task: bool = True) -> None:
        """Start the cell tasks (and the network's task) in ``nursery``."""
        if self.cell_executor == "tasks":
            for rt in self.runtimes:
                nursery.start_soon(self._cell_task, rt)
        if network_task:
            nursery.start_soon(self.network.run)

    async def fire_tick(self, t: float) -> None:
        """RTI boundary at ``t``: sample, latch, fire, wait for every cell."""
        present = self.presence() if self.plant is not None else None
        self.network.advance(t)  # every arrival strictly before t, in the network's order
        self.sync_hardware()
        self.hal.write_inputs(self.wheels.encoder_counts, present)
        self.hal.latch()
        self._duty = self.hal.duty_fraction()
        self.begin_period()
        tick = self.tick
        if self.cell_executor == "direct":
            tick.fire(t)  # (for anyone else waiting on the tick)
            count = tick.count
            for rt in self.runtimes:  # in cell order; the same inputs as with tasks
                rt.step(t, count)
        else:
            tick.fire(t)
            await tick.join(self.n_cells)  # every cell task has run this tick
        ticked, self._ticked = self._ticked, trio.Event()
        ticked.set()

    async def next_tick(self) -> None:
        """Wait until the world has completed its next RTI tick (every cell has run it)."""
        await self._ticked.wait()

    def supervise(self, t: float) -> None:
        """The supervisor's control instant at ``t`` (reports, localisation, commands)."""
        # localisation (firmware.builtin.LocalisationDriver): the first call floods an empty
        # poll (it builds the convergecast tree), then the seed goes to the gateway with
        # backoff; every result is fed to the tracker and acknowledged; missing cells are
        # polled. Other reports (presence, user) come back to us.
        for info in self.driver.step(t):
            self.reports.append(info)
        tr = self.tracker
        if self.controller is None:
            return
        if self.control_started_at is None:
            if tr.complete or t >= LOCALISATION_TIMEOUT:
                self.control_started_at = t
            else:
                return
        frame = self.sensor.latest(t)
        if frame is None:
            return
        commands = self.controller.step(t, frame.poses)
        if t + 1e-12 < self._next_free:
            return  # the gateway link is still busy with the previous commands
        from cellnet.messages import Command

        for cmd in commands:
            msg = Command(
                seq=self._cmd_seq & 0xFFFFFFFF,
                object_id=cmd.object_id,
                pose=cmd.pose,
                velocity=cmd.velocity,
                rot_mode=cmd.rot_mode,
                rot_command=cmd.rot_command,
                t=frame.t,
            )
            self._cmd_seq += 1
            if self.supervisor.broadcast(msg):
                self.commands_sent += 1
            else:
                self.commands_refused += 1
        self._next_free = t + len(commands) * self._airtime

    # ------------------------------------------------------------------ hardware
    def _wheel_step(self, bank, duty, load, dt: float) -> None:
        if self._fast_wheels:
            bank.step_fast(duty, load, dt)
        else:
            bank.step(duty, load, dt)

    def presence(self) -> np.ndarray:
        """(n,) bool: the presence bits at the current state (:func:`plant.presence`: a
        cell's sensing point, its centre, is under an object's outline).

        The plant keeps, for every moving object, exactly that set (``Plant.under``: the
        cells under the outline by the same boundary rule as :func:`plant.supports`,
        re-checked at every step end), so it is read from there; an object that stopped
        is looked up with :func:`plant.presence` itself."""
        plant = self.plant
        out = self._present
        out[:] = False
        stopped = []
        for j, (st, under) in enumerate(zip(plant.status, plant.under, strict=True)):
            if st == "moving":
                out[under] = True
            else:
                stopped.append(j)
        if stopped:
            from plant.motor import presence

            poses = plant.state[stopped, :3]
            out |= presence(self.layout, [self.objects[j] for j in stopped], poses)
        return out.copy()

    def begin_period(self) -> None:
        """RTI boundary (after the latch; the wheel bank is in sync): choose how the wheels
        are stepped until the next boundary.

        Only the wheels of the cells that can carry an object during this period (those in
        the objects' bounding boxes grown by ``segment_margin`` x spacing; an object cannot
        move that far in one period) are loaded by the plant. They are stepped every plant
        step (:class:`_LoadedWheels`: the exact zero-order hold of ``WheelBank.step``); every
        other wheel runs on constant duty with no load, and its exact ZOH solution is
        applied once, over the elapsed time, at the next :meth:`sync_hardware`. The
        composition of ZOH steps is the ZOH over their sum, so this is the same motor
        trajectory to rounding, at O(supports) cost per plant step instead of O(n_cells).
        Arrays smaller than ``segment_min_cells`` step every wheel every plant step (the same
        validation-free ZOH, no geometry per period); runs without objects use
        ``WheelBank.step``.
        """
        self._sub = None
        self._seg_steps = 0
        plant = self.plant
        if plant is None or self.reference_hardware:
            return
        if self.n_cells < self.segment_min_cells:  # small array: every wheel, every step
            self._sub = _LoadedWheels(self.wheels, self._all_cells, self._duty, everything=True)
            self._V = self.wheels.surface_velocity
            return
        layout = self.layout
        sp = float(layout.spacing)
        margin = self.segment_margin * sp
        state = plant.state
        parts = []
        for j, obj in enumerate(self.objects):
            if plant.status[j] != "moving":
                continue
            x, y, th, vx, vy, w = state[j].tolist()
            # distance bound of any point of the object over one period (+ a safety factor)
            reach = 4.0 * (abs(vx) + abs(vy) + abs(w) * self._rho[j] + 1.0) * self.rti_period
            if reach > 0.5 * margin:
                return  # too fast to bound cheaply: step the whole bank this period
            v = obj.world_vertices((x, y, th))
            lo = v.min(axis=0) - margin
            hi = v.max(axis=0) + margin
            parts.append(layout.cells_in_box(lo[0], lo[1], hi[0], hi[1]))
        idx = np.unique(np.concatenate(parts)) if parts else np.zeros(0, np.int64)
        self._sub = _LoadedWheels(self.wheels, idx, self._duty)
        self._V = self.wheels.surface_velocity

    def sync_hardware(self) -> None:
        """Bring the whole wheel bank to the current step (see :meth:`begin_period`)."""
        if self._sub is None or self._seg_steps == 0:
            return
        bank = self.wheels
        if not self._sub.everything:
            self._wheel_step(bank, self._duty, None, self._seg_steps * self._dt)
        self._sub.write_back(bank)
        self._seg_steps = 0

    def step_hardware(self, dt: float) -> None:
        """Motors and plant over one step with the applied duty (see :meth:`begin_period`).

        The duty comes from the HAL (finite, in [-1, 1]) and the load from the plant, so
        the hot path skips argument validation (``WheelBank.step_fast`` where the bank has
        it, :class:`_LoadedWheels` for the loaded subset)."""
        plant = self.plant
        sub = self._sub
        if sub is not None:
            self._dt = dt
            V = self._V
            sub.step(plant.cell_forces, dt, V)
            plant.step(V)
            self._seg_steps += 1
        elif plant is not None:
            wheels = self.wheels
            self._wheel_step(wheels, self._duty, plant.cell_forces, dt)
            plant.step(wheels.surface_velocity)
        else:
            self._wheel_step(self.wheels, self._duty, None, dt)


class _LoadedWheels:
    """The wheels of a subset ``idx`` of a :class:`plant.WheelBank` over one RTI period,
    stepped under the plant's load (see :meth:`EmulatedArray.begin_period`).

    Each step is the exact zero-order hold of ``WheelBank.step`` (plant/motor.py, eq. 1
    there), written out with the same arithmetic in the same order, so it gives the same
    numbers; what it leaves out is that method's argument validation (the duty is the
    HAL's, already in [-1, 1]; the load is the plant's) and the whole-bank work.
    tests/test_run_hardware.py checks it against ``WheelBank.step``."""

    __slots__ = (
        "R",
        "_dt",
        "_e",
        "_g",
        "_sel",
        "a",
        "c",
        "damping",
        "everything",
        "idx",
        "travel",
        "v",
    )

    def __init__(self, bank, idx: np.ndarray, duty: np.ndarray, everything: bool = False) -> None:
        from plant.motor import rotation_matrices

        p = bank.params
        self.idx = idx
        self.everything = everything  # idx is every cell of the bank
        # every cell: a basic slice (a view, no gather/scatter copies per plant step)
        self._sel = slice(None) if everything else idx
        self.v = bank.velocity_local[idx].copy()
        self.travel = bank.travel[idx].copy()
        rot = bank.rotations
        if rot is None or not rot[idx].any():
            self.R = None
        else:
            self.R = rotation_matrices(rot[idx])
        self.c = p.force_per_duty * np.clip(np.asarray(duty, dtype=float)[idx], -1.0, 1.0)
        self.damping = p.damping
        self.a = p.pole
        self._dt = None

    def step(self, load_world: np.ndarray, dt: float, out_world: np.ndarray) -> None:
        """One plant step of length ``dt`` under ``load_world`` (n_cells, 2) (world axes);
        writes the new surface velocities (world axes) into ``out_world[idx]``."""
        if dt != self._dt:
            a = self.a
            self._e = math.exp(-a * dt)
            self._g = (1.0 - self._e) / a
            self._dt = dt
        f = load_world[self._sel]
        R = self.R
        if R is not None:
            f = np.einsum("nji,nj->ni", R, f)
        v_inf = (self.c - f) / self.damping
        dv = self.v - v_inf
        self.travel += v_inf * dt + dv * self._g
        self.v = v_inf + dv * self._e
        out_world[self._sel] = self.v if R is None else np.einsum("nij,nj->ni", R, self.v)

    def write_back(self, bank) -> None:
        bank.velocity_local[self.idx] = self.v
        bank.travel[self.idx] = self.travel


def _kind(f) -> str:
    return f.get("kind") if isinstance(f, dict) else getattr(f, "kind", "")


def _fault_records(spec: RunSpec) -> list:
    sc = spec.scenario
    if sc is not None and hasattr(sc, "faults_records"):
        return list(sc.faults_records())
    from cellnet.faults import Fault

    out = []
    for f in spec.faults:
        if isinstance(f, Fault):
            out.append(f)
        elif isinstance(f, dict):
            out.append(Fault.from_dict(f))
        elif hasattr(f, "record_dict"):
            out.append(Fault.from_dict(f.record_dict()))
        else:
            out.append(f)
    return out


def _command_airtime(baud: float) -> float:
    """Seconds one flooded Command occupies a link at ``baud`` (8N1: 10 bits per byte)."""
    from cellnet import Command, Flood, encode, frame
    from cellnet.messages import SUPERVISOR

    msg = Command(
        seq=0xFFFFFF,
        object_id=0,
        pose=(1.0, 1.0, 1.0),
        velocity=(0.1, 0.1),
        rot_mode=2,
        rot_command=0.1,
        t=1.0,
    )
    wire = frame(encode(Flood(SUPERVISOR, 0xFFFFFF, 0, msg)))
    return 10.0 * len(wire) / float(baud)


# --------------------------------------------------------------------------- the world


async def _sleep_until(deadline: float, mock) -> None:
    """``trio.sleep_until(deadline)``; under a virtual clock (``mock``: a stopped
    ``MockClock``), when no other task is runnable and no other deadline comes before
    ``deadline``, the clock is jumped there and we only yield (``checkpoint``) — exactly
    what autojumping would do next, without its detour through the run loop's idle
    detection (~50 us per wake-up; the world yields at every RTI tick). Otherwise (a test
    task woken by a tick, a timer due first) the ordinary sleep, so every other task still
    sees the world stopped at this boundary."""
    if mock is not None and mock.rate == 0:
        delta = deadline - mock.current_time()
        stats = trio.lowlevel.current_statistics()
        if delta > 0 and stats.tasks_runnable == 0 and stats.seconds_to_next_deadline >= delta:
            mock.jump(delta)
            await trio.lowlevel.checkpoint()
            return
    await trio.sleep_until(deadline)


async def emulated_world(
    rs,
    stop,
    progress,
    realtime: bool,
    hook: Callable[[float], None] | None,
    nursery: trio.Nursery,
    array: EmulatedArray | None = None,
) -> None:
    """The world task of the full emulation (see the module docstring for the sequence)."""
    from supervisor.orchestrator import Periodic, _TargetWatch, stop_reason

    spec: RunSpec = rs.spec
    arr = array if array is not None else EmulatedArray(spec)
    rs.array = arr
    rs.plant = arr.plant
    rs.controller = arr.controller
    dt = spec.dt
    t0 = trio.current_time()
    arr.start(nursery, network_task=(not realtime and t0 == 0.0))
    tick_steps = arr.rti_period / dt
    if abs(tick_steps - round(tick_steps)) > 1e-6:
        raise ValueError(f"cell.rti_period {arr.rti_period} must be a multiple of plant.dt {dt}")
    tick_steps = round(tick_steps)
    trace = Periodic(spec.trace_rate, dt)
    wheels = Periodic(min(spec.trace_rate, 10.0), dt)
    control = Periodic(spec.control_rate, dt)
    n_steps = max(1, round(spec.duration / dt))
    watch = _TargetWatch(spec, arr.controller) if spec.closed_loop else None
    if watch is not None and not watch.enabled:
        watch = None
    plant = arr.plant
    k = len(arr.objects)
    empty = np.zeros((0, 6))
    sensor = arr.sensor
    # a camera only needs the poses at its frame times (it delivers in latest())
    frame_time = getattr(sensor, "next_frame_time", None)
    supervise = arr.supervise_enabled
    clock = trio.lowlevel.current_clock()
    mock = clock if isinstance(clock, trio.testing.MockClock) and not realtime else None
    step_hardware = arr.step_hardware
    last = None
    i = 0
    next_tick = 0
    next_control = control.next_step
    # The array (tens of GC-tracked objects per cell) is built: keep it out of the cyclic
    # collector's reach, or every full collection triggered by trio's per-wake-up
    # allocations traverses all of it (firmware NOTES; ~20 % of the tick loop at 10k cells).
    # A full collection first (10-20 ms) also resets the collector's long-lived count, without
    # which full collections come far more often (measured at 1,024 cells: 0.59x -> 0.67x
    # real time with it); on small arrays it is a few % of a whole run, so skipped there.
    if arr.n_cells >= 100:
        gc.collect()
    gc.freeze()
    # Everything the run creates from now on (messages in flight, relay entries, encoding
    # caches, heap frames) is young; with the default thresholds (700, 10, 10) trio's
    # per-wake-up allocations trigger a full collection, which traverses all of it, every
    # ~0.4 emulated s at 1,024 cells (15 in a 6 s run, ~18 % of the wall time). With
    # (50000, 20, 20): 2 full collections, 0.84x -> 1.03x real time (bench/run_bench.py
    # grid32x32; demo and 100 cells +3-5 %). Restored when the world task ends.
    thresholds = gc.get_threshold()
    gc.set_threshold(*(max(a, b) for a, b in zip(thresholds, _GC_THRESHOLDS, strict=True)))
    try:
        while True:
            t = i * dt
            arr.now = t
            arr.step_index = i
            rs.t = t
            # the true state at this boundary: float tuples; an array only where one is needed
            rows = plant.state_rows if plant is not None else []
            last = (t, rows)
            if i == next_tick:
                await arr.fire_tick(t)
                next_tick += tick_steps
            if sensor is not None and (frame_time is None or t + 1e-12 >= frame_time()):
                sensor.observe(t, np.array(rows) if k else empty)
            if i >= next_control:
                control.due(i)
                next_control = control.next_step
                if supervise:
                    arr.supervise(t)
            if k and i >= trace.next_step:
                trace.due(i)
                rs.recorder.sample(t, np.array(rows), plant.n_supports)
            if i >= wheels.next_step:
                wheels.due(i)
                arr.sync_hardware()
                rs.recorder.wheel(t, arr.wheels.surface_velocity)
            live = plant if plant is not None and not plant.moving else None
            reason = stop_reason(live, watch, t, rows, i, n_steps, stop)
            if reason is not None:
                arr.sync_hardware()
                if k:
                    rs.recorder.sample(t, np.array(rows), plant.n_supports)
                rs.recorder.wheel(t, arr.wheels.surface_velocity)
                rs.stop_reason = reason
                break
            step_hardware(dt)
            i += 1
            if hook is not None:
                hook(i * dt)
            if i == next_tick or i >= next_control:
                progress.update(i * dt)
                arr.sync_hardware()  # other tasks may look at the hardware while we sleep
                await _sleep_until(t0 + i * dt, mock)
    except KeyboardInterrupt:
        if last is not None and k:
            # the state at the last step boundary (support counts as the plant has them now)
            rs.recorder.sample(last[0], np.array(last[1]), plant.n_supports)
        rs.stop_reason = "interrupted"
        raise
    finally:
        gc.unfreeze()
        gc.set_threshold(*thresholds)
        arr.sync_hardware()
        rs.network = {key: int(v) for key, v in arr.network.counters.items()}
        rs.localisation = arr.localisation_summary()
        rs.extra.update(
            {
                "commands_sent": arr.commands_sent,
                "commands_refused": arr.commands_refused,
                "rti_period": arr.rti_period,
                "reports_received": len(arr.reports),
            }
        )
