"""The orchestrator: one emulation run, from a scenario to a :class:`RunResult`.

Theory of operation
-------------------
One emulation is one ``trio.run`` (DESIGN.md, Time). By default the clock is virtual —
``trio.testing.MockClock(autojump_threshold=0)`` — so the run goes as fast as the CPU allows;
``realtime=True`` uses trio's wall clock and paces simulated time against it.

**The world task.** Everything physical happens in one task that advances the plant in
fixed ``dt`` steps; all sampling happens at step boundaries, in a fixed order, so the
result never depends on the order trio runs ready tasks. At the boundary of step ``i``
(time ``t = i dt``) the world task:

1. records a trace sample if one is due (``run.trace_rate``), and a wheel snapshot;
2. checks the stop conditions on the *true* state: an object left the array or tipped off
   (``Plant.status``), every object within ``control.tolerance`` of its final target and at
   rest for ``hold`` seconds, the duration, a Ctrl-C;
3. lets the camera expose/deliver frames (:mod:`supervisor.camera`);
4. runs the supervisor's control step when due (every step with ideal sensing, else at
   ``control.rate``) — :class:`supervisor.controller.Controller`;
5. (emulated actuators) feeds the hardware registers, fires the shared RTI tick and waits for
   every cell;
6. steps the wheels and the plant by ``dt``;
7. every ``chunk`` of simulated time, ``await trio.sleep_until(t0 + t)`` — the only place
   simulated time meets trio time (the network task and the cells run there).

**Ideal actuators** (``plant.actuators = "ideal"``): no firmware and no network; the wheels
are exactly at the field's speeds. Open-loop fields are computed once (they are constant in
the array frame) and the plant is advanced with them in blocks of up to 30 simulated seconds
(``Plant.advance``, vectorised between possible support changes; trace samples come out of
the block), with the stop conditions checked between blocks; closed-loop fields come from
the controller (eq. 53 + 59/65) with ideal or camera sensing, evaluated vectorised over all
cells (:meth:`Controller.wheel_velocities`) at every step (ideal sensing: "the supervisor
sees the true pose at every plant step and updates its command there") or at the control
rate (camera; the command is held in between). No per-cell tasks exist on this path, and
only the at-target stop of a *closed-loop* run uses the targets (in open loop
``control.target`` is the field's centre, not a goal).

**Emulated actuators**: :mod:`supervisor.emulated` (its docstring lists the per-tick
sequence: RTI latch and shared tick with a barrier, camera, supervisor control instant with
localisation first, motors and plant).

**Stopping and Ctrl-C.** SIGINT is caught with ``trio.open_signal_receiver`` (when running in
the main thread) and turned into a clean stop at the next step boundary; a
``KeyboardInterrupt`` raised anywhere inside the run (trio's own delivery, or a test hook)
is caught around ``trio.run``. Either way the recorder — which lives outside the trio run
and appends whole samples only — still holds a complete trace up to that moment, and the
result says ``stop_reason = "interrupted"``.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import trio
import trio.testing

from cellnet import COUNTER_NAMES
from supervisor.camera import Camera, IdealSensor
from supervisor.controller import Controller, nearest_assignment, wrap_angle
from supervisor.progress import Progress
from supervisor.result import RunResult
from supervisor.runspec import RunSpec

__all__ = ["Periodic", "Recorder", "StopFlag", "preflight", "run", "run_emulation"]

STOP_REASONS = ("duration", "at_target", "left_array", "tipped_off", "interrupted")


class Periodic:
    """Fires at the plant-step boundaries nearest after ``j / rate`` (j = 0, 1, ...)."""

    def __init__(self, rate: float, dt: float) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate must be a positive rate in Hz, got {rate!r}")
        self.steps = 1.0 / (rate * dt)  # plant steps per period (may be fractional)
        self.j = 0
        self.next_step = 0

    def due(self, i: int) -> bool:
        if i < self.next_step:
            return False
        while self.next_step <= i:
            self.j += 1
            self.next_step = math.ceil(self.j * self.steps - 1e-9)
        return True


class Recorder:
    """Trace samples and wheel snapshots; appends whole samples only (Ctrl-C safe).

    Samples are kept as segments ``(t (m,), states (m, k, 6), n_supports (m, k))``: one
    sample per :meth:`sample`, a whole block of samples per :meth:`block` (the open-loop
    fast path records 100 Hz samples out of each ``Plant.advance`` call without a Python
    object per sample). A segment is built completely before one ``list.append``, so an
    interrupt never leaves half a sample behind.
    """

    def __init__(self, k: int) -> None:
        self.k = k
        self._segs: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._last_t = -math.inf
        self.wheels: list[tuple[float, np.ndarray]] = []

    def sample(self, t: float, state: np.ndarray, n_supports) -> None:
        if t <= self._last_t:
            return
        self._segs.append(
            (
                np.array([t], dtype=float),
                np.array(state, dtype=float).reshape(1, self.k, 6),
                np.array(n_supports, dtype=np.int64).reshape(1, self.k),
            )
        )
        self._last_t = float(t)

    def block(self, t: np.ndarray, states: np.ndarray, n_supports: np.ndarray) -> None:
        """Append samples at increasing times ``t`` (m,) (those not after the last are
        dropped), ``states`` (m, k, 6), ``n_supports`` (m, k); the arrays are copied."""
        t = np.asarray(t, dtype=float)
        keep = t > self._last_t
        if not keep.any():
            return
        seg = (
            t[keep],
            np.array(states[keep], dtype=float),
            np.array(n_supports[keep], dtype=np.int64),
        )
        self._segs.append(seg)
        self._last_t = float(seg[0][-1])

    def truncate(self, t_max: float) -> None:
        """Drop every sample after ``t_max``."""
        segs = []
        for seg in self._segs:
            keep = seg[0] <= t_max
            if keep.all():
                segs.append(seg)
            elif keep.any():
                segs.append((seg[0][keep], seg[1][keep], seg[2][keep]))
        self._segs = segs
        self._last_t = float(segs[-1][0][-1]) if segs else -math.inf

    @property
    def samples(self) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """The samples as a list of ``(t, state (k, 6), n_supports (k,))`` (a copy)."""
        return [(float(t[j]), st[j], ns[j]) for t, st, ns in self._segs for j in range(len(t))]

    def wheel(self, t: float, v: np.ndarray) -> None:
        if self.wheels and self.wheels[-1][0] >= t:
            return
        self.wheels.append((float(t), np.array(v, dtype=float)))

    def arrays(self, n_cells: int):
        segs = self._segs
        if segs:
            t = np.concatenate([s[0] for s in segs])
            states = np.concatenate([s[1] for s in segs])
            nsup = np.concatenate([s[2] for s in segs])
        else:
            t = np.zeros(0)
            states = np.zeros((0, self.k, 6))
            nsup = np.zeros((0, self.k), np.int64)
        wt = np.array([w[0] for w in self.wheels], dtype=float)
        wv = np.stack([w[1] for w in self.wheels]) if self.wheels else np.zeros((0, n_cells, 2))
        return t, states, nsup, wt, wv


class StopFlag:
    """Set from outside the world task (SIGINT, a test, the pytest plugin) to stop cleanly."""

    def __init__(self) -> None:
        self.reason: str | None = None

    def set(self, reason: str = "interrupted") -> None:
        if self.reason is None:
            self.reason = reason

    def __bool__(self) -> bool:
        return self.reason is not None


class _RunState:
    """Everything the world task produces, kept outside trio so Ctrl-C cannot lose it."""

    def __init__(self, spec: RunSpec) -> None:
        self.spec = spec
        self.recorder = Recorder(len(spec.objects))
        self.stop_reason: str | None = None
        self.t = 0.0
        self.plant: Any = None
        self.wheel_v: np.ndarray | None = None
        self.network: dict[str, int] = {}
        self.localisation: dict[str, Any] = {}
        self.extra: dict[str, Any] = {}
        self.controller: Controller | None = None
        self.wall_start = time.perf_counter()
        self.wall_end: float | None = None


# --------------------------------------------------------------------------- fields


def open_loop_field(spec: RunSpec) -> np.ndarray:
    """The constant wheel velocities (n, 2) of an open-loop scenario (§3, firmware.fields)."""
    from firmware import fields

    cells = np.asarray(spec.layout.positions, dtype=float)
    p = spec.open_params
    centre = tuple(p.get("centre", (0.0, 0.0)))
    if spec.field == "elliptic":
        kx, ky = p.get("k", (-20.0, -40.0))
        # The field is designed for one object's weight (eq. 35); with several objects the
        # first one's (the scenario's description says which object the field is for).
        weight = spec.objects[0].weight
        return fields.elliptic(cells, kx, ky, spec.mu, weight, equilibrium=centre)
    if spec.field == "squeeze":
        return fields.squeeze(cells, p.get("speed", 0.1), axis_y=centre[1])
    if spec.field == "uniform":
        return fields.uniform_open(cells, p["velocity"])
    if spec.field == "radial":
        return fields.radial(cells, p.get("speed", 0.1), centre=centre)
    raise ValueError(f"field {spec.field!r} is not an open-loop field")


def make_sensor(spec: RunSpec):
    if spec.sensing == "ideal":
        return IdealSensor()
    return Camera(
        rate=spec.camera_rate,
        latency=spec.camera_latency,
        noise=spec.camera_noise,
        seed=spec.seed,
        names=[o.name for o in spec.objects],
    )


def make_plant(spec: RunSpec):
    import plant

    return plant.Plant(
        spec.layout,
        list(spec.objects),
        np.asarray(spec.poses, dtype=float),
        mu=spec.mu,
        friction=spec.friction,
        dt=spec.dt,
    )


# --------------------------------------------------------------------------- stop logic


class _TargetWatch:
    """Every object within tolerance of its final target, at rest, for ``hold`` seconds."""

    def __init__(self, spec: RunSpec, controller: Controller | None) -> None:
        self.controller = controller
        self.goals = [g[-1] if g else None for g in spec.waypoints]
        self.enabled = bool(self.goals) and all(g is not None for g in self.goals)
        self.tol = spec.tolerance
        self.rest = spec.rest_speed
        self.hold = spec.hold
        self.since: float | None = None

    def at_target(self, state: np.ndarray) -> bool:
        if self.controller is not None and not all(
            oc.on_last_waypoint for oc in self.controller.objects
        ):
            return False
        rows = state.tolist() if isinstance(state, np.ndarray) else state  # floats: cheap
        for goal, s in zip(self.goals, rows, strict=True):
            if math.hypot(s[0] - goal[0], s[1] - goal[1]) > self.tol[0]:
                return False
            if abs(wrap_angle(goal[2] - s[2])) > self.tol[1]:
                return False
            if math.hypot(s[3], s[4]) > self.rest:
                return False
        return True

    def update(self, t: float, state) -> bool:
        """``state``: (k, 6) array or a list of per-object rows."""
        if not self.enabled:
            return False
        if self.at_target(state):
            if self.since is None:
                self.since = t
            return t - self.since >= self.hold - 1e-9
        self.since = None
        return False


def _status_stop(plant) -> str | None:
    for st in getattr(plant, "status", ()):
        if st in ("left_array", "tipped_off"):
            return st
    return None


def stop_reason(plant, watch, t: float, state, i: int, n_steps: int, stop) -> str | None:
    """Why the run stops after step ``i`` (DESIGN.md order of precedence), or None.

    An object leaving the array or tipping off first, then every object at its target
    (``watch`` is None in open loop), then the duration, then an outside stop (Ctrl-C)."""
    reason = _status_stop(plant) if plant is not None else None
    if reason is None and watch is not None and watch.update(t, state):
        reason = "at_target"
    if reason is None and i >= n_steps:
        reason = "duration"
    if reason is None and stop:
        reason = stop.reason
    return reason


# --------------------------------------------------------------------------- ideal path


async def _ideal_world(
    rs: _RunState,
    stop: StopFlag,
    progress: Progress,
    realtime: bool,
    hook: Callable[[float], None] | None,
    chunk: float = 0.01,
) -> None:
    """The world task of the ideal-actuator path (no firmware, no network)."""
    spec = rs.spec
    plant = make_plant(spec)
    rs.plant = plant
    n = spec.layout.n_cells
    k = len(spec.objects)
    cells = np.asarray(spec.layout.positions, dtype=float)
    dt = spec.dt
    t0 = trio.current_time()
    trace = Periodic(spec.trace_rate, dt)
    wheels = Periodic(min(spec.trace_rate, 10.0), dt)
    sync = Periodic(1.0 / chunk, dt)
    n_steps = max(1, round(spec.duration / dt))

    controller = sensor = control_tick = None
    if spec.closed_loop:
        controller = Controller.from_spec(spec)
        rs.controller = controller
        sensor = make_sensor(spec)
        if spec.sensing != "ideal":
            control_tick = Periodic(spec.control_rate, dt)
        V = np.zeros((n, 2))
    else:
        V = open_loop_field(spec)
    rs.wheel_v = V
    spt = 1.0 / (spec.trace_rate * dt)  # plant steps per trace sample
    if controller is None and hasattr(plant, "advance") and abs(spt - round(spt)) < 1e-9:
        await _open_loop_blocks(
            rs, plant, V, round(spt), n_steps, stop, progress, realtime, hook, t0
        )
        return
    watch = _TargetWatch(spec, controller)
    segments = (
        control_tick is not None
        and hasattr(plant, "advance")
        and hasattr(sensor, "next_frame_time")
    )
    last = None  # (t, state, n_supports) at the last step boundary, for an interrupt

    i = 0
    try:
        while True:
            t = i * dt
            state = plant.state
            nsup = plant.n_supports
            last = (t, np.array(state), np.array(nsup))
            # closed loop: the supervisor's view of this boundary, and its command
            if controller is not None:
                sensor.observe(t, state)
                if control_tick is None or control_tick.due(i):
                    frame = sensor.latest(t)
                    if frame is not None:
                        commands = controller.step(t, frame.poses)
                        if k == 1:
                            assign = np.zeros(n, dtype=np.int64)
                        else:
                            sup = [plant.supports[j] for j in range(k)]
                            assign = nearest_assignment(cells, frame.poses[:, :2], sup)
                        V = Controller.wheel_velocities(cells, commands, assign)
                        rs.wheel_v = V
            if trace.due(i):
                rs.recorder.sample(t, state, nsup)
            if wheels.due(i):
                rs.recorder.wheel(t, V)
            # stop conditions, on the true state
            reason = stop_reason(
                plant, watch if controller is not None else None, t, state, i, n_steps, stop
            )
            if reason is not None:
                rs.recorder.sample(t, state, nsup)
                rs.recorder.wheel(t, V)
                rs.stop_reason = reason
                rs.t = t
                return
            # Until the next event (control instant, camera exposure, trace sample, wheel
            # snapshot, sync point, end) the wheel speeds are constant: with camera sensing
            # the plant can take all those steps at once (Plant.advance).
            m = 1
            if segments:
                nxt = min(
                    control_tick.next_step,
                    trace.next_step,
                    wheels.next_step,
                    sync.next_step,
                    n_steps,
                    math.ceil(sensor.next_frame_time() / dt - 1e-9),
                )
                m = max(1, nxt - i)
            if m > 1:
                plant.advance(V, m)
            else:
                plant.step(V)
            i += m
            rs.t = i * dt
            if hook is not None:
                hook(rs.t)
            if sync.due(i):
                progress.update(rs.t)
                await trio.sleep_until(t0 + rs.t)
    except KeyboardInterrupt:
        if last is not None:
            rs.recorder.sample(*last)
            rs.recorder.wheel(last[0], rs.wheel_v)
        rs.stop_reason = "interrupted"
        rs.t = last[0] if last is not None else 0.0
        raise


async def _open_loop_blocks(rs, plant, V, spt, n_steps, stop, progress, realtime, hook, t0):
    """Open loop, ideal wheels: V is constant, so the plant advances in blocks of many steps
    (``Plant.advance``: vectorised between possible support changes), recording every
    ``spt``-th state. Stop conditions are checked between blocks; an object that stopped
    inside a block ends the run at the step after its stop time (its state is frozen there).
    """
    dt = rs.spec.dt
    block = spt * max(1, round((0.01 if realtime else 30.0) / (spt * dt)))
    i = 0
    last = (0.0, plant.state, plant.n_supports)
    rs.recorder.sample(*last)
    rs.recorder.wheel(0.0, V)
    try:
        while True:
            reason = _status_stop(plant)
            if reason is not None:
                t_stop = min(s for s in plant.stop_time if s is not None)
                i_stop = min(i, math.ceil(t_stop / dt - 1e-9))
                rs.recorder.truncate(i_stop * dt)
                rs.recorder.sample(i_stop * dt, plant.state, plant.n_supports)
                rs.t = i_stop * dt
                rs.stop_reason = reason
                return
            if i >= n_steps:
                reason = "duration"
            elif stop:
                reason = stop.reason
            if reason is not None:
                rs.recorder.sample(i * dt, plant.state, plant.n_supports)
                rs.recorder.wheel(i * dt, V)
                rs.stop_reason = reason
                rs.t = i * dt
                return
            m = min(block, n_steps - i)
            states, nsup = plant.advance(V, m, record_every=spt)
            if len(states):
                ts = (i + spt * np.arange(1, len(states) + 1)) * dt
                rs.recorder.block(ts, states, nsup)
            i += m
            rs.t = i * dt
            last = (rs.t, plant.state, plant.n_supports)
            rs.recorder.wheel(rs.t, V)
            if hook is not None:
                hook(rs.t)
            progress.update(rs.t)
            await trio.sleep_until(t0 + rs.t)
    except KeyboardInterrupt:
        rs.recorder.sample(*last)
        rs.stop_reason = "interrupted"
        rs.t = last[0]
        raise


# --------------------------------------------------------------------------- the run


async def run_emulation(
    spec: RunSpec,
    *,
    realtime: bool = False,
    progress: Progress | None = None,
    stop: StopFlag | None = None,
    hook: Callable[[float], None] | None = None,
    _state: _RunState | None = None,
) -> RunResult:
    """Run one emulation inside the *current* trio run and return its result.

    ``spec``: a :class:`RunSpec` or a ``supervisor.scenario.Scenario``. ``hook(t)`` (tests)
    is called after every plant step (every block of steps on the open-loop fast path) with
    the new simulated time; it may raise (e.g. ``KeyboardInterrupt``) or set ``stop``.
    For deterministic virtual time call it under ``trio.testing.MockClock``; :func:`run`
    does all of that in its own ``trio.run``.
    """
    if not isinstance(spec, RunSpec):
        spec = RunSpec.from_scenario(spec)
    rs = _state if _state is not None else _RunState(spec)
    stop = stop if stop is not None else StopFlag()
    progress = progress if progress is not None else Progress(spec.duration, enabled=False)
    async with trio.open_nursery() as nursery:
        if threading.current_thread() is threading.main_thread():
            nursery.start_soon(_watch_sigint, stop)
        if spec.actuators == "ideal":
            await _ideal_world(rs, stop, progress, realtime, hook, chunk=0.01)
        else:
            from supervisor.emulated import emulated_world

            await emulated_world(rs, stop, progress, realtime, hook, nursery)
        nursery.cancel_scope.cancel()
    rs.wall_end = time.perf_counter()
    return _result(rs)


async def _watch_sigint(stop: StopFlag) -> None:
    with trio.open_signal_receiver(signal.SIGINT) as signals:
        async for _ in signals:
            stop.set("interrupted")


def _result(rs: _RunState) -> RunResult:
    spec = rs.spec
    n = spec.layout.n_cells
    t, states, nsup, wt, wv = rs.recorder.arrays(n)
    plant = rs.plant
    status = list(getattr(plant, "status", ["moving"] * len(spec.objects))) if plant else []
    wall = (rs.wall_end or time.perf_counter()) - rs.wall_start
    localisation = rs.localisation or {
        "cells_total": n,
        "cells_correct": n,
        "converged_at_s": 0.0,
        "protocol": "none (ideal actuators: every cell knows its position)",
    }
    network = dict.fromkeys(COUNTER_NAMES, 0)
    network.update(rs.network)
    extra = {
        "actuators": spec.actuators,
        "mode": spec.mode,
        "field": spec.field,
        "sensing": spec.sensing if spec.closed_loop else "none",
        "dt": spec.dt,
    }
    if rs.controller is not None:
        extra["waypoints_reached_s"] = [list(oc.reached_at) for oc in rs.controller.objects]
    extra.update(rs.extra)
    targets = [list(g) if len(g) != 1 else g[0] for g in spec.waypoints]
    return RunResult(
        scenario=spec.name,
        seed=spec.seed,
        layout=spec.layout,
        objects=list(spec.objects),
        t=t,
        states=states,
        n_supports=nsup,
        wheel_t=wt,
        wheel_v=wv,
        sim_time_s=float(t[-1]) if len(t) else 0.0,
        wall_time_s=float(wall),
        stop_reason=rs.stop_reason or "interrupted",
        object_status=status,
        targets=targets,
        network=network,
        localisation=localisation,
        extra=extra,
    )


def preflight(spec: RunSpec) -> None:
    """Checks that would otherwise fail inside the trio run (as an exception group): the
    firmware class resolves, the RTI period is a whole number of plant steps. ValueError
    naming the scenario key."""
    if spec.actuators != "emulated":
        return
    from firmware.api import load_firmware

    try:
        cls = load_firmware(spec.firmware or "builtin")
    except ValueError as exc:
        raise ValueError(f"cell.firmware: {exc}") from None
    from firmware.builtin import BuiltinFirmware

    if spec.mode == "open-loop" and cls is BuiltinFirmware:
        raise ValueError(
            "plant.actuators: the built-in firmware runs only the closed-loop fields the "
            "supervisor broadcasts (eq. 53, 59, 65); run open-loop fields with "
            'actuators = "ideal" (or name a firmware that implements them in [cell])'
        )
    rti = float(spec.rti_period or 0.01)
    steps = rti / spec.dt
    if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
        raise ValueError(
            f"cell.rti_period: {rti:g} s must be a whole number of plant steps (dt = {spec.dt:g} s)"
        )


def _only_keyboard_interrupts(exc: BaseException) -> bool:
    if isinstance(exc, KeyboardInterrupt):
        return True
    if isinstance(exc, BaseExceptionGroup):
        return all(_only_keyboard_interrupts(e) for e in exc.exceptions)
    return False


def run(
    scenario: Any,
    *,
    seed: int | None = None,
    duration: float | None = None,
    realtime: bool = False,
    progress: bool = True,
    hook: Callable[[float], None] | None = None,
) -> RunResult:
    """Run a scenario (a ``Scenario`` or a :class:`RunSpec`) in its own ``trio.run``.

    Virtual time unless ``realtime``. ``progress`` shows a tqdm bar on a terminal.
    Ctrl-C stops the run cleanly; the result is then marked ``interrupted``.
    """
    if isinstance(scenario, RunSpec):
        spec = scenario
        if seed is not None:
            spec = spec.replace(seed=int(seed))
        if duration is not None:
            spec = spec.replace(duration=float(duration))
    else:
        spec = RunSpec.from_scenario(scenario, seed=seed, duration=duration)
    preflight(spec)
    rs = _RunState(spec)
    bar = Progress(spec.duration, enabled=progress)
    clock = None if realtime else trio.testing.MockClock(autojump_threshold=0)
    try:
        trio.run(
            lambda: run_emulation(spec, realtime=realtime, progress=bar, hook=hook, _state=rs),
            clock=clock,
        )
    except BaseException as exc:
        if not _only_keyboard_interrupts(exc):
            raise
        rs.stop_reason = "interrupted"
    finally:
        bar.close()
    if rs.wall_end is None:
        rs.wall_end = time.perf_counter()
    return _result(rs)
