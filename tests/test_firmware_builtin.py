"""Built-in firmware end to end: fields from broadcasts at the localised position, through the
mounting rotation, PI and motors; stale commands; presence debounce; the plug-in interface."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trio
import trio.testing

from cellnet import Delivery, Network, Topology
from cellnet.messages import (
    GATEWAY,
    Command,
    LocConflict,
    LocPoll,
    LocResult,
    LocResultAck,
    LocResults,
    LocResultsAck,
    Report,
    ReportKind,
    RotMode,
    UserMessage,
)
from firmware import fields
from firmware.api import CellConfig, CellFirmware, load_firmware
from firmware.builtin import (
    BuiltinFirmware,
    LocalisationDriver,
    PresenceChange,
    make_seed,
    parse_report,
)
from firmware.hal import HalBank
from firmware.localisation import LocalisationTracker, ReportConflict
from firmware.task import CellRuntime, SharedTick, make_runtimes, run_cell, start_cells
from plant.motor import MotorParams, WheelBank

T = 0.01
SPACING = 0.12


def expected_field(pos, cmd, v_max):
    rel = np.asarray(pos, float)[None, :] - np.array(cmd.pose[:2])
    V = fields.uniform_open(rel, cmd.velocity)
    if cmd.rot_mode == RotMode.COMPUTED:
        V = V + fields.computed_rotational(rel, cmd.rot_command, 1.0, 1.0, v_max)
    elif cmd.rot_mode == RotMode.KINEMATIC:
        V = V + fields.kinematic_rotational(rel, cmd.rot_command, 1.0)
    return V[0]


async def run_array(indices, rotations, commands, until, check=None):
    """Cells + network + supervisor + WheelBank motors (no object): commands[k] =
    (t_send, Command) broadcast at t_send. check(t, runtimes, wheels) is called per tick."""
    topo = Topology.from_grid(indices, rotations)
    n = topo.n_cells
    net = Network(topo, baud=9600, seed=1, gateway=indices[0])
    hal = HalBank(n)
    cfg = CellConfig(cell=0, spacing=SPACING, rti_period=T, command_timeout=0.3)
    runtimes = make_runtimes(n, "builtin", hal, net.endpoints, cfg)
    wheels = WheelBank(n, MotorParams(), rotations=np.array(rotations))
    tracker = LocalisationTracker(range(n), gateway=0)
    driver = LocalisationDriver(net.supervisor, tracker, indices[0], rotations[0])
    tick = SharedTick(T)
    pending = sorted(commands, key=lambda c: c[0])
    async with trio.open_nursery() as nursery:
        nursery.start_soon(net.run)
        start_cells(nursery, runtimes, tick)
        k = 0
        while k * T <= until:
            t = k * T
            await trio.sleep_until(t)
            hal.write_inputs(wheels.encoder_counts, None)
            hal.latch()
            driver.step(t)
            while pending and pending[0][0] <= t:
                net.supervisor.broadcast(pending.pop(0)[1])
            tick.fire(t)
            await trio.sleep(T / 4)  # cells have run their tick
            if check is not None:
                check(t, runtimes, wheels)
            for _ in range(10):
                wheels.step(hal.duty_fraction(), None, T / 10)
            k += 1
        nursery.cancel_scope.cancel()
    return runtimes, wheels, tracker


INDICES = [(r, c) for r in range(3) for c in range(4) if (r, c) != (1, 2)]
ROTATIONS = [0, 1, 2, 3, 1, 0, 3, 2, 2, 1, 0][: len(INDICES)]


@pytest.mark.parametrize(
    ("rot_mode", "rot_command"),
    [(RotMode.NONE, 0.0), (RotMode.COMPUTED, 0.004), (RotMode.KINEMATIC, 0.8)],
)
async def test_wheel_reference_is_the_field_at_the_true_position(
    autojump_clock, rot_mode, rot_command
):
    cmds = [
        (
            t,
            Command(
                seq=i,
                object_id=0,
                pose=(0.17, 0.11, 0.3),
                velocity=(0.05, -0.03),
                rot_mode=rot_mode,
                rot_command=rot_command,
            ),
        )
        for i, t in enumerate(np.arange(1.0, 3.0, 0.1))
    ]
    seen = {}

    def check(t, runtimes, wheels):
        if abs(t - 2.5) < T / 2:
            seen["ref"] = [rt.firmware.reference_world for rt in runtimes]
            seen["ref_local"] = [rt.firmware.reference_local for rt in runtimes]
            seen["v"] = wheels.surface_velocity.copy()
            seen["cmd"] = [rt.firmware.command for rt in runtimes]

    _runtimes, _wheels, tracker = await run_array(INDICES, ROTATIONS, cmds, 3.0, check)
    assert tracker.complete
    v_max = CellConfig(cell=0).v_max
    for i, (r, c) in enumerate(INDICES):
        true_pos = (c * SPACING, r * SPACING)
        want = expected_field(true_pos, seen["cmd"][i], v_max)
        np.testing.assert_allclose(seen["ref"][i], want, rtol=0, atol=1e-12)
        # mapped through the cell's own mounting rotation: V_local = R(k)^T V_world
        a = ROTATIONS[i] * math.pi / 2
        Rt = np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
        np.testing.assert_allclose(seen["ref_local"][i], Rt @ want, atol=1e-12)
        # and the real (rotated) wheels, driven by PI through the HAL, deliver it in world
        # axes to within encoder/duty quantisation
        np.testing.assert_allclose(seen["v"][i], want, atol=0.006)
    if rot_mode != RotMode.NONE:
        assert np.ptp(np.array(seen["ref"]), axis=0).max() > 0.01  # not a uniform field


async def test_stale_commands_time_out_to_a_safe_stop(autojump_clock):
    cmds = [(1.0, Command(seq=1, object_id=0, pose=(0.2, 0.1, 0.0), velocity=(0.1, 0.0)))]
    trace = []

    def check(t, runtimes, wheels):
        trace.append((t, runtimes[3].firmware.reference_world, wheels.surface_velocity[3].copy()))

    runtimes, _wheels, _ = await run_array(INDICES, ROTATIONS, cmds, 2.0, check)
    on = [t for t, ref, _ in trace if ref != (0.0, 0.0)]
    t_a, t_z = on[0], on[-1]
    assert 1.0 < t_a < 1.3  # three hops of 55 ms frames from the gateway, plus a tick
    assert t_z - t_a == pytest.approx(0.3 - T, abs=1e-9)  # command_timeout = 0.3 s
    assert len(on) == round(0.3 / T)  # on continuously, then off for good
    by_t = {round(t, 2): (ref, v) for t, ref, v in trace}
    assert by_t[round(t_a, 2)][0] == pytest.approx((0.1, 0.0), abs=1e-6)  # float32 wire
    assert by_t[round(t_a + 0.25, 2)][1][0] == pytest.approx(0.1, abs=0.01)  # at speed
    np.testing.assert_allclose(by_t[2.0][1], 0.0, atol=2e-3)  # stopped
    assert runtimes[3].firmware.stats["stale_stops"] == 1


class FakeEndpoint:
    def __init__(self, ports=(0, 1)):
        self.ports = ports
        self.sent = []
        self.up_msgs = []
        self.inbox = []
        self.parent_port = None
        self.up = True

    def send(self, port, msg):
        self.sent.append((port, msg))
        return True

    def send_up(self, msg):
        self.up_msgs.append(msg)
        return True

    def poll(self, before):
        out, self.inbox = self.inbox, []
        return out


def test_nearest_commanded_object_is_followed_and_unlocalised_cells_stay_still() -> None:
    hal = HalBank(1)
    ep = FakeEndpoint()
    rt = CellRuntime(BuiltinFirmware, CellConfig(cell=0, spacing=0.1), hal.registers(0), ep)
    a = Command(seq=1, object_id=0, pose=(0.0, 0.0, 0.0), velocity=(0.1, 0.0))
    b = Command(seq=1, object_id=1, pose=(0.5, 0.5, 0.0), velocity=(0.0, 0.2))
    ep.inbox = [(0, a), (0, b)]
    rt.step(0.0)
    assert rt.firmware.reference_world == (0.0, 0.0)  # not localised yet
    from cellnet.messages import GATEWAY, LocAnnounce

    ep.inbox = [(GATEWAY, LocAnnounce((4, 4), 0, 0, 1))]  # the seed: I am at (4, 4)
    rt.step(0.01)
    assert rt.firmware.position == pytest.approx((0.4, 0.4))
    assert rt.firmware.command is b
    assert rt.firmware.reference_world == pytest.approx((0.0, 0.2), abs=1e-6)


def test_presence_is_debounced_and_changes_are_reported() -> None:
    hal = HalBank(1)
    ep = FakeEndpoint()
    rt = CellRuntime(BuiltinFirmware, CellConfig(cell=7, debounce_ticks=3), hal.registers(0), ep)
    t = 0.0
    pattern = [0, 0, 1, 0, 1, 1, 0, 1, 1, 1, 1, 1, 0, 0, 0, 0]
    for bit in pattern:
        hal.write_inputs(presence=np.array([bool(bit)]))
        hal.latch()
        rt.step(t)
        t += T
    reports = [parse_report(m) for m in ep.up_msgs if m.kind == ReportKind.PRESENCE]
    # a bounce shorter than 3 ticks is ignored; the stable 1 run and the stable 0 run count
    assert all(type(r) is PresenceChange for r in reports)
    assert [r.present for r in reports] == [True, False]
    assert reports[0].cell == 7 and reports[0].coord is None  # not localised
    assert reports[0].t == pytest.approx(9 * T, abs=1e-6)


class FakeSupervisor:
    def __init__(self, inbox=()):
        self.inbox = list(inbox)
        self.sent = []
        self.broadcasts = []

    def poll_deliveries(self, before):
        out, self.inbox = self.inbox, []
        return [Delivery(before, None, m, 0, 1, 0) for m in out]

    def send(self, msg, gateway=None):
        assert gateway in (None, 0)  # the only gateway (cell 0)
        self.sent.append(msg)
        return True

    def broadcast(self, msg):
        self.broadcasts.append(msg)
        return True


def test_the_built_in_protocol_speaks_typed_messages_end_to_end() -> None:
    """A cell's conflict and presence change, relayed results and a user message, as the
    supervisor's driver sees them: results into the tracker and acknowledged, the conflict
    recorded as the localiser's ReportConflict, the rest returned typed."""
    hal = HalBank(1)
    ep = FakeEndpoint()
    rt = CellRuntime(BuiltinFirmware, CellConfig(cell=3), hal.registers(0), ep)
    ep.inbox = [(GATEWAY, make_seed((0, 0), 0, epoch=1))]
    rt.step(0.0)
    ep.inbox = [(GATEWAY, make_seed((4, 4), 1, epoch=1))]  # a contradicting seed
    rt.step(T)
    (conflict,) = [m for m in ep.up_msgs if type(m) is LocConflict]
    assert conflict == LocConflict(3, 1, GATEWAY, (4, 4), 1, (0, 0), 0)
    assert [m for p, m in ep.sent if p == GATEWAY] == [LocResult(3, (0, 0), 0, 1)]
    hal.write_inputs(presence=np.array([True]))
    hal.latch()
    for k in range(2, 6):
        rt.step(k * T)
    presence = [m for m in ep.up_msgs if type(m) is Report]
    batch = LocResults(9, 1, ((1, (0, 1), 0), (2, (1, 0), 2)))
    user = UserMessage(5, b"x")
    sup = FakeSupervisor([batch, LocResult(0, (0, 0), 0, 1), conflict, *presence, user])
    tracker = LocalisationTracker(range(4), gateway=0)
    driver = LocalisationDriver(sup, tracker, (0, 0))
    other = driver.step(1.0)
    assert tracker.results == {0: ((0, 0), 0), 1: ((0, 1), 0), 2: ((1, 0), 2)}
    assert sup.sent[:2] == [LocResultsAck(9), LocResultAck(0, (0, 0), 0, 1)]
    assert tracker.conflicts == [(3, ReportConflict(-1, (4, 4), 1, (0, 0), 0, 1))]
    assert other == [PresenceChange(3, True, (0, 0), pytest.approx(4 * T)), user]
    assert sup.broadcasts == [LocPoll(1)]  # the first step floods an empty poll


class CountingFirmware(CellFirmware):
    def on_boot(self, ctx):
        self.ticks = 0
        self.sensor = []

    def on_tick(self, ctx):
        self.ticks += 1
        ctx.hal.set_duty(self.ticks, -self.ticks)

    def on_sensor(self, ctx, present):
        self.sensor.append((ctx.tick, present))


def test_load_firmware_resolves_specs_and_explains_failures() -> None:
    assert load_firmware("builtin") is BuiltinFirmware
    assert load_firmware("firmware.builtin:BuiltinFirmware") is BuiltinFirmware
    assert load_firmware(f"{__name__}:CountingFirmware") is CountingFirmware
    with pytest.raises(ValueError, match=r"form 'package\.module:ClassName'"):
        load_firmware("firmware.builtin.BuiltinFirmware")
    with pytest.raises(ValueError, match="cannot import module 'no_such_mod'"):
        load_firmware("no_such_mod:X")
    with pytest.raises(ValueError, match="has no attribute 'Nope'"):
        load_firmware("firmware.builtin:Nope")
    with pytest.raises(ValueError, match="not a subclass"):
        load_firmware("firmware.builtin:parse_report")


async def test_shared_tick_wakes_every_cell_once_per_tick_in_any_order(autojump_clock):
    n = 50
    hal = HalBank(n)
    runtimes = make_runtimes(n, CountingFirmware, hal, None)
    tick = SharedTick(T)

    def before(k, t):
        hal.latch()
        hal.write_inputs(presence=np.arange(n) == (k % n))

    async with trio.open_nursery() as nursery:
        start_cells(nursery, runtimes, tick)
        await tick.run(ticks=20, before=before)
        await trio.sleep(T)
        nursery.cancel_scope.cancel()
    assert all(rt.firmware.ticks == 20 for rt in runtimes)
    # duties written in tick k are applied only after the next latch (double buffering)
    assert hal.duty_pending[5].tolist() == [20, -20]
    assert hal.duty[5].tolist() == [19, -19]
    assert runtimes[3].firmware.sensor == [(5, True), (6, False)]


async def test_crash_stops_wheels_and_forwarding_then_reboots_clean(autojump_clock):
    hal = HalBank(1)
    ep = FakeEndpoint()
    rt = CellRuntime(CountingFirmware, CellConfig(cell=0), hal.registers(0), ep, [(0.1, 0.2)])
    tick = SharedTick(T)
    ups = []
    async with trio.open_nursery() as nursery:
        nursery.start_soon(run_cell, rt, tick)

        def before(k, t):
            hal.latch()
            ups.append(ep.up)

        await tick.run(ticks=30, before=before)
        await trio.sleep(T)
        nursery.cancel_scope.cancel()
    assert rt.boots == 2 and rt.ctx.reset_cause == "reboot"
    assert ups[11] is False and ups[25] is True  # down during [0.1, 0.2)
    assert rt.firmware.ticks == 10  # new instance: counted since the reboot at 0.2 s
    assert hal.duty_pending[0].tolist() == [10, -10]


async def test_shared_tick_wakes_each_waiter_once_and_cancelled_waiters_leave():
    """Every waiting task wakes exactly once per fire (two fires before it runs: it sees
    the newer tick once), by ``wait`` and by ``serve`` alike; a cancelled waiter is removed
    from the tick and is not rescheduled by a later fire."""
    tick = SharedTick(T)
    seen_by = {i: [] for i in range(6)}
    scopes = {}

    async def waiter(i):  # even: tick.wait in a loop; odd: tick.serve (the cell tasks')
        with trio.CancelScope() as cs:
            scopes[i] = cs
            if i % 2:
                await tick.serve(lambda now, count: seen_by[i].append(count), 0)
            seen = 0
            while True:
                seen = await tick.wait(seen)
                seen_by[i].append(seen)

    async with trio.open_nursery() as nursery:
        for i in range(6):
            nursery.start_soon(waiter, i)
        await trio.testing.wait_all_tasks_blocked()
        assert len(tick._parked) == 6
        tick.fire(0.0)
        tick.fire(0.01)  # two fires before anyone runs: each waiter sees the newest once
        await trio.testing.wait_all_tasks_blocked()
        for i in (1, 4):
            scopes[i].cancel()
        await trio.testing.wait_all_tasks_blocked()
        assert len(tick._parked) == 4 and all(len(v) == 1 for v in seen_by.values())
        tick.fire(0.02)
        await trio.testing.wait_all_tasks_blocked()
        nursery.cancel_scope.cancel()
    assert tick._parked == {}
    for i, seen in seen_by.items():
        assert seen == ([2] if i in (1, 4) else [2, 3]), (i, seen)


async def test_shared_tick_join_waits_for_every_served_handler():
    """join(n) returns only once n serve() handlers have run the tick just fired, also for
    a task started before the fire that had not parked yet; it returns at once when they
    have already run."""
    tick = SharedTick(T)
    log = []

    async def cell(i):
        await tick.serve(lambda now, count: log.append((count, i)), 0)

    async with trio.open_nursery() as nursery:
        for i in range(3):
            nursery.start_soon(cell, i)
        tick.fire(0.0)  # before any of them has run (none parked)
        await tick.join(3)
        assert sorted(log) == [(1, 0), (1, 1), (1, 2)]
        for k in (2, 3):
            tick.fire(0.01 * k)
            await tick.join(3)
            assert sorted(log[-3:]) == [(k, 0), (k, 1), (k, 2)] and len(log) == 3 * k
        await tick.join(3)  # nothing new fired: the count is already there
        nursery.cancel_scope.cancel()
