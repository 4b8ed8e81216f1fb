"""Flooding broadcast from the gateway, convergecast along the flood tree, crashed cells."""

from __future__ import annotations

from collections import Counter, deque

import trio

from cellnet import GATEWAY, Command, Fault, Network, Report, ReportKind, Topology


def grid(rows, cols, holes=()):
    return [(r, c) for r in range(rows) for c in range(cols) if (r, c) not in holes]


def bfs(topo, start):
    dist = {start: 0}
    q = deque([start])
    while q:
        a = q.popleft()
        for b, _ in topo.neighbours(a).values():
            if b not in dist:
                dist[b] = dist[a] + 1
                q.append(b)
    return dist


async def test_broadcast_reaches_every_cell_once_and_reports_come_back(autojump_clock):
    holes = [(1, 1), (2, 3), (0, 5)]
    topo = Topology.from_grid(grid(4, 6, holes), rotations=[(i * 7) % 4 for i in range(24 - 3)])
    net = Network(topo, baud=9600, gateway=(3, 5), seed=2)
    dist = bfs(topo, topo.cell_at(3, 5))
    got = {ep.cell: [] for ep in net.endpoints}
    reports = []

    async def cells():
        t = 0.0
        while t < 3.0:
            t += 0.01
            await trio.sleep_until(t)
            for ep in net.endpoints:
                for d in ep.poll_deliveries(before=t):
                    got[ep.cell].append(d)
                    assert ep.send_up(Report(ep.cell, ReportKind.PRESENCE, present=True))
            reports.extend(net.supervisor.poll_deliveries(before=t))

    async with trio.open_nursery() as n:
        n.start_soon(net.run)
        n.start_soon(cells)
        await trio.sleep(0.05)
        assert net.supervisor.broadcast(Command(1, 0, (0.1, 0.2, 0.3), (0.0, 0.05)))
        await trio.sleep(3.0)
        n.cancel_scope.cancel()
    for ep in net.endpoints:
        assert [d.msg.seq for d in got[ep.cell]] == [1]
        assert ep.hops == dist[ep.cell] + 1  # the gateway cell is one link from the supervisor
        assert got[ep.cell][0].hops == ep.hops and got[ep.cell][0].origin == -1
        if ep.is_gateway:
            assert ep.parent_port == GATEWAY
        else:  # the parent is one hop nearer the gateway
            parent, _ = topo.neighbours(ep.cell)[ep.parent_port]
            assert dist[parent] == dist[ep.cell] - 1
    assert sorted(d.origin for d in reports) == list(range(topo.n_cells))
    for d in reports:
        assert d.msg.cell == d.origin and d.hops == dist[d.origin] + 1
    c = net.counters
    assert c["suppressed"] == c["delivered"] - 2 * topo.n_cells - sum(dist.values())
    assert c["dropped"] == c["overruns"] == 0


async def test_broadcast_exactly_once_under_duplication_and_reordering(autojump_clock):
    topo = Topology.from_grid(grid(5, 5, [(2, 2)]))
    faults = [
        Fault("duplicate", p=0.5),
        Fault("reorder", p=0.5),
        Fault("delay", jitter=0.05, distribution="exponential"),
    ]
    net = Network(
        topo, baud=38400, faults=faults, seed=11, gateway=(0, 0), queue_frames=64, rx_buffer=4096
    )
    counts = {ep.cell: Counter() for ep in net.endpoints}

    async def cells():
        t = 0.0
        while t < 4.0:
            t += 0.01
            await trio.sleep_until(t)
            for ep in net.endpoints:
                for _, msg in ep.poll(before=t):
                    counts[ep.cell][msg.seq] += 1

    async with trio.open_nursery() as n:
        n.start_soon(net.run)
        n.start_soon(cells)
        for k in range(20):
            net.supervisor.broadcast(Command(k, 0, (0, 0, 0), (0, 0)))
            await trio.sleep(0.05)
        await trio.sleep(3.0)
        n.cancel_scope.cancel()
    c = net.counters
    assert c["duplicated"] > 100 and c["suppressed"] > 100
    for cell, cnt in counts.items():
        assert cnt == Counter({k: 1 for k in range(20)}), cell


async def test_partition_and_crash_limit_the_broadcast(autojump_clock):
    topo = Topology.from_grid(grid(3, 4))
    cut = Fault("link_down", links={"cut": [[-1, 1.5], [5, 1.5]]})
    net = Network(topo, faults=[cut], gateway=(0, 0))
    crashed = net.endpoint(topo.cell_at(2, 0))
    heard = Counter()

    async def cells():
        t = 0.0
        while t < 3.0:
            t += 0.01
            await trio.sleep_until(t)
            for ep in net.endpoints:
                for _ in ep.poll(before=t):
                    heard[ep.cell] += 1

    async with trio.open_nursery() as n:
        n.start_soon(net.run)
        n.start_soon(cells)
        crashed.up = False
        net.supervisor.broadcast(Command(0, 0, (0, 0, 0), (0, 0)))
        await trio.sleep(1.0)
        assert not crashed.send(crashed.ports[0], Command(0, 0, (0, 0, 0), (0, 0)))
        crashed.up = True
        assert crashed.parent_port is None and crashed.hops is None
        net.supervisor.broadcast(Command(1, 0, (0, 0, 0), (0, 0)))
        await trio.sleep(1.5)
        n.cancel_scope.cancel()
    left = {i for i, rc in enumerate(topo.indices) if rc[1] <= 1}
    for ep in net.endpoints:
        if ep is crashed:
            assert heard[ep.cell] == 1
        elif ep.cell in left:
            assert heard[ep.cell] == 2
        else:
            assert heard[ep.cell] == 0 and ep.parent_port is None
    assert net.counters["receiver_down"] >= 1
    # unreachable cells cannot send up
    far = net.endpoint(topo.cell_at(0, 3))
    assert not far.send_up(Report(0, 0))
    assert net.counters["no_route"] == 1
