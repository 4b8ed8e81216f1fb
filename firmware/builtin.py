"""The built-in cell firmware: localisation, presence reports, fields from broadcasts, PI loops.

Theory of operation
-------------------
:class:`BuiltinFirmware` is written against the public :mod:`firmware.api` like any user
firmware. Per RTI tick the runtime delivers messages, then the raw presence edge, then the
tick handler:

* **Localisation** — a :class:`firmware.localisation.Localiser` turns ``LocAnnounce`` /
  ``LocAck`` / ``LocRequest`` from the neighbour ports and the supervisor's seed (a
  ``LocAnnounce`` on the ``GATEWAY`` port meaning "*you* are at coord with heading") into
  sends. Its results go to the supervisor by a *reliable* convergecast: a
  store-and-forward relay with per-hop acknowledgement (:class:`ResultRelay`). A result
  ``Report(kind=LOCALISATION)`` is sent to the neighbour on ``endpoint.parent_port`` (the
  flood tree; ``GATEWAY`` at the gateway), which acknowledges it on the same link
  (``counters[1] = LOC_RELAY_ACK``) and queues it towards its own parent; unacknowledged
  entries are re-sent with backoff (``loc_base_interval`` doubling to ``loc_max_interval``)
  along the *current* parent port (before the cell has heard any flood, along the port it
  was localised from: the localisation wave is itself a spanning tree rooted at the
  gateway). Under 30 % frame loss a plain ``send_up`` over h hops
  arrives with probability 0.7^h (4 % at 9 hops); hop-by-hop retransmission makes arrival
  certain as long as a path exists. Conflicts and presence changes use plain ``send_up``
  (best effort; the encodings are in :func:`parse_report`).
* **Presence** — the latched sensor bit must be stable for ``debounce_ticks`` ticks before
  a change counts; each debounced change is reported as ``Report(kind=PRESENCE)``.
* **Commands** — the latest ``Command`` per ``object_id`` is kept with its arrival time. The
  cell applies the fresh command (younger than ``command_timeout``) whose object CM is
  nearest to the cell (the object it is under, or about to be). Its wheel reference is the
  superposition (§4.2) of the uniform field (eq. 53, ``velocity`` = f/(μW) broadcast by the
  supervisor) and the rotational field selected by ``rot_mode``:
  ``computed_rotational(rel, rot_command, mu=1, weight=1, v_max)`` (eq. 59; rot_command =
  τ/(μW)) or ``kinematic_rotational(rel, rot_command, alpha=1)`` (eq. 65; rot_command =
  τ_d·α), evaluated with :mod:`firmware.fields` at ``rel = position − pose[:2]``, the cell's
  own position being ``spacing · (col, row)`` of its *localised* coordinate (paper §4: a cell
  needs only the broadcast and its own location). The world-frame reference is mapped into
  the cell's mounting frame through its learned heading ``h``: ``V_local = R(h)ᵀ V_world``.
  The reference is recomputed only when a command arrives or expires. No fresh command, or
  not localised ⇒ reference 0 (safe stop).
* **Wheels** — one :class:`firmware.pi.WheelPI` per wheel on the encoder difference per
  tick, writing the duty registers.

Supervisor-side helpers (the supervisor may import firmware; it then needs no knowledge of
these encodings): :func:`make_seed`, :func:`make_loc_poll`, :func:`parse_report`.
"""

from __future__ import annotations

import heapq
import math

from cellnet.messages import (
    GATEWAY,
    Command,
    LocAck,
    LocAnnounce,
    LocRequest,
    Port,
    Report,
    ReportKind,
    RotMode,
)

from . import fields
from .api import CellConfig, CellContext, CellFirmware
from .hal import encoder_delta
from .localisation import (
    LocalisationTracker,
    Localiser,
    ReportConflict,
    ReportResult,
    SendAck,
    SendAnnounce,
    SendRequest,
)
from .pi import WheelPI

__all__ = [
    "LOC_CONFLICT",
    "LOC_POLL_CELL",
    "LOC_RELAY_ACK",
    "LOC_RESULT",
    "BuiltinFirmware",
    "LocalisationDriver",
    "make_loc_poll",
    "make_seed",
    "parse_report",
]

#: ``Report.counters[1]`` of a LOCALISATION report: a result or a conflict.
LOC_RESULT = 0
LOC_CONFLICT = 1
#: ``Report.counters[1]`` of a hop-by-hop acknowledgement of a relayed result.
LOC_RELAY_ACK = 2
#: ``Report.cell`` of the supervisor's localisation poll (flooded to every cell).
LOC_POLL_CELL = 0xFFFFFFFF
_OFF = 1 << 31  # offset for signed values carried in u32 counters


def make_seed(coord, heading: int, epoch: int = 1) -> LocAnnounce:
    """The message the supervisor sends to the gateway cell (``SupervisorEndpoint.send``):
    "you are at ``coord`` (row, col) with heading ``heading``, localisation round ``epoch``"."""
    return LocAnnounce(coord=tuple(coord), heading=int(heading), port=Port.N, epoch=int(epoch))


def make_loc_poll(missing=(), epoch: int = 1, everyone: bool = False) -> Report:
    """The supervisor's localisation poll, to *broadcast*: cells listed in ``missing`` (at
    most 31 ids; or every cell with ``everyone=True``) re-send their result. A poll with
    nothing listed is harmless and builds the flood tree for the convergecast."""
    ids = tuple(int(c) for c in missing)[:31]
    return Report(
        cell=LOC_POLL_CELL,
        kind=ReportKind.LOCALISATION,
        present=bool(everyone),
        counters=(int(epoch), *ids),
    )


_KIND_LOC = int(ReportKind.LOCALISATION)


_ACKS: dict[int, tuple[Report, Report]] = {}  # id(result) -> (result, its ack)


def _relay_ack(msg: Report) -> Report:
    """The hop-by-hop acknowledgement of the relayed result ``msg``.

    Every field is taken from the received (validated) Report or is a constant in range:
    the same message as Report(cell=..., kind=LOCALISATION, coord=..., heading=...,
    counters=(epoch, LOC_RELAY_ACK)), without re-validating it. A result travels hop by
    hop as the same (immutable) object, so its ack is memoised by identity: every hop
    sends the same ack object, whose frame the network then encodes only once."""
    ent = _ACKS.get(id(msg))
    if ent is not None and ent[0] is msg:
        return ent[1]
    ack = Report._trusted(
        msg.cell, _KIND_LOC, False, msg.coord, msg.heading, (msg.counters[0], LOC_RELAY_ACK), 0.0
    )
    if len(_ACKS) >= 4096:
        _ACKS.clear()
    _ACKS[id(msg)] = (msg, ack)  # holds msg, so its id cannot be reused while cached
    return ack


def parse_report(msg: Report) -> dict:
    """Decode a cell's Report for the supervisor.

    Returns a dict with ``type`` one of ``"result"`` (cell, coord, heading, epoch),
    ``"conflict"`` (cell, port, claimed_coord, claimed_heading, own_coord, own_heading,
    epoch), ``"presence"`` (cell, present, coord or None, t) or ``"other"`` (the message).
    """
    if msg.kind == ReportKind.LOCALISATION and len(msg.counters) >= 2:
        epoch, flag = msg.counters[0], msg.counters[1]
        if flag == LOC_RESULT:
            return {
                "type": "result",
                "cell": msg.cell,
                "coord": msg.coord,
                "heading": msg.heading,
                "epoch": epoch,
                "t": msg.t,
            }
        if flag == LOC_CONFLICT and len(msg.counters) >= 7:
            _, _, port, ch, orow, ocol, oh = msg.counters[:7]
            return {
                "type": "conflict",
                "cell": msg.cell,
                "port": port if port < 4 else None,
                "claimed_coord": msg.coord,
                "claimed_heading": ch - 1,  # -1: unknown (an ack carries no heading)
                "own_coord": (orow - _OFF, ocol - _OFF),
                "own_heading": oh,
                "epoch": epoch,
                "t": msg.t,
            }
    if msg.kind == ReportKind.PRESENCE:
        localised = bool(msg.counters and msg.counters[0])
        return {
            "type": "presence",
            "cell": msg.cell,
            "present": msg.present,
            "coord": msg.coord if localised else None,
            "t": msg.t,
        }
    return {"type": "other", "message": msg}


class ResultRelay:
    """Store-and-forward relay of localisation results towards the supervisor (per-hop ARQ).

    ``pending``: reported cell -> [Report, due time, interval]; ``done``: cell -> the result
    last acknowledged upstream (statistics only). A result received again after it was
    acknowledged upstream is forwarded again: the flood tree can change while results are
    in flight, and a relay that had already passed a result on may now be *below* the cell
    it passed it to, so "already done" cannot be trusted (it would lose the result in a
    transient loop). Duplicates reaching the supervisor are harmless (idempotent tracker).

    :meth:`poll` sends the due entries in order of due time (then of submission) until the
    parent port's transmit queue refuses one (``ctx.send`` returns False): that entry and
    the ones after it stay due and are tried again at the next poll, without backoff — a
    full UART queue is local back-pressure, not a lost frame. An accepted entry is due
    again after its interval (doubling up to ``cap``) unless acknowledged first.

    Cost: the due times are kept in a heap of ``(due, order, cell)`` with lazy deletion
    (an item whose entry was acknowledged, replaced or rescheduled is dropped when it
    reaches the top), so a poll costs O(log n) per entry sent, not a scan of every pending
    entry — cells near the gateway hold hundreds while the results of a large array pour
    through them (tests/test_firmware_fastpaths.py checks it against a plain scan).
    """

    __slots__ = ("_heap", "_order", "base", "cap", "done", "forwarded", "pending", "refused")

    def __init__(self, base: float, cap: float) -> None:
        self.base = base
        self.cap = cap
        self.pending: dict[int, list] = {}
        self.done: dict[int, tuple] = {}
        self.forwarded = 0
        self.refused = 0  # sends refused by a full transmit queue (retried at the next poll)
        self._heap: list[tuple[float, int, int]] = []
        self._order = 0

    @staticmethod
    def key(msg: Report) -> tuple:
        return (msg.coord, msg.heading, msg.counters[0])

    def _schedule(self, cell: int, entry: list) -> None:
        # entry[3]: the order of its live heap item (an item with another order is stale)
        self._order += 1
        entry[3] = self._order
        heapq.heappush(self._heap, (entry[1], self._order, cell))

    def submit(self, msg: Report, now: float) -> None:
        k = self.key(msg)
        cur = self.pending.get(msg.cell)
        if cur is not None and self.key(cur[0]) == k:
            return
        entry = [msg, now, self.base, 0]
        self.pending[msg.cell] = entry
        self._schedule(msg.cell, entry)

    def ack(self, msg: Report) -> None:
        cur = self.pending.get(msg.cell)
        if cur is not None and self.key(cur[0]) == self.key(msg):
            del self.pending[msg.cell]
            self.done[msg.cell] = self.key(msg)
            if len(self._heap) > 4 * len(self.pending) + 64:  # mostly stale items: rebuild
                self._heap = [(e[1], e[3], c) for c, e in self.pending.items()]
                heapq.heapify(self._heap)

    def _top(self):
        """The live heap item with the earliest due time (stale items popped), or None."""
        heap = self._heap
        pending = self.pending
        while heap:
            _due, order, cell = heap[0]
            e = pending.get(cell)
            if e is not None and e[3] == order:
                return heap[0]
            heapq.heappop(heap)
        return None

    def next_due(self) -> float:
        top = self._top()
        return math.inf if top is None else top[0]

    def poll(self, ctx: CellContext, now: float, fallback=None) -> None:
        parent = getattr(ctx.endpoint, "parent_port", None) if ctx.endpoint is not None else None
        if parent is None:
            parent = fallback  # no flood tree yet: follow the localisation wave back
        if parent is None:
            return
        heap = self._heap
        while True:
            top = self._top()
            if top is None or top[0] > now:
                return
            entry = self.pending[top[2]]
            if not ctx.send(parent, entry[0]):
                self.refused += 1
                return  # the queue is full: this and every later entry stay due
            heapq.heappop(heap)
            self.forwarded += 1
            entry[1] = now + entry[2]
            entry[2] = min(self.cap, entry[2] * 2.0)
            self._schedule(top[2], entry)


_ROT_T = {  # R(h)^T as (c, s): local = (c*vx + s*vy, -s*vx + c*vy)
    0: (1, 0),
    1: (0, 1),
    2: (-1, 0),
    3: (0, -1),
}


class BuiltinFirmware(CellFirmware):
    """Localisation + presence reports + fields from the supervisor's Command + PI loops.

    Inspectable state: ``loc`` (the Localiser), ``reference_world`` / ``reference_local``
    (m/s), ``present`` (debounced), ``command`` (the Command in use or None),
    ``stats`` (counters).
    """

    def __init__(self, config: CellConfig) -> None:
        super().__init__(config)
        c = config
        self.pi = (
            WheelPI(
                c.kp, c.ki, c.rti_period, c.counts_per_metre, c.duty_max, c.pi_mode, c.anti_windup
            ),
            WheelPI(
                c.kp, c.ki, c.rti_period, c.counts_per_metre, c.duty_max, c.pi_mode, c.anti_windup
            ),
        )
        self.loc: Localiser | None = None
        self.relay = ResultRelay(c.loc_base_interval, c.loc_max_interval)
        self._relay_next = math.inf
        self.commands: dict[int, tuple[Command, float]] = {}
        self.command: Command | None = None
        self.reference_world = (0.0, 0.0)
        self.reference_local = (0.0, 0.0)
        self._ref_expires = math.inf
        self._loc_next: float | None = None
        self._px = self._py = 0  # encoder counters at the previous tick
        self.present = False
        self._raw = False
        self._stable = 0
        # Fast tick path (see on_tick): the next time anything but the wheel loops is due
        # (timers, debounce, command expiry; -inf = "recompute at the next tick"), the
        # 16-bit loops and their Q4 references, and the HAL register memory.
        self._due = -math.inf
        self._qx = self.pi[0].fixed
        self._qy = self.pi[1].fixed
        self._rqx = self._rqy = 0
        self._enc = self._duty = None
        self._off = 0
        self.stats = {"commands": 0, "stale_stops": 0, "presence_reports": 0, "bad_messages": 0}

    # --- handlers -------------------------------------------------------------------------
    def on_boot(self, ctx: CellContext) -> None:
        c = self.config
        self.loc = Localiser(
            ctx.ports,
            rebooted=ctx.reset_cause == "reboot",
            base_interval=c.loc_base_interval,
            max_interval=c.loc_max_interval,
            report_interval=c.report_interval,
            max_reports=c.max_reports,
            now=ctx.now,
        )
        self._loc_next = self.loc.next_deadline()
        hal = ctx.hal
        self._px, self._py = hal.encoder_counts
        self._raw = self.present = hal.presence
        self._stable = c.debounce_ticks
        self._due = -math.inf
        if self._qx is not None and hasattr(hal, "encoder_buffer"):  # a firmware.hal.Registers
            self._enc = hal.encoder_buffer
            self._duty = hal.duty_buffer
            self._off = hal.offset

    def on_message(self, ctx: CellContext, port, msg) -> None:
        loc = self.loc
        now = ctx.now
        self._due = -math.inf  # timers / reference may change: re-derive at the next tick
        if isinstance(msg, Command):
            self.stats["commands"] += 1
            self.commands[msg.object_id] = (msg, now)
            self._update_reference(now)
            return
        was = loc.coord, loc.heading
        if isinstance(msg, LocAnnounce):
            if port == GATEWAY:
                actions = loc.seed(msg.coord, msg.heading, msg.epoch, now)
            else:
                actions = loc.receive_announce(
                    port, msg.coord, msg.heading, msg.port, msg.epoch, now
                )
        elif isinstance(msg, LocAck):
            actions = loc.receive_ack(port, msg.coord, msg.epoch, now)
        elif isinstance(msg, LocRequest):
            actions = loc.receive_request(port, now)
        elif isinstance(msg, Report) and msg.cell == LOC_POLL_CELL and msg.counters:
            cells = None if msg.present else msg.counters[1:]
            actions = loc.receive_poll(msg.counters[0], cells, self.config.cell, now)
        elif (
            isinstance(msg, Report)
            and msg.kind == ReportKind.LOCALISATION
            and len(msg.counters) == 2
            and msg.counters[1] in (LOC_RESULT, LOC_RELAY_ACK)
        ):
            if msg.counters[1] == LOC_RELAY_ACK:
                self.relay.ack(msg)
            else:  # a result from a child: acknowledge on that link, queue it upwards
                ctx.send(port, _relay_ack(msg))
                self.relay.submit(msg, now)
                self.relay.poll(ctx, now, self._fallback_parent())
            self._relay_next = self.relay.next_due()
            return
        else:
            self.stats["bad_messages"] += 1
            return
        self._perform(ctx, actions)
        if (loc.coord, loc.heading) != was:
            self._update_reference(now)

    def on_sensor(self, ctx: CellContext, present: bool) -> None:
        self._raw = present
        self._stable = 0
        self._due = -math.inf

    def on_tick(self, ctx: CellContext) -> None:
        """RTI handler. Common path (nothing due): two 16-bit PI updates on the encoder
        differences, written straight into the duty registers — no allocation, no numpy."""
        if ctx.now >= self._due:
            self._housekeeping(ctx, ctx.now)
        enc = self._enc
        if enc is None:  # float PI mode, or a HAL test double: the generic register API
            self._wheels_generic(ctx)
            return
        i = self._off
        cx = enc[i]
        cy = enc[i + 1]
        dx = ((cx - self._px + 0x8000) & 0xFFFF) - 0x8000  # hal.encoder_delta, inlined
        dy = ((cy - self._py + 0x8000) & 0xFFFF) - 0x8000
        self._px = cx
        self._py = cy
        duty = self._duty
        qx = self._qx
        qy = self._qy
        if (
            dx == 0
            and dy == 0
            and self._rqx == 0
            and self._rqy == 0
            and qx.integrator == 0
            and qy.integrator == 0
            and not qx.saturated
            and not qy.saturated
            and qx._fast
            and qy._fast
        ):
            # an idle cell at rest (most of a large array): FixedPI.update(0, 0) with a zero
            # integrator is the identity on its state and returns duty 0 (e = p = inc = 0)
            duty[i] = 0
            duty[i + 1] = 0
            return
        # FixedPI output is within ±duty_max <= DUTY_MAX: no further saturation needed
        duty[i] = qx.update(self._rqx, dx)
        duty[i + 1] = qy.update(self._rqy, dy)

    def _wheels_generic(self, ctx: CellContext) -> None:
        cx, cy = ctx.hal.encoder_counts
        px, py = self._px, self._py
        self._px, self._py = cx, cy
        rx, ry = self.reference_local
        ctx.hal.set_duty(
            self.pi[0].update(rx, encoder_delta(cx, px)),
            self.pi[1].update(ry, encoder_delta(cy, py)),
        )

    def _housekeeping(self, ctx: CellContext, now: float) -> None:
        """Everything of the tick but the wheel loops; then the time it is next due."""
        # localisation timers
        if self._loc_next is not None and now >= self._loc_next:
            self._perform(ctx, self.loc.poll(now))
        if now >= self._relay_next:
            self.relay.poll(ctx, now, self._fallback_parent())
            self._relay_next = self.relay.next_due()
        # presence debounce
        if self._stable < self.config.debounce_ticks:
            self._stable += 1
            if self._stable == self.config.debounce_ticks and self._raw != self.present:
                self.present = self._raw
                self._report_presence(ctx)
        # stale command -> safe stop / next command
        if now >= self._ref_expires:
            self._update_reference(now)
        due = self._relay_next
        if self._loc_next is not None and self._loc_next < due:
            due = self._loc_next
        if self._ref_expires < due:
            due = self._ref_expires
        if self._stable < self.config.debounce_ticks:
            due = -math.inf
        self._due = due

    # --- internals ------------------------------------------------------------------------
    def _perform(self, ctx: CellContext, actions) -> None:
        cell = self.config.cell
        for a in actions:
            if isinstance(a, SendAnnounce):
                ctx.send(a.port, LocAnnounce(a.coord, a.heading, Port(a.port), a.epoch))
            elif isinstance(a, SendAck):
                ctx.send(a.port, LocAck(a.coord, Port(a.port), a.epoch))
            elif isinstance(a, SendRequest):
                ctx.send(a.port, LocRequest(0))
            elif isinstance(a, ReportResult):
                rep = Report(
                    cell=cell,
                    kind=ReportKind.LOCALISATION,
                    coord=a.coord,
                    heading=a.heading,
                    counters=(a.epoch, LOC_RESULT),
                    t=ctx.now,
                )
                self.relay.submit(rep, ctx.now)
                self.relay.poll(ctx, ctx.now, self._fallback_parent())
                self._relay_next = self.relay.next_due()
            elif isinstance(a, ReportConflict):
                port = 4 if a.port is None or a.port < 0 else a.port
                ctx.send_up(
                    Report(
                        cell=cell,
                        kind=ReportKind.LOCALISATION,
                        coord=a.claimed_coord,
                        heading=max(0, a.claimed_heading),
                        counters=(
                            a.epoch,
                            LOC_CONFLICT,
                            port,
                            a.claimed_heading + 1,
                            a.own_coord[0] + _OFF,
                            a.own_coord[1] + _OFF,
                            a.own_heading,
                        ),
                        t=ctx.now,
                    )
                )
        self._loc_next = self.loc.next_deadline()

    def _fallback_parent(self):
        loc = self.loc
        if loc is None or not loc.localised:
            return None
        return GATEWAY if loc.parent is None else loc.parent

    def _report_presence(self, ctx: CellContext) -> None:
        loc = self.loc
        self.stats["presence_reports"] += 1
        ctx.send_up(
            Report(
                cell=self.config.cell,
                kind=ReportKind.PRESENCE,
                present=self.present,
                coord=loc.coord if loc.localised else (0, 0),
                heading=loc.heading if loc.localised else 0,
                counters=(1 if loc.localised else 0,),
                t=ctx.now,
            )
        )

    @property
    def position(self) -> tuple[float, float] | None:
        """The cell's own position spacing·(col, row) from its localised coordinate."""
        loc = self.loc
        if loc is None or not loc.localised:
            return None
        s = self.config.spacing
        return (loc.coord[1] * s, loc.coord[0] * s)

    def _update_reference(self, now: float) -> None:
        timeout = self.config.command_timeout
        fresh = [(m, t) for m, t in self.commands.values() if now - t < timeout]
        pos = self.position
        if not fresh or pos is None:
            if self.command is not None and not fresh:
                self.stats["stale_stops"] += 1
            self.command = None
            self._set_reference(0.0, 0.0)
            self._ref_expires = math.inf
            return
        px, py = pos
        if len(fresh) == 1:  # one object commanded (the common case): nothing to choose
            msg = fresh[0][0]
        else:
            msg, _t_rx = min(
                fresh,
                key=lambda mt: (
                    (mt[0].pose[0] - px) ** 2 + (mt[0].pose[1] - py) ** 2,
                    mt[0].object_id,
                ),
            )
        self.command = msg
        self._ref_expires = min(t + timeout for _, t in fresh)
        # one cell's row of the fields, as plain floats (fields.*_at: the same IEEE
        # operations as the vectorised functions, bitwise equal, without numpy dispatch)
        rx = px - msg.pose[0]
        ry = py - msg.pose[1]
        vx = float(msg.velocity[0])
        vy = float(msg.velocity[1])
        if msg.rot_mode == RotMode.COMPUTED:
            wx, wy = fields.computed_rotational_at(
                rx, ry, msg.rot_command, 1.0, 1.0, self.config.v_max
            )
            vx += wx
            vy += wy
        elif msg.rot_mode == RotMode.KINEMATIC:
            wx, wy = fields.kinematic_rotational_at(rx, ry, msg.rot_command, 1.0)
            vx += wx
            vy += wy
        self._set_reference(vx, vy)

    def _set_reference(self, vx: float, vy: float) -> None:
        """World-frame wheel reference → cell frame (learned heading) → Q4 for the loops."""
        self.reference_world = (vx, vy)
        if vx == 0.0 and vy == 0.0:
            self.reference_local = (0.0, 0.0)
        else:
            c, s = _ROT_T[self.loc.heading]
            self.reference_local = (c * vx + s * vy, -s * vx + c * vy)
        self._due = -math.inf
        if self._qx is not None:  # the MCU converts a new reference to Q4 once
            rx, ry = self.reference_local
            self._rqx = self._qx.reference_q4(rx)
            self._rqy = self._qy.reference_q4(ry)


class LocalisationDriver:
    """Supervisor side of localisation over a cellnet ``SupervisorEndpoint`` (call
    :meth:`step` once per supervisor tick).

    It broadcasts an empty poll first (which builds the flood tree the convergecast uses),
    acknowledges every relayed result to the gateway (the last hop of :class:`ResultRelay`),
    sends the seed :func:`make_seed` to the gateway with backoff until the gateway's result
    arrives, feeds every LOCALISATION report into the :class:`LocalisationTracker`, and
    broadcasts a poll for missing cells every ``tracker.poll_interval`` until complete.
    :meth:`step` returns the other (non-localisation) supervisor messages, parsed with
    :func:`parse_report` where they are Reports, for the caller.
    """

    def __init__(self, supervisor, tracker: LocalisationTracker, gateway_coord, gateway_heading=0):
        self.supervisor = supervisor
        self.tracker = tracker
        self.gateway_coord = (int(gateway_coord[0]), int(gateway_coord[1]))
        self.gateway_heading = int(gateway_heading) % 4
        self._started = False
        self.polls = 0
        self.seeds = 0

    def step(self, now: float) -> list:
        tr = self.tracker
        sup = self.supervisor
        if not self._started:
            self._started = True
            sup.broadcast(make_loc_poll((), tr.epoch))
        other = []
        for msg in sup.poll(now):
            info = (
                parse_report(msg) if isinstance(msg, Report) else {"type": "other", "message": msg}
            )
            if info["type"] == "result":
                tr.on_result(info["cell"], info["coord"], info["heading"], info["epoch"], now)
                sup.send(_relay_ack(msg))  # the last hop of the relay
            elif info["type"] == "conflict":
                tr.on_conflict(info["cell"], info, now)
            else:
                other.append(info)
        if tr.seed_due(now):
            self.seeds += 1
            sup.send(make_seed(self.gateway_coord, self.gateway_heading, tr.epoch))
        missing = tr.poll_due(now)
        if missing:
            self.polls += 1
            sup.broadcast(make_loc_poll(missing, tr.epoch, everyone=len(missing) > 31))
        return other
