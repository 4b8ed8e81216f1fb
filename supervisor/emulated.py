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
   wheel bank, presence bits from the objects' true poses (:func:`plant.presence`) — into
   the pending HAL inputs; ``latch()`` (inputs become visible to firmware, the duty written
   in the previous tick becomes the applied duty); ``tick.fire(t_i)``; then wait until
   *every* cell task has finished this tick (a counter barrier), so no cell can lag into the
   next step whatever order trio runs them in.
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
   then ``plant.step(wheels.surface_velocity)``.
7. ``await trio.sleep_until(t0 + t_{i+1})`` if ``t_{i+1}`` is a tick or control boundary.

Determinism: inputs to the firmware are latched registers and messages that arrived strictly
before the tick; outputs are pending registers applied at the next latch; the network orders
arrivals by (time, link-direction id, frame counter); the supervisor runs inside the world
task. Nothing depends on the order trio runs ready tasks in.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import trio

from supervisor.camera import Camera, IdealSensor
from supervisor.controller import Controller
from supervisor.runspec import RunSpec

__all__ = ["EmulatedArray", "emulated_world"]

#: If the supervisor has not heard from every cell after this long, control starts anyway
#: with what it knows (a permanently crashed cell must not stall the whole run).
LOCALISATION_TIMEOUT = 5.0


class _Barrier:
    """Counts the cells that finished the current tick."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.done = 0
        self.event = trio.Event()

    def reset(self) -> None:
        self.done = 0
        self.event = trio.Event()

    def arrive(self) -> None:
        self.done += 1
        if self.done >= self.n:
            self.event.set()


class EmulatedArray:
    """The emulated hardware and the supervisor of one run (see the module docstring)."""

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
        self._barrier = _Barrier(n)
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
        """Messages the supervisor received that are not localisation traffic (raw)."""
        out = []
        for info in self.reports:
            msg = info.get("message") if isinstance(info, dict) else info
            out.append(msg if msg is not None else info)
        return out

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
        tick = self.tick
        seen = 0  # started before the first tick fires: catch tick 1 too
        barrier = self._barrier
        while True:
            seen = await tick.wait(seen)
            rt.step(tick.now, seen)
            barrier.arrive()

    def start(self, nursery: trio.Nursery, *, network_task: bool = True) -> None:
        """Start the cell tasks (and the network's task) in ``nursery``."""
        for rt in self.runtimes:
            nursery.start_soon(self._cell_task, rt)
        if network_task:
            nursery.start_soon(self.network.run)

    async def fire_tick(self, t: float) -> None:
        """RTI boundary at ``t``: sample, latch, fire, wait for every cell."""
        from plant.motor import presence

        if self.plant is not None:
            present = presence(self.layout, self.objects, self.plant.state[:, :3])
        else:
            present = None
        self.network.advance(t)  # every arrival strictly before t, in the network's order
        self.hal.write_inputs(self.wheels.encoder_counts, present)
        self.hal.latch()
        self._duty = self.hal.duty_fraction()
        self._barrier.reset()
        self.tick.fire(t)
        if self.n_cells:
            await self._barrier.event.wait()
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

    def step_hardware(self, dt: float) -> None:
        """Motors and plant over one step with the applied duty."""
        if self.plant is not None:
            self.wheels.step(self._duty, self.plant.cell_forces, dt)
            self.plant.step(self.wheels.surface_velocity)
        else:
            self.wheels.step(self._duty, None, dt)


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
    from supervisor.orchestrator import Periodic, _status_stop, _TargetWatch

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
    plant = arr.plant
    k = len(arr.objects)
    empty = np.zeros((0, 6))
    last = None
    i = 0
    next_control = control.next_step
    try:
        while True:
            t = i * dt
            arr.now = t
            arr.step_index = i
            rs.t = t
            state = plant.state if plant is not None else empty
            nsup = plant.n_supports if plant is not None else np.zeros(0, np.int64)
            last = (t, state, nsup)
            if i % tick_steps == 0:
                await arr.fire_tick(t)
            if arr.sensor is not None:
                arr.sensor.observe(t, state)
            if control.due(i) and arr.supervise_enabled:
                arr.supervise(t)
                next_control = control.next_step
            if k and trace.due(i):
                rs.recorder.sample(t, state, nsup)
            if wheels.due(i):
                rs.recorder.wheel(t, arr.wheels.surface_velocity)
            reason = _status_stop(plant) if plant is not None else None
            if reason is None and watch is not None and watch.update(t, state):
                reason = "at_target"
            if reason is None and i >= n_steps:
                reason = "duration"
            if reason is None and stop:
                reason = stop.reason
            if reason is not None:
                if k:
                    rs.recorder.sample(t, state, nsup)
                rs.recorder.wheel(t, arr.wheels.surface_velocity)
                rs.stop_reason = reason
                break
            arr.step_hardware(dt)
            i += 1
            if hook is not None:
                hook(i * dt)
            if i % tick_steps == 0 or i >= next_control:
                progress.update(i * dt)
                await trio.sleep_until(t0 + i * dt)
    except KeyboardInterrupt:
        if last is not None and k:
            rs.recorder.sample(*last)
        rs.stop_reason = "interrupted"
        raise
    finally:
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
