"""Localisation: the sans-io state machine, then the whole protocol on the real cellnet
network in virtual time (MockClock), property-based over layouts and fault seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trio
import trio.testing
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from cellnet import Network, Topology
from firmware.api import CellConfig
from firmware.builtin import BuiltinFirmware, LocalisationDriver
from firmware.hal import HalBank
from firmware.localisation import (
    STEP,
    LocalisationTracker,
    Localiser,
    ReportConflict,
    ReportResult,
    SendAck,
    SendAnnounce,
    SendRequest,
    neighbour_claim,
)
from firmware.task import SharedTick, crash_schedule, make_runtimes, start_cells

# ------------------------------------------------------------------ the rule, sans-io


def test_the_rule_of_the_issue_unrotated() -> None:
    # "I am at (i, j), sending on my port E" heard on my port W => I am at (i, j+1)
    assert neighbour_claim((2, 3), 0, 1, 3) == ((2, 4), 0)
    assert neighbour_claim((2, 3), 0, 0, 2) == ((3, 3), 0)  # N = row + 1


@pytest.mark.parametrize("h_a", range(4))
@pytest.mark.parametrize("h_b", range(4))
@pytest.mark.parametrize("d", range(4))
def test_rule_recovers_position_and_rotation_for_every_mounting(h_a, h_b, d) -> None:
    # independent geometry: own port P of a cell with rotation h faces the array direction
    # whose unit vector is R(-h*90deg) applied to P's own direction... computed with vectors
    own = {0: (0, 1), 1: (1, 0), 2: (0, -1), 3: (-1, 0)}  # (dx, dy) of N, E, S, W

    def rot(v, k):
        a = k * math.pi / 2
        return (
            round(v[0] * math.cos(a) - v[1] * math.sin(a)),
            round(v[0] * math.sin(a) + v[1] * math.cos(a)),
        )

    dvec = own[d]  # array direction from a to b
    P = next(p for p in range(4) if rot(own[p], h_a) == dvec)
    Q = next(q for q in range(4) if rot(own[q], h_b) == (-dvec[0], -dvec[1]))
    a = (5, 5)
    b = (a[0] + dvec[1], a[1] + dvec[0])
    assert neighbour_claim(a, h_a, P, Q) == (b, h_b)


def test_seed_announce_ack_stop_and_backoff() -> None:
    loc = Localiser([0, 1, 3], base_interval=0.1, max_interval=0.4)
    assert loc.poll(0.0) == [] and not loc.localised
    out = loc.seed((0, 0), 0, 1, now=0.0)
    assert {a.port for a in out if isinstance(a, SendAnnounce)} == {0, 1, 3}
    assert [a for a in out if isinstance(a, ReportResult)] == [ReportResult((0, 0), 0, 1)]
    # retransmissions after 0.1, 0.2, 0.4 s (then 0.4 s, the cap) until acknowledged
    times = []
    t = 0.0
    while t < 1.6:
        t = round(t + 0.01, 10)
        if any(isinstance(a, SendAnnounce) and a.port == 1 for a in loc.poll(t)):
            times.append(t)
        if t == 0.75:
            loc.receive_ack(1, (0, 1), 1, t)  # E neighbour at (0, 1)
    assert times == pytest.approx([0.1, 0.3, 0.7], abs=0.0101)  # polled every 10 ms
    # the others keep going at the cap
    assert loc.sent["announce"] > 3 * 3


def test_receiving_is_idempotent_and_conflicts_are_reported_once() -> None:
    loc = Localiser([0, 1, 2, 3])
    out = loc.receive_announce(3, (4, 4), 0, 1, 1, now=0.0)  # from W neighbour at (4, 4)
    assert loc.coord == (4, 5) and loc.heading == 0
    assert SendAck(3, (4, 5), 1) in out
    # port W is known localised: no announce on it
    assert 3 not in {a.port for a in out if isinstance(a, SendAnnounce)}
    again = loc.receive_announce(3, (4, 4), 0, 1, 1, now=0.1)
    assert again == [SendAck(3, (4, 5), 1)]
    assert loc.coord == (4, 5)
    # a contradicting claim from the S port: (2, 5) would put me at (3, 5)
    bad = loc.receive_announce(2, (2, 5), 0, 0, 1, now=0.2)
    conflicts = [a for a in bad if isinstance(a, ReportConflict)]
    assert conflicts == [ReportConflict(2, (3, 5), 0, (4, 5), 0, 1)]
    assert loc.coord == (4, 5)  # the first result is kept
    assert not [
        a for a in loc.receive_announce(2, (2, 5), 0, 0, 1, 0.3) if isinstance(a, ReportConflict)
    ]
    # an ack from an unexpected coordinate is a conflict too
    assert loc.receive_ack(1, (9, 9), 1, 0.4)[0].claimed_coord == (9, 9)


def test_newer_epoch_replaces_older_and_stale_neighbours_are_updated() -> None:
    loc = Localiser([1, 3])
    loc.seed((0, 0), 0, 1, 0.0)
    loc.seed((10, 0), 0, 2, 0.1)
    assert loc.coord == (10, 0) and loc.epoch == 2
    out = loc.receive_announce(1, (0, 1), 0, 3, 1, 0.2)  # stale epoch-1 neighbour
    assert loc.coord == (10, 0)
    assert SendAnnounce(1, (10, 0), 0, 2) in out


def test_rebooted_cell_requests_until_answered() -> None:
    loc = Localiser([0, 2], rebooted=True, base_interval=0.1)
    assert {a.port for a in loc.poll(0.0)} == {0, 2}
    assert all(isinstance(a, SendRequest) for a in loc.poll(0.1))
    nb = Localiser([2])
    nb.seed((1, 0), 0, 1, 0.0)
    nb.receive_ack(2, (0, 0), 1, 0.0)
    assert nb.poll(5.0) == [] or all(not isinstance(a, SendAnnounce) for a in nb.poll(5.0))
    out = nb.receive_request(2, 5.0)
    (ann,) = [a for a in out if isinstance(a, SendAnnounce)]
    res = loc.receive_announce(0, ann.coord, ann.heading, ann.port, ann.epoch, 5.01)
    assert loc.coord == (0, 0) and not any(isinstance(a, SendRequest) for a in res)


def test_next_deadline_is_when_poll_first_does_something() -> None:
    """Over random sequences of events (seeds, announces, acks, requests, polls, fresh and
    rebooted cells), next_deadline() is the earliest time poll() acts: a copy polled just
    before it does nothing, one polled at it acts; None: nothing ever comes due."""
    import copy

    rng = np.random.default_rng(11)
    for trial in range(60):
        ports = [p for p in range(4) if rng.random() < 0.8] or [0]
        loc = Localiser(
            ports,
            rebooted=bool(trial % 3 == 0),
            max_reports=int(rng.integers(1, 4)),
            report_interval=0.2,
            now=0.0,
        )
        now = 0.0
        for _ in range(25):
            d = loc.next_deadline()
            if d is None:
                assert copy.deepcopy(loc).poll(1e9) == []
            else:
                assert copy.deepcopy(loc).poll(math.nextafter(d, -math.inf)) == []
                assert copy.deepcopy(loc).poll(d) != []
            now += float(rng.exponential(0.05))
            k = int(rng.integers(0, 6))
            p = int(rng.choice(ports))
            epoch = int(rng.integers(1, 3))
            if k == 0:
                loc.seed((3, 4), int(rng.integers(0, 4)), epoch, now)
            elif k == 1:
                loc.receive_announce(p, (3, 5), 0, 3, epoch, now)
            elif k == 2 and loc.localised:
                loc.receive_ack(p, (0, 0), loc.epoch, now)  # (a conflicting ack at times)
            elif k == 3:
                loc.receive_request(p, now)
            elif k == 4:
                loc.receive_poll(epoch, None, 0, now, confirmed=bool(rng.random() < 0.3))
            else:
                loc.poll(now)


def test_tracker_knows_completion_and_scores_against_truth() -> None:
    tr = LocalisationTracker(range(3), gateway=0)
    assert tr.seed_due(0.0) and not tr.seed_due(0.1) and tr.seed_due(0.25)
    tr.on_result(0, (0, 0), 0, 1, 1.0)
    assert not tr.seed_due(10.0)
    tr.on_result(1, (0, 1), 0, 1, 1.1)
    tr.on_result(1, (0, 1), 0, 1, 1.2)  # duplicate
    assert tr.unlocalised == [2] and not tr.complete
    assert tr.poll_due(0.5) is None  # first poll after 1 s ...
    assert tr.poll_due(1.5) is None  # ... once no new result came for 0.5 s (last: 1.1 s)
    assert tr.poll_due(1.6) == [2]
    assert tr.poll_due(3.5) is None and tr.poll_due(3.6) == [2]  # then every 2 s
    tr.on_result(2, (0, 2), 3, 1, 6.0)
    assert tr.complete and tr.converged_at == 6.0
    s = tr.summary(true_coords=[(0, 0), (0, 1), (0, 2)], true_headings=[0, 0, 0])
    assert s["cells_total"] == 3 and s["cells_correct"] == 2 and s["converged_at_s"] == 6.0


# ------------------------------------------------------------------ real network, MockClock

T = 0.01


async def emulate(
    indices,
    rotations,
    faults=(),
    seed=0,
    gateway=None,
    until=30.0,
    stop_when_complete=True,
    observe=None,
):
    """Run the built-in firmware on every cell of a layout with the real cellnet network
    and a supervisor driving localisation. Returns (runtimes, tracker, net, t_end)."""
    topo = Topology.from_grid([tuple(rc) for rc in indices], rotations)
    n = topo.n_cells
    gw_rc = tuple(indices[0]) if gateway is None else tuple(gateway)
    net = Network(topo, baud=9600, faults=faults, seed=seed, gateway=gw_rc)
    hal = HalBank(n)
    runtimes = make_runtimes(
        n,
        BuiltinFirmware,
        hal,
        net.endpoints,
        CellConfig(cell=0, spacing=0.1, rti_period=T),
        crash_schedule(net.faults, topo.indices),
    )
    gw = topo.cell_at(*gw_rc)
    tracker = LocalisationTracker(range(n), gateway=gw)
    driver = LocalisationDriver(net.supervisor, tracker, gw_rc, rotations[gw])
    tick = SharedTick(T)
    t = 0.0
    assert trio.current_time() == 0.0, "run under MockClock (fault windows are absolute times)"
    async with trio.open_nursery() as nursery:
        nursery.start_soon(net.run)
        start_cells(nursery, runtimes, tick)
        k = 0
        while True:
            t = k * T
            await trio.sleep_until(t)
            hal.latch()
            driver.step(t)
            tick.fire(t)
            if observe is not None:
                observe(t, runtimes, tracker)
            if t >= until or (stop_when_complete and tracker.complete and k % 10 == 0):
                break
            k += 1
        await trio.sleep(T / 2)  # let the last tick run
        nursery.cancel_scope.cancel()
    return runtimes, tracker, net, t


def reachable(indices, holes_ok=True, gateway=0, blocked=()):
    at = {tuple(rc): i for i, rc in enumerate(indices)}
    seen = {gateway}
    todo = [gateway]
    while todo:
        i = todo.pop()
        r, c = indices[i]
        for dr, dc in STEP:
            j = at.get((r + dr, c + dc))
            if j is not None and j not in seen and frozenset((i, j)) not in blocked:
                seen.add(j)
                todo.append(j)
    return seen


FAULTS_30 = [
    {"kind": "drop", "p": 0.3},
    {"kind": "duplicate", "p": 0.1},
    {"kind": "reorder", "p": 0.1},
    {"kind": "corrupt", "p": 0.05, "bits": 3},
]


@st.composite
def layouts(draw):
    rows = draw(st.integers(2, 5))
    cols = draw(st.integers(2, 6))
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    holes = draw(st.sets(st.sampled_from(cells[1:]), max_size=max(1, len(cells) // 4)))
    indices = [rc for rc in cells if rc not in holes]
    rotations = draw(st.lists(st.integers(0, 3), min_size=len(indices), max_size=len(indices)))
    seed = draw(st.integers(0, 2**16))
    return indices, rotations, seed


RESULTS: list[dict] = []


@settings(
    max_examples=6,
    deadline=None,
    phases=[Phase.explicit, Phase.reuse, Phase.generate],  # no shrinking: runs are costly
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(layouts())
def test_every_reachable_cell_localises_under_30_percent_drop(layout) -> None:
    indices, rotations, seed = layout

    async def main():
        return await emulate(indices, rotations, FAULTS_30, seed=seed, until=60.0)

    runtimes, tracker, net, _t_end = trio.run(
        main, clock=trio.testing.MockClock(autojump_threshold=0)
    )
    reach = reachable(indices)
    for i, rt in enumerate(runtimes):
        loc = rt.firmware.loc
        if i in reach:
            assert loc.coord == tuple(indices[i]), (i, loc.coord, indices[i])
            assert loc.heading == rotations[i]
        else:
            assert not loc.localised
    assert set(tracker.results) == reach
    for i, (coord, heading) in tracker.results.items():
        assert coord == tuple(indices[i]) and heading == rotations[i]
    assert not tracker.conflicts
    assert (tracker.converged_at is not None) == (len(reach) == len(indices))
    c = net.counters
    assert c["dropped"] > 0  # the faults were active...
    # ...and corrupted frames were caught by the CRC (a small layout may see no corruption
    # at all at p = 0.05, or its last corrupted frame may still be in flight at the end)
    assert c["crc_rejected"] <= c["corrupted"]
    if c["corrupted"] >= 3:
        assert c["crc_rejected"] > 0
    sent = sum(sum(rt.firmware.loc.sent.values()) for rt in runtimes)
    RESULTS.append(
        {
            "cells": len(indices),
            "reachable": len(reach),
            "converged_at_s": tracker.converged_at,
            "firmware_msgs": sent,
            "frames_sent": c["sent"],
        }
    )
    print(
        f"\nlocalisation: {len(indices)} cells ({len(reach)} reachable), converged at "
        f"{tracker.converged_at} s, {sent} firmware messages, {c['sent']} frames on the wire, "
        f"dropped {c['dropped']}, crc_rejected {c['crc_rejected']}, duplicated {c['duplicated']}"
    )


async def test_partition_leaves_the_far_side_unlocalised_until_it_heals(autojump_clock) -> None:
    # 3 x 6 array, cut between columns 2 and 3 from t = 0 to 6 s
    indices = [(r, c) for r in range(3) for c in range(6)]
    rotations = [(r * 7 + c * 3) % 4 for r, c in indices]
    cut = {"kind": "link_down", "links": {"cut": [[0, 2.5], [2, 2.5]]}, "start": 0.0, "end": 6.0}
    seen = {}

    def observe(t, runtimes, tracker):
        if abs(t - 5.5) < T / 2:
            seen["at_5.5"] = sorted(tracker.unlocalised)
            seen["loc_5.5"] = [rt.firmware.loc.localised for rt in runtimes]

    runtimes, tracker, _net, _t_end = await emulate(
        indices, rotations, [cut, *FAULTS_30[:1]], seed=3, until=30.0, observe=observe
    )
    far = [i for i, (r, c) in enumerate(indices) if c >= 3]
    assert seen["at_5.5"] == far  # reported as unlocalised while cut
    assert not any(seen["loc_5.5"][i] for i in far)
    assert tracker.complete  # healed at 6 s
    assert 6.0 < tracker.converged_at < 6.0 + 6.0
    for i, rt in enumerate(runtimes):
        assert rt.firmware.loc.coord == indices[i] and rt.firmware.loc.heading == rotations[i]
    print(f"\npartition healed at 6.0 s, converged at {tracker.converged_at:.2f} s")


async def test_crashed_cell_stops_and_relocalises_after_reboot(autojump_clock) -> None:
    indices = [(r, c) for r in range(3) for c in range(4)]
    rotations = [1, 0, 2, 3, 0, 3, 1, 2, 2, 1, 0, 3]
    victim_rc = (1, 1)
    crash = {"kind": "crash", "cells": [list(victim_rc)], "start": 3.0, "end": 5.0}
    victim = indices.index(victim_rc)
    seen = {}

    def observe(t, runtimes, tracker):
        rt = runtimes[victim]
        if abs(t - 4.0) < T / 2:
            seen["crashed"] = rt.crashed
            seen["up"] = rt.ctx.endpoint.up
            seen["duty"] = rt.ctx.hal.duty
        fw = rt.firmware
        if fw is not None and rt.boots == 2 and "relocalised" not in seen and fw.loc.localised:
            seen["relocalised"] = t

    runtimes, tracker, _net, _t_end = await emulate(
        indices,
        rotations,
        [crash, *FAULTS_30],
        seed=5,
        until=12.0,
        stop_when_complete=False,
        observe=observe,
    )
    assert seen["crashed"] and not seen["up"] and seen["duty"] == (0, 0)
    assert runtimes[victim].boots == 2
    assert runtimes[victim].ctx.reset_cause == "reboot"
    assert 5.0 <= seen["relocalised"] < 7.0
    for i, rt in enumerate(runtimes):
        assert rt.firmware.loc.coord == indices[i] and rt.firmware.loc.heading == rotations[i]
    assert tracker.complete
    print(f"\ncrashed cell rebooted at 5.0 s, relocalised at {seen['relocalised']:.2f} s")


async def test_many_cells_converge_and_cost_is_reported(autojump_clock) -> None:
    rows, cols = 6, 8
    indices = [(r, c) for r in range(rows) for c in range(cols) if (r, c) not in {(2, 3), (3, 3)}]
    rng = np.random.default_rng(1)
    rotations = [int(k) for k in rng.integers(0, 4, len(indices))]
    runtimes, tracker, net, _t_end = await emulate(indices, rotations, FAULTS_30, seed=11)
    assert tracker.complete
    assert tracker.summary(indices, rotations)["cells_correct"] == len(indices)
    sent = {
        k: sum(rt.firmware.loc.sent[k] for rt in runtimes) for k in runtimes[0].firmware.loc.sent
    }
    print(
        f"\n{len(indices)} cells, 30 % drop + dup + reorder + corrupt: converged at "
        f"{tracker.converged_at:.2f} s; firmware sent {sent}; wire: {net.counters}"
    )


def test_tracker_does_not_poll_while_results_stream_in() -> None:
    """New results every 0.3 s (a queue at the gateway link draining) hold the poll back;
    duplicates of known results do not; once the stream stops the poll comes quiet s later."""
    tr = LocalisationTracker(range(40), gateway=0, poll_quiet=0.5)
    for k in range(20):
        t = 0.9 + 0.3 * k
        tr.on_result(k, (0, k), 0, 1, t)
        assert tr.poll_due(t + 0.25) is None
    last = 0.9 + 0.3 * 19
    tr.on_result(3, (0, 3), 0, 1, last + 0.2)  # a duplicate: not new
    assert tr.poll_due(last + 0.45) is None
    assert tr.poll_due(last + 0.5) == list(range(20, 40))


def test_batched_results_reach_the_supervisor_sooner(monkeypatch) -> None:
    """12 x 12 cells, gateway in a corner, 9600 baud: every result arrives, the gateway's
    relay packs several results per frame, and batching (RESULTS_MAX = 10) gets the last
    result in sooner, with fewer frames on the wire, than one result per frame
    (RESULTS_MAX = 1: the unbatched protocol). Each variant in its own trio run."""
    import firmware.relay

    idx = [(r, c) for r in range(12) for c in range(12)]
    runs = {}
    for rmax in (10, 1):
        monkeypatch.setattr(firmware.relay, "RESULTS_MAX", rmax)
        rts, tracker, net, _ = trio.run(
            emulate, idx, [0] * len(idx), clock=trio.testing.MockClock(autojump_threshold=0)
        )
        gw = rts[0].firmware.relay
        runs[rmax] = (tracker.converged_at, net.counters["sent"], gw.forwarded, gw.batches)
        assert tracker.complete and tracker.summary(true_coords=idx)["cells_correct"] == 144
    (t10, sent10, fwd10, frames10), (t1, sent1, fwd1, frames1) = runs[10], runs[1]
    assert frames1 == fwd1 and frames10 < 0.5 * fwd10  # the gateway shared its frames
    assert t10 < t1 and sent10 < sent1, runs
