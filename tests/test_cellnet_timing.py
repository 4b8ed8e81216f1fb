"""Serial-line timing in virtual time (MockClock): 10·B/baud per frame, queueing, overruns."""

from __future__ import annotations

import math

import pytest
import trio

from cellnet import GATEWAY, Heartbeat, Network, Port, Topology, UserMessage, encode, frame

TWO = Topology.from_grid([(0, 0), (0, 1)])  # cell 0 E <-> W cell 1


def nbytes(msg) -> int:
    return len(frame(encode(msg)))


async def test_frame_arrives_exactly_10B_over_baud_after_it_starts(autojump_clock):
    net = Network(TWO, baud=9600)
    a, b = net.endpoint(0), net.endpoint(1)
    msg = UserMessage(5, bytes(range(1, 30)))
    B = nbytes(msg)
    async with trio.open_nursery() as n:
        n.start_soon(net.run)
        await trio.sleep(1.25)
        t0 = trio.current_time()
        assert a.send(Port.E, msg)
        d = await b.receive_delivery()
        assert d.t == t0 + 10 * B / 9600
        assert d.port == Port.W and d.msg == msg
        # it woke just after the arrival, not later
        assert trio.current_time() == math.nextafter(d.t, math.inf)
        # poll semantics: strictly before
        assert a.send(Port.E, msg)
        t1 = t0 + 10 * B / 9600
        await trio.sleep_until(t1 + 10 * B / 9600 + 0.001)
        arrival = trio.current_time() - 0.001
        assert b.poll(before=arrival) == []
        assert b.poll(before=trio.current_time()) == [(Port.W, msg)]
        n.cancel_scope.cancel()


async def test_back_to_back_frames_queue_and_the_queue_is_bounded(autojump_clock):
    net = Network(TWO, baud=19200, queue_frames=3)
    a, b = net.endpoint(0), net.endpoint(1)
    msgs = [Heartbeat(0, i, 0.0) for i in range(6)]
    async with trio.open_nursery() as n:
        n.start_soon(net.run)
        await trio.sleep(0.5)
        t0 = trio.current_time()
        sent = [a.send(Port.E, m) for m in msgs]
        # one starts at once, three wait, the rest are refused
        assert sent == [True, True, True, True, False, False]
        assert net.counters["queue_full"] == 2
        got = [await b.receive_delivery() for _ in range(4)]
        end = t0
        for m, d in zip(msgs, got, strict=False):
            end = end + 10 * nbytes(m) / 19200
            assert d.t == end and d.msg == m
        # after the first frame has started, one more fits again
        n.cancel_scope.cancel()
    c = net.link_counters["link:0,0:E"]
    assert c["sent"] == 4 and c["delivered"] == 4 and c["queue_full"] == 2


def test_queue_frees_as_frames_start_sans_io():
    now = [0.0]
    net = Network(TWO, baud=1000, queue_frames=1, clock=lambda: now[0])
    a = net.endpoint(0)
    m = Heartbeat(0)
    T = 10 * nbytes(m) / 1000
    assert a.send(Port.E, m) and a.send(Port.E, m) and not a.send(Port.E, m)
    now[0] = T  # the second frame starts now: the queue is empty again
    assert a.send(Port.E, m) and not a.send(Port.E, m)


def test_receive_buffer_overruns_when_full_sans_io():
    now = [0.0]
    m = UserMessage(1, b"x" * 20)
    B = nbytes(m)
    net = Network(TWO, baud=9600, rx_buffer=2 * B, queue_frames=10, clock=lambda: now[0])
    a, b = net.endpoint(0), net.endpoint(1)
    T = 10 * B / 9600
    for _ in range(3):
        a.send(Port.E, m)
    now[0] = 3 * T + 1e-6
    got = b.poll(before=now[0])
    assert len(got) == 2
    c = net.link_counters["link:0,0:E"]
    assert c["overruns"] == 1 and c["delivered"] == 2
    # draining in time prevents overruns: poll after every arrival
    for _ in range(5):
        a.send(Port.E, m)
    base = now[0]
    for k in range(1, 6):
        now[0] = base + k * T + 1e-6
        assert len(b.poll(before=now[0])) == 1
    assert net.link_counters["link:0,0:E"]["overruns"] == 1
    # a frame bigger than the whole buffer always overruns
    net2 = Network(TWO, rx_buffer=B - 1, clock=lambda: now[0])
    net2.endpoint(0).send(Port.E, m)
    now[0] += 1.0
    assert net2.endpoint(1).poll(before=now[0]) == []
    assert net2.counters["overruns"] == 1


async def test_gateway_link_has_its_own_baud(autojump_clock):
    net = Network(TWO, baud=9600, gateway=(0, 1), gateway_baud=115200)
    sup, gw = net.supervisor, net.endpoint(1)
    assert gw.is_gateway and not net.endpoint(0).is_gateway
    m = UserMessage(2, b"abc")
    async with trio.open_nursery() as n:
        n.start_soon(net.run)
        t0 = trio.current_time()
        sup.send(m)
        d = await gw.receive_delivery()
        assert d.t == t0 + 10 * nbytes(m) / 115200 and d.port == GATEWAY
        t1 = trio.current_time()
        gw.send(GATEWAY, m)
        d = await sup.receive_delivery()
        assert d.t == t1 + 10 * nbytes(m) / 115200 and d.origin == 1 and d.msg == m
        n.cancel_scope.cancel()


def test_verify_mode_and_raw_frames_count_decode_errors():
    now = [0.0]
    net = Network(TWO, clock=lambda: now[0], verify=True)
    a, b = net.endpoint(0), net.endpoint(1)
    a.send(Port.E, Heartbeat(0, 1))
    a.send_raw(Port.E, b"\x93\x02\x63\x00")  # version 2: rejected
    a.send_raw(Port.E, b"\xff\xff")
    now[0] = 1.0
    assert b.poll(before=1.0) == [(Port.W, Heartbeat(0, 1))]
    c = net.counters
    assert c["decode_errors"] == 2 and c["delivered"] == 1 and c["sent"] == 3


def test_network_validation():
    with pytest.raises(ValueError, match="baud"):
        Network(TWO, baud=0)
    with pytest.raises(ValueError, match="gateway_baud"):
        Network(TWO, gateway_baud=-1)
    with pytest.raises(ValueError, match="gateway"):
        Network(TWO, gateway=(5, 5))
    with pytest.raises(ValueError, match="queue_frames"):
        Network(TWO, queue_frames=0)
    with pytest.raises(ValueError, match="rx_buffer"):
        Network(TWO, rx_buffer=1.5)
    with pytest.raises(ValueError, match="seed"):
        Network(TWO, seed=-3)
    with pytest.raises(ValueError, match="topology"):
        Network("grid")
    net = Network(TWO, clock=lambda: 0.0)
    with pytest.raises(ValueError, match="port"):
        net.endpoint(0).send(7, Heartbeat(0))
    with pytest.raises(ValueError, match="GATEWAY"):
        net.endpoint(1).send(GATEWAY, Heartbeat(0))
    with pytest.raises(ValueError, match="msg"):
        net.endpoint(0).send(Port.E, "hello")
    with pytest.raises(ValueError, match="cell"):
        net.endpoint(2)
    # a port without a link accepts and forgets
    assert net.endpoint(0).send(Port.W, Heartbeat(0))
    assert net.counters["sent"] == 0


async def test_tx_pending_counts_the_frames_still_waiting_for_the_line(autojump_clock):
    """tx_pending(port) = frames queued on the port whose transmission has not started: the
    one on the line is not counted, each start (at 10·B/baud intervals) takes one off."""
    net = Network(TWO, baud=19200, queue_frames=3)
    a, b = net.endpoint(0), net.endpoint(1)
    msgs = [Heartbeat(0, i, 0.0) for i in range(4)]
    T = 10 * nbytes(msgs[0]) / 19200
    async with trio.open_nursery() as n:
        n.start_soon(net.run)
        await trio.sleep(0.5)
        t0 = trio.current_time()
        assert a.tx_pending(Port.E) == 0
        for k, m in enumerate(msgs):
            assert a.send(Port.E, m)
            assert a.tx_pending(Port.E) == k  # the first went onto the line at once
        for k in (1, 2, 3):
            await trio.sleep_until(t0 + k * T + T / 2)
            assert a.tx_pending(Port.E) == 3 - k
        assert a.tx_pending(Port.N) == 0 and b.tx_pending(Port.W) == 0  # no link / idle
        a.up = False
        assert a.tx_pending(Port.E) == 0
        n.cancel_scope.cancel()


async def test_a_frame_sent_while_someone_waits_wakes_the_network_in_time(autojump_clock):
    """The network's task sleeps until the next arrival while a task waits in receive(); a
    frame submitted meanwhile that arrives earlier (here on another link) must wake it, so
    the waiting task gets it just after its arrival, not at the later one."""
    topo = Topology.from_grid([(0, 0), (0, 1), (0, 2)])
    net = Network(topo, baud=9600)
    left, mid, right = net.endpoint(0), net.endpoint(1), net.endpoint(2)
    slow = UserMessage(1, bytes(200))  # a long frame: arrives late
    fast = Heartbeat(2, 0, 0.0)
    got = []

    async def wait_for_two():
        got.append((await mid.receive_delivery(), trio.current_time()))
        got.append((await mid.receive_delivery(), trio.current_time()))

    async with trio.open_nursery() as n:
        n.start_soon(net.run)
        n.start_soon(wait_for_two)
        await trio.sleep(1.0)
        assert left.send(Port.E, slow)  # the network now sleeps until its arrival
        await trio.sleep(0.01)
        assert right.send(Port.W, fast)  # arrives long before the slow one
        await trio.sleep(1.0)
        n.cancel_scope.cancel()
    (d1, t1), (d2, t2) = got
    assert d1.msg == fast and t1 == math.nextafter(d1.t, math.inf)
    assert d2.msg == slow and t2 == math.nextafter(d2.t, math.inf)
    assert d1.t == 1.01 + 10 * nbytes(fast) / 9600 < d2.t == 1.0 + 10 * nbytes(slow) / 9600
