"""The emulated serial network: links, gateway, flooding, convergecast, one event queue.

Theory of operation
-------------------
*Links.* Every neighbour link is full duplex: two independent *link directions*, each a
UART sending 8N1 (10 bit times per byte). A frame of B wire bytes (COBS + CRC + delimiter,
``cellnet.framing``) that starts at ``s`` ends, and arrives, at ``s + 10*B/baud`` (plus any
fault delay). A frame starts at ``max(submit time, end of the previous frame)``; the
sender's queue holds at most ``queue_frames`` frames that have not started yet — a send
beyond that is refused (``send`` returns False, counted ``queue_full``). All of this is
computed sans-io when the frame is submitted; nothing runs per link.

*One event queue.* Arrivals go into one heap ordered by ``(arrival time, link-direction id,
per-direction frame counter)`` — a total order that does not depend on which trio task
submitted first. :meth:`Network.advance` pops and processes, in that order, every arrival
strictly before a given time, and every endpoint call (``send``, ``poll``, ``broadcast``,
``up = ...``, reading the counters) first advances the queue to the current time. So the
queue is processed *lazily* but always in the same order and with each frame's own
timestamps (a forwarded flood starts at its arrival time, however late it is processed).
:meth:`Network.run` is the single trio task that drives it when someone is blocked in
``receive()``: it sleeps until just after the next arrival ``a`` (``math.nextafter(a, inf)``)
and processes everything up to and including ``a``; with no one waiting it sleeps, so a
tick-driven emulation costs no trio wake-ups per frame. At any instant ``t`` the firmware
acts first (its calls at ``t`` process only arrivals before ``t``) and the network layer
handles frames arriving at exactly ``t`` afterwards — the same outcome whatever order trio's
scheduler picks for tasks that are ready together.

*Receiving (the "ISR").* When a frame arrives, the receiving endpoint's network layer
handles it at once: a corrupted frame fails the CRC (``crc_rejected``); bytes that do not
decode are counted (``decode_errors``). A :class:`~cellnet.messages.Flood` is
duplicate-suppressed by ``(origin, seq)`` (``suppressed``); the first copy sets the cell's
``parent_port`` (the port it came in on) and ``hops``, is forwarded on every other port, and
its inner message is delivered to the application. An :class:`~cellnet.messages.Upcast`
(convergecast) is forwarded on ``parent_port`` towards the supervisor. Everything else is
delivered. Delivered messages wait in the port's receive buffer (``rx_buffer`` bytes, like
the microcontroller's small RAM buffer, counted in wire bytes) until the firmware takes them
with ``poll(before=t)`` (all arrivals strictly before ``t``, in arrival order) or
``receive()``; a frame arriving while its port's buffer cannot hold it is lost
(``overruns``). A message leaves the buffer when a ``poll``/``receive`` call takes it, at
the call's own time (each call first processes every arrival up to the current time), so
the overrun decisions depend only on the arrival times and on when the firmware polls.

*Performance shortcut.* A frame carries its message object along with its bytes; an
uncorrupted frame is handed over without re-decoding (the codec round trip is exact, which
the tests check). ``verify=True`` decodes every frame from its bytes instead.

*Crashed cells.* ``endpoint.up = False`` (the firmware's crash hook) drops everything the cell
has queued or buffered, forgets its flood state, and from then on every frame arriving at it
is lost (``receiver_down``) and it sends nothing; ``endpoint.up = True`` reboots it with a
clean network layer. ``Fault(kind="crash")`` records are exposed, not applied:
:meth:`Network.crash_schedule`.

*Counters* per link direction and in total: ``sent`` (frames accepted for transmission,
including forwarded floods), ``delivered`` (frames that reached the receiver's network layer
intact and, if for the application, fitted its buffer), ``dropped`` (lost to ``drop`` /
``link_down`` faults or a sender crash), ``duplicated`` (extra copies), ``corrupted``,
``crc_rejected``, ``overruns``, plus ``queue_full``, ``decode_errors``, ``receiver_down``,
``suppressed`` (flood duplicates, also counted delivered) and ``no_route`` (upcast with no
parent). Every frame is accounted for: ``sent + duplicated = dropped + delivered +
crc_rejected + overruns + decode_errors + receiver_down + in_flight`` (see
:meth:`Network.in_flight`).
"""

from __future__ import annotations

import heapq
import math
import numbers
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

import trio

from .codec import MessageError, decode, encode, encode_wrapper
from .errors import FrameError
from .faults import Cut, Fault, LinkFaults, corrupt_wire
from .flooding import FloodFilter
from .framing import frame, unframe
from .messages import GATEWAY, SUPERVISOR, Flood, Message, Port, Upcast
from .streams import rng
from .topology import Topology

__all__ = [
    "COUNTER_NAMES",
    "EXTRA_COUNTER_NAMES",
    "CellEndpoint",
    "Delivery",
    "Network",
    "SupervisorEndpoint",
]

COUNTER_NAMES = (
    "sent",
    "delivered",
    "dropped",
    "duplicated",
    "corrupted",
    "crc_rejected",
    "overruns",
)
EXTRA_COUNTER_NAMES = ("queue_full", "decode_errors", "receiver_down", "suppressed", "no_route")
_ALL_COUNTERS = COUNTER_NAMES + EXTRA_COUNTER_NAMES
_INF = math.inf
_CACHE_MAX = 4096  # entries of each encoding cache before it is cleared


class Delivery(NamedTuple):
    """A message handed to an endpoint: arrival time ``t`` (end of its last byte), the port it
    came in on (``GATEWAY`` for the gateway link; ``None`` at the supervisor), the message,
    and for broadcasts/convergecasts the ``origin`` and the ``hops`` it travelled."""

    t: float
    port: Any
    msg: Message
    origin: int | None = None
    hops: int | None = None


class _Dir:
    """One link direction (sans-io timing state + counters)."""

    __slots__ = (
        "baud",
        "busy_until",
        "c",
        "dst",
        "dst_port",
        "faults",
        "frames",
        "id",
        "name",
        "queue_limit",
        "src",
        "src_port",
        "waiting",
    )

    def __init__(self, id_, name, src, src_port, dst, dst_port, baud, queue_limit):
        self.id = id_
        self.name = name
        self.src = src
        self.src_port = src_port
        self.dst = dst
        self.dst_port = dst_port
        self.baud = float(baud)
        self.queue_limit = queue_limit
        self.busy_until = -_INF
        self.waiting: deque[float] = deque()  # start times of frames not yet started
        self.frames = 0  # per-direction frame counter (the heap's third key)
        self.c = dict.fromkeys(_ALL_COUNTERS, 0)
        self.faults: LinkFaults | None = None


class _Frame:
    __slots__ = ("cancelled", "corrupt", "dir", "lost", "msg", "nbytes", "seq", "start", "wire")

    def __init__(self, d, seq, wire, msg, nbytes, start, corrupt, lost=""):
        self.dir = d
        self.seq = seq
        self.wire = wire
        self.msg = msg
        self.nbytes = nbytes
        self.start = start
        self.corrupt = corrupt
        self.cancelled = False
        self.lost = lost  # non-empty: a frame lost on the way, queued only to be logged


class _Endpoint:
    # __slots__ throughout: one allocation per endpoint, so the idle poll of 10,000 cells
    # per tick touches one small object per cell (cache footprint), not object + dict.
    __slots__ = ("_flood_outs", "_inbox", "_net", "_out", "_ready", "_waiter")

    def __init__(self, net: Network) -> None:
        self._net = net
        self._inbox: deque[tuple[Delivery, int]] = deque()
        self._ready: deque[Any] = deque()
        self._waiter: trio.Event | None = None
        self._out: dict[Any, _Dir] = {}
        self._flood_outs: dict[Any, list[_Dir]] = {}  # in-port -> directions a flood goes on

    def _push_inbox(self, d: _Dir, item: Delivery, nbytes: int) -> None:
        self._inbox.append((item, nbytes))
        d.c["delivered"] += 1
        w = self._waiter
        if w is not None:
            self._waiter = None
            self._net._n_waiters -= 1
            w.set()

    def _take(self, before: float) -> list[Delivery]:
        net = self._net
        now = net._now()
        until = before if before <= now else now
        # Process every arrival up to now (not just up to ``before``) before consuming, so
        # the buffer state an arrival sees never depends on which task called first.
        net._advance(now)
        inbox = self._inbox
        out = []
        while inbox and inbox[0][0].t < until:
            item, nbytes = inbox.popleft()
            self._release(item.port, nbytes)
            out.append(item)
        return out

    def _release(self, port: Any, nbytes: int) -> None:
        pass

    async def _receive_one(self) -> Delivery:
        while True:
            if self._ready:
                return self._ready.popleft()
            self._ready.extend(self._take(trio.current_time()))
            if self._ready:
                continue
            self._waiter = ev = trio.Event()
            net = self._net
            net._n_waiters += 1
            net._wake_run()
            try:
                await ev.wait()
            finally:
                if self._waiter is ev:  # cancelled while waiting
                    self._waiter = None
                    net._n_waiters -= 1


class CellEndpoint(_Endpoint):
    """One cell's network interface (its four UARTs and its network layer).

    ``cell`` is the cell's index in the topology, ``ports`` its own ports that have a link
    (plus nothing for the gateway link: see ``is_gateway``). ``parent_port`` / ``hops`` are
    learned from the last new flood (``GATEWAY`` / 1 for the gateway cell; ``None`` before the
    first flood or after a reboot). ``up`` is the crash hook."""

    __slots__ = (
        "_filter",
        "_occ",
        "_rx_capacity",
        "_up",
        "cell",
        "hops",
        "is_gateway",
        "parent_port",
        "ports",
    )

    def __init__(self, net: Network, cell: int, ports: tuple[Port, ...], rx_buffer: int):
        super().__init__(net)
        self.cell = cell
        self.ports = ports
        self.is_gateway = False
        self.parent_port: Any = None
        self.hops: int | None = None
        self._up = True
        self._filter = FloodFilter()
        self._rx_capacity = rx_buffer
        self._occ: dict[Any, int] = {}

    def __repr__(self) -> str:
        return f"<CellEndpoint cell={self.cell} ports={[p.name for p in self.ports]}>"

    # -- crash hook -------------------------------------------------------------------
    @property
    def up(self) -> bool:
        """False while the cell is crashed: it sends nothing and drops everything arriving.
        Setting it False crashes the cell (queued frames, buffered messages and flood state
        are lost); setting it True reboots it with a clean network layer."""
        return self._up

    @up.setter
    def up(self, value: bool) -> None:
        if not isinstance(value, bool):
            raise ValueError(f"up must be a bool, got {value!r}")
        if value != self._up:
            self._net._set_up(self, value)

    # -- sending ----------------------------------------------------------------------
    def _check_port(self, port: Any) -> Any:
        if type(port) is Port:  # the common case: already a Port (Port(port) is port)
            return port
        if port == GATEWAY and isinstance(port, int) and not isinstance(port, bool):
            if not self.is_gateway:
                raise ValueError(f"port GATEWAY: cell {self.cell} is not the gateway cell")
            return GATEWAY
        if isinstance(port, bool) or not isinstance(port, numbers.Integral) or not 0 <= port <= 3:
            raise ValueError(f"port must be a Port (0..3) or GATEWAY, got {port!r}")
        return Port(port)

    def send(self, port: Any, msg: Message) -> bool:
        """Queue ``msg`` on own ``port`` (non-blocking). False if the cell is down or the
        port's sender queue is full (counted ``queue_full``). A port without a link accepts
        the frame and the bytes go nowhere (True)."""
        port = self._check_port(port)
        if not isinstance(msg, Message) or isinstance(msg, (Flood, Upcast)):
            raise ValueError(f"msg must be an application message, got {type(msg).__name__}")
        return self._send_frame(port, lambda: self._net._framed(msg), msg)

    def tx_pending(self, port: Any) -> int:
        """Frames queued on own ``port`` whose transmission has not started yet (the level
        of a UART driver's transmit queue; the frame on the line is not counted). 0 for a
        port without a link or while the cell is down."""
        port = self._check_port(port)
        d = self._out.get(port)
        if d is None or not self._up:
            return 0
        return len(self._net._waiting(d, self._net._now()))

    def send_raw(self, port: Any, payload: bytes) -> bool:
        """Send arbitrary payload bytes in a good frame (for testing receivers)."""
        port = self._check_port(port)
        return self._send_frame(port, lambda: frame(payload), None)

    def _send_frame(self, port, make_wire, msg) -> bool:
        """The common tail of :meth:`send` and :meth:`send_raw`: catch the network up to now,
        then queue the frame ``make_wire()`` on ``port`` (built only if it goes somewhere)."""
        if not self._up:
            return False
        d = self._out.get(port)
        net = self._net
        now = net._now()
        net._advance(now)
        if d is None:
            return True
        if not net._admit(d, now):  # refused before the frame is built
            return False
        return net._enqueue(d, now, make_wire(), msg)

    def send_up(self, msg: Message) -> bool:
        """Convergecast ``msg`` to the supervisor along the flood tree (via ``parent_port``).
        False if down, if no flood has been heard yet (counted ``no_route`` on no link), or
        if the parent port's queue is full."""
        if not isinstance(msg, Message) or isinstance(msg, (Flood, Upcast)):
            raise ValueError(f"msg must be an application message, got {type(msg).__name__}")
        if not self._up:
            return False
        net = self._net
        now = net._now()
        net._advance(now)
        d = self._out.get(self.parent_port) if self.parent_port is not None else None
        if d is None:
            net._no_route += 1
            return False
        up = Upcast(self.cell, 0, msg)
        return net._submit(d, now, frame(encode_wrapper(up, net._encoded(msg))), up)

    # -- receiving --------------------------------------------------------------------
    def poll(self, before: float) -> list[tuple[Any, Message]]:
        """``[(port, msg), ...]`` that arrived strictly before ``before``, in arrival order
        (``before`` is clamped to the current time).

        O(1) when nothing can be there (the idle common case of a tick-driven cell): an empty
        receive buffer and no frame in flight arriving before ``before`` means no message
        to return, whatever the clock says; arrivals in ``[before, now)``, if any, are left
        to the next call — their processing order and outcome (buffer occupancy changes only
        when this endpoint takes messages) are the same either way.
        """
        if not self._inbox:
            heap = self._net._heap
            if not heap or heap[0][0] >= before:
                return []
        return [(d.port, d.msg) for d in self._take(before)]

    def poll_deliveries(self, before: float) -> list[Delivery]:
        """Like :meth:`poll`, as :class:`Delivery` records (with arrival times)."""
        return self._take(before)

    async def receive(self) -> tuple[Any, Message]:
        """Wait for the next message: ``(port, msg)``."""
        d = await self._receive_one()
        return d.port, d.msg

    async def receive_delivery(self) -> Delivery:
        return await self._receive_one()

    def _release(self, port: Any, nbytes: int) -> None:
        self._occ[port] -= nbytes

    # -- network layer ("ISR") -------------------------------------------------------
    def _deliver_app(self, d: _Dir, t: float, port: Any, msg: Message, nbytes: int, origin, hops):
        occ = self._occ.get(port, 0)
        if occ + nbytes > self._rx_capacity:
            d.c["overruns"] += 1
            return "O"
        self._occ[port] = occ + nbytes
        self._push_inbox(d, Delivery(t, port, msg, origin, hops), nbytes)
        return "D"

    def _on_frame(self, d: _Dir, t: float, msg: Message, nbytes: int) -> str:
        port = d.dst_port
        net = self._net
        tp = type(msg)
        if tp is Flood:
            if not self._filter.is_new(msg.origin, msg.seq):
                d.c["delivered"] += 1
                d.c["suppressed"] += 1
                return "S"
            self.parent_port = port
            self.hops = msg.hops + 1
            ent = net._flood_forward(msg)
            fwd = ent[1]
            outs = self._flood_outs.get(port)
            if outs is None:  # every link but the one it came in on (and the gateway's)
                outs = [o for p, o in self._out.items() if p != port and p != GATEWAY]
                self._flood_outs[port] = outs
            if outs:
                wire = ent[2]
                if wire is None:
                    wire = ent[2] = frame(encode_wrapper(fwd, net._encoded(fwd.inner)))
                for out in outs:
                    net._submit(out, t, wire, fwd)
            return self._deliver_app(d, t, port, msg.inner, nbytes, msg.origin, self.hops)
        if tp is Upcast:
            out = self._out.get(self.parent_port) if self.parent_port is not None else None
            d.c["delivered"] += 1
            if out is None:
                d.c["no_route"] += 1
                return "N"
            if msg.hops < 0xFFFF:  # fields of a received (validated) Upcast
                up = Upcast._trusted(msg.origin, msg.hops + 1, msg.inner)
            else:
                up = Upcast(msg.origin, msg.hops + 1, msg.inner)  # raises: hops out of range
            net._submit(out, t, frame(encode_wrapper(up, net._encoded(msg.inner))), up)
            return "D"
        return self._deliver_app(d, t, port, msg, nbytes, None, None)

    def _reset(self) -> None:
        self._inbox.clear()
        self._ready.clear()
        self._occ = {}
        self._filter.clear()
        self.parent_port = None
        self.hops = None


class SupervisorEndpoint(_Endpoint):
    """The supervisor PC's end of the gateway link."""

    __slots__ = ("_up", "next_seq")

    def __init__(self, net: Network) -> None:
        super().__init__(net)
        self._up = True  # the PC never crashes (the network reads _up of any receiver)
        self.next_seq = 0

    @property
    def up(self) -> bool:
        return self._up

    def broadcast(self, msg: Message) -> bool:
        """Flood ``msg`` to every reachable cell (origin ``SUPERVISOR``, next sequence number).
        False if the gateway link's sender queue is full."""
        if not isinstance(msg, Message) or isinstance(msg, (Flood, Upcast)):
            raise ValueError(f"msg must be an application message, got {type(msg).__name__}")
        net = self._net
        now = net._now()
        net._advance(now)
        fl = Flood(SUPERVISOR, self.next_seq, 0, msg)
        self.next_seq = (self.next_seq + 1) & 0xFFFFFFFF
        return net._submit(self._out[GATEWAY], now, frame(encode(fl)), fl)

    def send(self, msg: Message) -> bool:
        """Send ``msg`` to the gateway cell only (it receives it on port ``GATEWAY``)."""
        if not isinstance(msg, Message) or isinstance(msg, (Flood, Upcast)):
            raise ValueError(f"msg must be an application message, got {type(msg).__name__}")
        net = self._net
        now = net._now()
        net._advance(now)
        return net._submit(self._out[GATEWAY], now, frame(encode(msg)), msg)

    def poll(self, before: float) -> list[Message]:
        """Messages (reports) that arrived strictly before ``before``, in arrival order."""
        return [d.msg for d in self._take(before)]

    def poll_deliveries(self, before: float) -> list[Delivery]:
        """Like :meth:`poll`, as :class:`Delivery` records (``origin`` = the sending cell)."""
        return self._take(before)

    async def receive(self) -> Message:
        return (await self._receive_one()).msg

    async def receive_delivery(self) -> Delivery:
        return await self._receive_one()

    def _on_frame(self, d: _Dir, t: float, msg: Message, nbytes: int) -> str:
        if type(msg) is Upcast or type(msg) is Flood:
            item = Delivery(t, None, msg.inner, msg.origin, msg.hops + 1)
        else:
            item = Delivery(t, None, msg, d.src.cell, 1)
        self._push_inbox(d, item, nbytes)
        return "D"


def _pos_int(name: str, v: Any, lo: int = 1) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < lo:
        raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
    return int(v)


def _baud(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (0 < float(v) < _INF):
        raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    return float(v)


class Network:
    """The whole emulated network of a :class:`~cellnet.topology.Topology`.

    ``baud``: cell-to-cell line rate (bit/s, 8N1); ``gateway``: the (row, col) of the cell the
    supervisor is wired to (default: cell 0); ``gateway_baud``: its line rate (default
    ``baud``); ``faults``: :class:`~cellnet.faults.Fault` records (or dicts); ``seed``: the
    scenario seed for every random stream; ``queue_frames``: sender queue bound (frames not
    yet started, per link direction); ``rx_buffer``: receive buffer per port (bytes);
    ``clock``: a zero-argument function giving the current time (default
    ``trio.current_time``; pass your own to drive the network sans-io with
    :meth:`advance`); ``verify``: decode every frame from its bytes; ``log``: record every
    arrival in :attr:`delivery_log` as ``(t, direction id, frame counter, outcome)``."""

    def __init__(
        self,
        topology: Topology,
        baud: float = 9600.0,
        faults: Iterable[Fault | dict] = (),
        seed: int = 0,
        gateway: tuple[int, int] | None = None,
        gateway_baud: float | None = None,
        queue_frames: int = 8,
        rx_buffer: int = 256,
        clock: Callable[[], float] | None = None,
        verify: bool = False,
        log: bool = False,
    ) -> None:
        if not isinstance(topology, Topology):
            raise ValueError(f"topology must be a cellnet.Topology, got {type(topology).__name__}")
        if topology.n_cells == 0:
            raise ValueError("topology must have at least one cell")
        self.topology = topology
        self.baud = _baud("baud", baud)
        self.gateway_baud = (
            self.baud if gateway_baud is None else _baud("gateway_baud", gateway_baud)
        )
        rng(seed, "check")  # validates seed
        self.seed = int(seed)
        self.queue_frames = _pos_int("queue_frames", queue_frames)
        self.rx_buffer = _pos_int("rx_buffer", rx_buffer)
        if clock is not None and not callable(clock):
            raise ValueError("clock must be a zero-argument callable or None")
        self._clock = clock
        self.verify = bool(verify)
        self.delivery_log: list[tuple[float, int, int, str]] | None = [] if log else None
        if gateway is None:
            gw = 0
        else:
            try:
                r, c = gateway
            except (TypeError, ValueError):
                raise ValueError(f"gateway must be a (row, col) pair, got {gateway!r}") from None
            gw = topology.cell_at(r, c)
            if gw is None:
                raise ValueError(f"gateway: there is no cell at (row, col) = ({r}, {c})")
        self.gateway_cell = gw

        self._heap: list[tuple[float, int, int, _Frame]] = []
        self._next_event = _INF
        self._kick: trio.Event | None = None
        self._n_waiters = 0
        self._running = False
        self._no_route = 0
        self._last_time = -_INF
        self._in_flight_lost = 0
        # Encoding caches (performance only; bounded, never change bytes or order):
        # message (held, so its id stays unique) -> its msgpack bytes / its frame, and
        # (origin, seq, hops) of a forwarded flood -> [inner, Flood, wire bytes or None]:
        # every cell at the same hop distance forwards the same bytes.
        self._inner_bytes: dict[int, tuple[Message, bytes]] = {}
        self._fwd_cache: dict[tuple[int, int, int], list] = {}
        self._wire_cache: dict[int, tuple[Message, bytes]] = {}

        self._endpoints = [
            CellEndpoint(self, i, topology.ports(i), self.rx_buffer)
            for i in range(topology.n_cells)
        ]
        self._supervisor = SupervisorEndpoint(self)
        self._dirs: list[_Dir] = []
        self._link_dirs: dict[int, tuple[_Dir, _Dir]] = {}
        for link in topology.links:
            ea, eb = self._endpoints[link.a], self._endpoints[link.b]
            ab = self._new_dir(
                topology.direction_name(link.a, link.port_a),
                ea,
                link.port_a,
                eb,
                link.port_b,
                self.baud,
            )
            ba = self._new_dir(
                topology.direction_name(link.b, link.port_b),
                eb,
                link.port_b,
                ea,
                link.port_a,
                self.baud,
            )
            self._link_dirs[link.id] = (ab, ba)
        gwe = self._endpoints[gw]
        gwe.is_gateway = True
        down = self._new_dir(
            "gateway:down", self._supervisor, None, gwe, GATEWAY, self.gateway_baud
        )
        up = self._new_dir("gateway:up", gwe, GATEWAY, self._supervisor, None, self.gateway_baud)
        self._gateway_dirs = (down, up)

        self.faults: tuple[Fault, ...] = tuple(
            f if isinstance(f, Fault) else Fault.from_dict(f) for f in faults
        )
        per_dir: dict[int, list] = {}
        self._crash: list[tuple[float, int, bool]] = []
        for i, f in enumerate(self.faults):
            if f.kind == "crash":
                for j, (r, c) in enumerate(f.cells):
                    cell = topology.cell_at(r, c)
                    if cell is None:
                        raise ValueError(f"faults[{i}].cells[{j}]: no cell at ({r}, {c})")
                    self._crash.append((f.start, cell, False))
                    if f.end < _INF:
                        self._crash.append((f.end, cell, True))
                continue
            for d in self._select(i, f):
                per_dir.setdefault(d.id, []).append((f, rng(self.seed, f"fault:{i}:{d.name}")))
        for did, entries in per_dir.items():
            self._dirs[did].faults = LinkFaults(entries)
        self._crash.sort(key=lambda e: (e[0], e[1], e[2]))

    def _new_dir(self, name, src, src_port, dst, dst_port, baud) -> _Dir:
        d = _Dir(len(self._dirs), name, src, src_port, dst, dst_port, baud, self.queue_frames)
        self._dirs.append(d)
        src._out[src_port if src_port is not None else GATEWAY] = d
        return d

    def _select(self, i: int, f: Fault) -> list[_Dir]:
        spec = f.links
        topo = self.topology
        if spec == "all":
            return list(self._dirs)
        if spec == "gateway":
            return list(self._gateway_dirs)
        out: list[_Dir] = []
        if isinstance(spec, Cut):
            for link in topo.links:
                if spec.cuts(topo.indices[link.a], topo.indices[link.b]):
                    out.extend(self._link_dirs[link.id])
            return out
        for j, (p0, p1) in enumerate(spec):
            a, b = topo.cell_at(*p0), topo.cell_at(*p1)
            if a is None or b is None:
                missing = p0 if a is None else p1
                raise ValueError(f"faults[{i}].links[{j}]: no cell at {list(missing)}")
            link = topo.link_between(a, b)
            if link is None:
                raise ValueError(
                    f"faults[{i}].links[{j}]: cells {list(p0)} and {list(p1)} are not neighbours"
                )
            for d in self._link_dirs[link.id]:
                if d not in out:
                    out.append(d)
        return out

    # -- public accessors ---------------------------------------------------------------
    def endpoint(self, cell: int) -> CellEndpoint:
        if isinstance(cell, bool) or not isinstance(cell, numbers.Integral):
            raise ValueError(f"cell must be an int, got {cell!r}")
        if not 0 <= cell < len(self._endpoints):
            raise ValueError(f"cell must be in [0, {len(self._endpoints) - 1}], got {cell}")
        return self._endpoints[cell]

    @property
    def endpoints(self) -> tuple[CellEndpoint, ...]:
        return tuple(self._endpoints)

    @property
    def supervisor(self) -> SupervisorEndpoint:
        return self._supervisor

    @property
    def direction_names(self) -> tuple[str, ...]:
        """Names of all link directions, indexed by direction id."""
        return tuple(d.name for d in self._dirs)

    def direction_id(self, cell: int, port: Any) -> int:
        """The id of the link direction leaving ``cell`` through own ``port`` (or GATEWAY)."""
        return self.endpoint(cell)._out[port].id

    @property
    def counters(self) -> dict[str, int]:
        """Totals over all link directions (the seven DESIGN.md names first, then extras)."""
        self._advance(self._now())
        tot = dict.fromkeys(_ALL_COUNTERS, 0)
        for d in self._dirs:
            for k, v in d.c.items():
                tot[k] += v
        tot["no_route"] += self._no_route
        return tot

    @property
    def link_counters(self) -> dict[str, dict[str, int]]:
        """``{direction name: {counter: value}}`` for every link direction."""
        self._advance(self._now())
        return {d.name: dict(d.c) for d in self._dirs}

    def in_flight(self) -> int:
        """Frame copies still on the wire (not yet arrived)."""
        self._advance(self._now())
        return sum(1 for e in self._heap if not (e[3].cancelled or e[3].lost))

    def crash_schedule(self) -> list[tuple[float, int, bool]]:
        """``(t, cell, up)`` from the ``crash`` faults, sorted: the firmware sets
        ``endpoint(cell).up = up`` at time ``t``."""
        return list(self._crash)

    # -- time --------------------------------------------------------------------------
    def _now(self) -> float:
        if self._clock is not None:
            return self._clock()
        # outside trio.run (e.g. inspecting after the run) time stays where it was
        try:
            self._last_time = trio.current_time()
        except RuntimeError:  # not contextlib.suppress: this runs per endpoint call
            return self._last_time
        return self._last_time

    def advance(self, until: float) -> None:
        """Process every arrival strictly before ``until`` (sans-io driving)."""
        self._advance(float(until))

    def _advance(self, until: float) -> None:
        heap = self._heap
        pop = heapq.heappop
        while heap and heap[0][0] < until:
            t, _, _, fr = pop(heap)
            if not fr.cancelled:
                self._arrive(fr, t)

    async def run(self) -> None:
        """The single task that moves every frame; run it in the emulation's nursery (it
        runs until cancelled)."""
        if self._running:
            raise RuntimeError("Network.run() is already running")
        self._running = True
        try:
            while True:
                self._advance(trio.current_time())
                heap = self._heap
                # Lazy: every endpoint call first processes all arrivals before its own
                # time, so only a task blocked in receive() needs the network to wake.
                nxt = heap[0][0] if (heap and self._n_waiters) else _INF
                self._next_event = nxt
                self._kick = ev = trio.Event()
                with trio.move_on_at(math.nextafter(nxt, _INF) if nxt < _INF else _INF):
                    await ev.wait()
        finally:
            self._running = False
            self._kick = None
            self._next_event = _INF

    # -- encoding caches ----------------------------------------------------------------
    def _encoded(self, msg: Message) -> bytes:
        """``encode(msg)``, cached by identity for messages that travel several hops."""
        cache = self._inner_bytes
        ent = cache.get(id(msg))
        if ent is not None and ent[0] is msg:
            return ent[1]
        b = encode(msg)
        if len(cache) >= _CACHE_MAX:
            cache.clear()
        cache[id(msg)] = (msg, b)
        return b

    def _framed(self, msg: Message) -> bytes:
        """``frame(encode(msg))``, cached by identity: a relayed message object (e.g. a
        localisation result passed on hop by hop) is sent again and again unchanged."""
        cache = self._wire_cache
        ent = cache.get(id(msg))
        if ent is not None and ent[0] is msg:
            return ent[1]
        w = frame(encode(msg))
        if len(cache) >= _CACHE_MAX:
            cache.clear()
        cache[id(msg)] = (msg, w)
        return w

    def _flood_forward(self, msg: Flood) -> list:
        """``[inner, Flood(origin, seq, hops + 1, inner), wire or None]`` for a received
        flood ``msg``, shared by every cell forwarding the same copy at the same hop count."""
        key = (msg.origin, msg.seq, msg.hops + 1)
        cache = self._fwd_cache
        ent = cache.get(key)
        inner = msg.inner
        if ent is None or ent[0] is not inner:
            if msg.hops < 0xFFFF:  # fields of a received (validated) Flood
                fwd = Flood._trusted(msg.origin, msg.seq, msg.hops + 1, inner)
            else:
                fwd = Flood(msg.origin, msg.seq, msg.hops + 1, inner)  # raises: hops range
            ent = [inner, fwd, None]
            if len(cache) >= _CACHE_MAX:
                cache.clear()
            cache[key] = ent
        return ent

    # -- the link model -----------------------------------------------------------------
    def _admit(self, d: _Dir, t: float) -> bool:
        """Has direction ``d``'s sender queue room for one more frame at ``t``? (frames
        whose transmission has started by ``t`` have left it); counts ``queue_full`` if not."""
        if len(self._waiting(d, t)) >= d.queue_limit:
            d.c["queue_full"] += 1
            return False
        return True

    @staticmethod
    def _waiting(d: _Dir, t: float) -> deque[float]:
        """Direction ``d``'s sender queue at ``t``: the start times of its frames that have
        not started by then (those that have are dropped from the front)."""
        waiting = d.waiting
        while waiting and waiting[0] <= t:
            waiting.popleft()
        return waiting

    def _submit(self, d: _Dir, t: float, wire: bytes, msg: Message | None) -> bool:
        """Queue ``wire`` on direction ``d`` at ``t`` if its sender queue has room."""
        if not self._admit(d, t):
            return False
        return self._enqueue(d, t, wire, msg)

    def _enqueue(self, d: _Dir, t: float, wire: bytes, msg: Message | None) -> bool:
        """:meth:`_submit` once :meth:`_admit` has said yes (serialise, faults, arrival)."""
        waiting = d.waiting
        n = len(wire)
        start = d.busy_until if d.busy_until > t else t
        end = start + 10.0 * n / d.baud
        d.c["sent"] += 1
        waiting.append(start)
        seq = d.frames
        d.frames += 1
        faults = d.faults
        if not faults:  # the common case, _push inlined
            d.busy_until = end
            heapq.heappush(self._heap, (end, d.id, seq, _Frame(d, seq, wire, msg, n, start, False)))
            if end < self._next_event and self._n_waiters:
                self._wake_run()
            return True
        copies = faults.decide(start, end)
        if copies is None:
            d.busy_until = end
            d.c["dropped"] += 1
            if self.delivery_log is not None:  # log it in event order, at its arrival time
                fr = _Frame(d, seq, wire, msg, n, start, False, faults.last_reason)
                heapq.heappush(self._heap, (end, d.id, seq, fr))
            return True
        tx = end - start
        for k, (extra, corruption) in enumerate(copies):
            if k:
                seq = d.frames
                d.frames += 1
                d.c["duplicated"] += 1
                end = end + tx
                start = start + tx
            w = wire
            if corruption is not None:
                w = corrupt_wire(wire, corruption)
                d.c["corrupted"] += 1
            self._push(end + extra, d, _Frame(d, seq, w, msg, n, start, corruption is not None))
        d.busy_until = end
        return True

    def _push(self, arrival: float, d: _Dir, fr: _Frame) -> None:
        heapq.heappush(self._heap, (arrival, d.id, fr.seq, fr))
        if arrival < self._next_event and self._n_waiters:
            self._wake_run()

    def _wake_run(self) -> None:
        if self._kick is not None:
            self._kick.set()
            self._next_event = -_INF

    def _arrive(self, fr: _Frame, t: float) -> None:
        d = fr.dir
        if fr.lost:
            self.delivery_log.append((t, d.id, fr.seq, fr.lost))
            return
        dst = d.dst
        if not dst._up:
            d.c["receiver_down"] += 1
            outcome = "R"
        else:
            msg = fr.msg
            outcome = ""
            if fr.corrupt or msg is None or self.verify:
                try:
                    payload = unframe(fr.wire)
                except FrameError:
                    d.c["crc_rejected"] += 1
                    outcome = "C"
                else:
                    try:
                        msg = decode(payload)
                    except MessageError:
                        d.c["decode_errors"] += 1
                        outcome = "X"
            if not outcome:
                outcome = dst._on_frame(d, t, msg, fr.nbytes)
        if self.delivery_log is not None:
            self.delivery_log.append((t, d.id, fr.seq, outcome))

    def _set_up(self, ep: CellEndpoint, value: bool) -> None:
        now = self._now()
        self._advance(now)
        if not value:
            outs = {d.id for d in ep._out.values()}
            ends: dict[int, float] = {}
            for _, did, _, fr in self._heap:
                if did in outs and not (fr.cancelled or fr.lost):
                    if fr.start >= now:
                        fr.cancelled = True
                        fr.dir.c["dropped"] += 1
                    else:
                        ends[did] = max(
                            ends.get(did, -_INF), fr.start + 10.0 * fr.nbytes / fr.dir.baud
                        )
            for d in ep._out.values():
                d.waiting.clear()
                d.busy_until = min(d.busy_until, max(now, ends.get(d.id, now)))
            ep._reset()
        else:
            ep._reset()
        ep._up = value
