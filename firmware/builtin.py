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
  certain as long as a path exists. Results that are due together at a relay travel in one
  frame (``LOC_RESULTS``, up to ``RESULTS_MAX`` results packed two counters each,
  acknowledged by a 23-byte ``LOC_RESULTS_ACK`` naming the batch's sequence number): all
  the array's results converge on the gateway's one link, and with a frame and an
  acknowledgement per result per hop that link was the bottleneck (32 x 32 cells: every
  result in after 10.1 s, the supervisor's commands refused two times in three behind the
  acknowledgements; batched, 3.6 s). Conflicts and presence changes use plain ``send_up``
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
#: ``Report.counters[1]`` of a batch of relayed results: ``counters = (epoch, LOC_RESULTS,
#: seq, cell_1, packed_1, ..., cell_k, packed_k)`` (:func:`pack_result`), k <=
#: ``RESULTS_MAX``; ``seq`` numbers the sending relay's batches.
LOC_RESULTS = 3
#: ``Report.counters[1]`` of the hop-by-hop acknowledgement of a batch:
#: ``counters = (epoch, LOC_RESULTS_ACK, seq)`` (a few bytes, so that it comes back well
#: within the retransmission interval even behind a busy link).
LOC_RESULTS_ACK = 4
#: results per batch frame (~90 bytes on the wire at 10; a Report holds at most 15)
RESULTS_MAX = 10
#: batches a relay remembers for their acknowledgements
INFLIGHT_MAX = 64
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
_PACK_LIM = 1 << 14  # packed rows and columns: 15-bit two's complement


def pack_result(coord, heading: int) -> int | None:
    """A localisation result ``(row, col), heading`` as one u32 counter of a
    ``LOC_RESULTS`` batch — row and column as 15-bit two's complement, heading in the low
    2 bits — or None if the coordinate does not fit (|row|, |col| >= 2^14: such a result
    travels alone, as a ``LOC_RESULT`` Report)."""
    r, c = coord
    if not (-_PACK_LIM <= r < _PACK_LIM and -_PACK_LIM <= c < _PACK_LIM):
        return None
    return ((r & 0x7FFF) << 17) | ((c & 0x7FFF) << 2) | (heading & 3)


def unpack_result(packed: int) -> tuple[tuple[int, int], int]:
    """The inverse of :func:`pack_result`: ``((row, col), heading)``."""
    r = (packed >> 17) & 0x7FFF
    c = (packed >> 2) & 0x7FFF
    r = r - 0x8000 if r >= _PACK_LIM else r
    c = c - 0x8000 if c >= _PACK_LIM else c
    return (r, c), packed & 3


def _batch_entries(msg: Report) -> list[tuple[int, tuple[int, int], int]]:
    """``[(cell, coord, heading), ...]`` of a ``LOC_RESULTS`` Report."""
    cnt = msg.counters
    return [(cnt[i], *unpack_result(cnt[i + 1])) for i in range(3, len(cnt) - 1, 2)]


def _is_batch(cnt: tuple) -> bool:
    return len(cnt) >= 5 and cnt[1] == LOC_RESULTS and len(cnt) % 2 == 1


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
    ack = Report.trusted(
        msg.cell, _KIND_LOC, False, msg.coord, msg.heading, (msg.counters[0], LOC_RELAY_ACK), 0.0
    )
    if len(_ACKS) >= 4096:
        _ACKS.clear()
    _ACKS[id(msg)] = (msg, ack)  # holds msg, so its id cannot be reused while cached
    return ack


def _batch_ack(msg: Report) -> Report:
    """The hop-by-hop acknowledgement of the ``LOC_RESULTS`` batch ``msg``: its epoch and
    sequence number under ``LOC_RESULTS_ACK`` (fields of the received, validated Report)."""
    cnt = msg.counters
    return Report.trusted(
        msg.cell, _KIND_LOC, False, (0, 0), 0, (cnt[0], LOC_RESULTS_ACK, cnt[2]), 0.0
    )


def parse_report(msg: Report) -> dict:
    """Decode a cell's Report for the supervisor.

    Returns a dict with ``type`` one of ``"result"`` (cell, coord, heading, epoch),
    ``"results"`` (a relayed batch: ``results`` = [(cell, coord, heading)], epoch),
    ``"conflict"`` (cell, port, claimed_coord, claimed_heading, own_coord, own_heading,
    epoch), ``"presence"`` (cell, present, coord or None, t) or ``"other"`` (the message).
    """
    if msg.kind == ReportKind.LOCALISATION and len(msg.counters) >= 2:
        epoch, flag = msg.counters[0], msg.counters[1]
        if _is_batch(msg.counters):
            return {
                "type": "results",
                "cell": msg.cell,  # the relay that sent the batch
                "results": _batch_entries(msg),
                "epoch": epoch,
                "t": msg.t,
            }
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

    ``pending``: reported cell -> [(coord, heading, epoch), due time, interval, order,
    last send time, sends]; ``done``: cell -> the result last acknowledged upstream
    (statistics only). A result
    received again after it was acknowledged upstream is forwarded again: the flood tree
    can change while results are in flight, and a relay that had already passed a result
    on may now be *below* the cell it passed it to, so "already done" cannot be trusted (it
    would lose the result in a transient loop). Duplicates reaching the supervisor are
    harmless (idempotent tracker).

    :meth:`poll` sends the due entries in order of due time (then of scheduling), packed
    up to ``RESULTS_MAX`` to a frame (``LOC_RESULTS``: consecutive due entries of one epoch
    whose coordinates pack; an entry with nothing to share its frame, or whose coordinate
    does not pack, goes alone as a plain ``LOC_RESULT`` Report), until the parent
    port's transmit queue refuses a frame (``ctx.send`` returns False): its entries and the
    ones after them stay due and are tried again at the next poll, without backoff — a
    full UART queue is local back-pressure, not a lost frame. While a frame already waits
    for the line (``ctx.tx_pending(parent)``) nothing more is queued: results that come in
    meanwhile wait in the relay and leave together, in one batch, when the line is free. An accepted entry is due
    again after its interval unless acknowledged first: the retransmission timeout ``rto``
    at its first send, doubling up to ``cap`` after that. ``rto`` adapts to the link as in
    TCP (RFC 6298, with Karn's rule: only results acknowledged after a single send give a
    round-trip sample, and a retransmission backs ``rto`` off to its own interval until the
    next sample): ``max(2 srtt, srtt + 4 rttvar)`` within ``[base, cap]``, so a
    slow link (a 10-result batch is 88 ms of 9600-baud airtime) is not flooded with
    retransmissions of frames that are merely still on their way. Results
    that reach a cell during one tick go on in the same frame at the end of that tick (the
    firmware polls the relay in its tick handler, after the messages): near the gateway,
    where results from the whole array converge on one link, a batch replaces up to ten
    frames and their ten acknowledgements.

    Cost: the due times are kept in a heap of ``(due, order, cell)`` with lazy deletion
    (an item whose entry was acknowledged, replaced or rescheduled is dropped when it
    reaches the top), so a poll costs O(log n) per entry sent, not a scan of every pending
    entry (tests/test_firmware_fastpaths.py checks it against a plain scan).
    """

    __slots__ = ("_heap", "_inflight", "_order", "_seq", "base", "batches", "cap", "done")
    __slots__ += ("forwarded", "held", "pending", "refused", "rto", "rttvar", "srtt")

    def __init__(self, base: float, cap: float) -> None:
        self.base = base
        self.cap = cap
        self.pending: dict[int, list] = {}
        self.done: dict[int, tuple] = {}
        self.forwarded = 0  # entries sent (a batch counts each of its results)
        self.batches = 0  # frames sent
        self.refused = 0  # frames refused by a full transmit queue (retried at the next poll)
        self.held = 0  # polls that held due entries back behind a frame waiting for the line
        self._heap: list[tuple[float, int, int]] = []
        self._order = 0
        self._seq = 0  # sequence number of the last batch sent
        # seq -> [(cell, key)] of the last INFLIGHT_MAX batches sent, for their acks (an
        # ack that comes after its batch was forgotten only costs a retransmission)
        self._inflight: dict[int, list] = {}
        self.rto = base  # retransmission timeout of a first send [s]
        self.srtt: float | None = None  # smoothed round trip [s]
        self.rttvar = 0.0

    def _schedule(self, cell: int, entry: list) -> None:
        # entry[3]: the order of its live heap item (an item with another order is stale)
        self._order += 1
        entry[3] = self._order
        heapq.heappush(self._heap, (entry[1], self._order, cell))

    def submit(self, cell: int, coord, heading: int, epoch: int, now: float) -> None:
        """Queue cell ``cell``'s result towards the supervisor (due at once); the same
        result already queued is left as it is."""
        key = (coord, heading, epoch)
        cur = self.pending.get(cell)
        if cur is not None and cur[0] == key:
            return
        entry = [key, now, 0.0, 0, 0.0, 0]
        self.pending[cell] = entry
        self._schedule(cell, entry)

    def ack(self, cell: int, coord, heading: int, epoch: int, now: float) -> None:
        """The parent acknowledged this result (at ``now``): stop sending it."""
        self._ack(cell, (coord, heading, epoch), now)

    def ack_batch(self, seq: int, now: float) -> None:
        """The parent acknowledged batch ``seq`` (at ``now``): stop sending its results."""
        for cell, key in self._inflight.pop(seq, ()):
            self._ack(cell, key, now)

    def _ack(self, cell: int, key: tuple, now: float) -> None:
        cur = self.pending.get(cell)
        if cur is not None and cur[0] == key:
            if cur[5] == 1:  # sent once: an unambiguous round trip (Karn)
                self._rtt_sample(now - cur[4])
            del self.pending[cell]
            self.done[cell] = key
            if len(self._heap) > 4 * len(self.pending) + 64:  # mostly stale items: rebuild
                self._heap = [(e[1], e[3], c) for c, e in self.pending.items()]
                heapq.heapify(self._heap)

    def _rtt_sample(self, r: float) -> None:
        if self.srtt is None:
            self.srtt, self.rttvar = r, 0.5 * r
        else:
            self.rttvar += 0.25 * (abs(self.srtt - r) - self.rttvar)
            self.srtt += 0.125 * (r - self.srtt)
        rto = max(2.0 * self.srtt, self.srtt + 4.0 * self.rttvar)
        self.rto = min(self.cap, max(self.base, rto))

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

    def poll(self, ctx: CellContext, now: float, fallback=None, sender: int = 0) -> None:
        """Send what is due at ``now`` to the parent (``sender``: this cell's id, the
        ``cell`` of its batch frames)."""
        parent = getattr(ctx.endpoint, "parent_port", None) if ctx.endpoint is not None else None
        if parent is None:
            parent = fallback  # no flood tree yet: follow the localisation wave back
        if parent is None:
            return
        heap = self._heap
        pending = self.pending
        while True:
            top = self._top()
            if top is None or top[0] > now:
                return
            if ctx.tx_pending(parent):  # a frame is already waiting for the line: hold
                self.held += 1  # the due entries back and send them together later
                return
            heapq.heappop(heap)
            (coord, heading, epoch) = pending[top[2]][0]
            items = [top]
            packed = pack_result(coord, heading)
            if packed is not None:  # gather the due entries that can share its frame
                counters = [top[2], packed]
                while len(items) < RESULTS_MAX:
                    nxt = self._top()
                    if nxt is None or nxt[0] > now:
                        break
                    k = pending[nxt[2]][0]
                    p = pack_result(k[0], k[1])
                    if k[2] != epoch or p is None:
                        break
                    heapq.heappop(heap)
                    items.append(nxt)
                    counters += (nxt[2], p)
            batch = len(items) > 1
            if batch:  # every value is a u32 in range (cell ids, packed results, the epoch)
                seq = (self._seq + 1) & 0xFFFFFFFF
                cnt = (epoch, LOC_RESULTS, seq, *counters)
                msg = Report.trusted(sender, _KIND_LOC, False, (0, 0), 0, cnt, 0.0)
            else:  # alone: the plain result (7 bytes shorter than a batch of one)
                msg = Report.trusted(
                    top[2], _KIND_LOC, False, coord, heading, (epoch, LOC_RESULT), 0.0
                )
            if not ctx.send(parent, msg):
                self.refused += 1
                for it in items:  # still live (their entries were not touched): due again
                    heapq.heappush(heap, it)
                return  # the queue is full: these and every later entry stay due
            self.batches += 1
            if batch:
                self._seq = seq
                inflight = self._inflight
                inflight[seq] = [(it[2], pending[it[2]][0]) for it in items]
                if len(inflight) > INFLIGHT_MAX:
                    del inflight[next(iter(inflight))]  # the oldest
            for _due, _order, cell in items:
                entry = pending[cell]
                self.forwarded += 1
                if entry[5]:  # a retransmission: back the timer off too (RFC 6298 5.5)
                    iv = entry[2]
                    if iv > self.rto:
                        self.rto = iv
                else:
                    iv = self.rto
                entry[1] = now + iv
                entry[2] = min(self.cap, iv * 2.0)
                entry[4] = now
                entry[5] += 1
                self._schedule(cell, entry)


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
        self._pos = None  # (coord, position) of the last localisation result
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
            and self._relayed(ctx, port, msg, now)
        ):
            # queued results go on at the end of this tick (on_tick polls the relay), in
            # one batch with everything else that arrived during the tick
            self._relay_next = self.relay.next_due()
            return
        else:
            self.stats["bad_messages"] += 1
            return
        self._perform(ctx, actions)
        if (loc.coord, loc.heading) != was:
            self._update_reference(now)

    def _relayed(self, ctx: CellContext, port, msg: Report, now: float) -> bool:
        """Handle a relayed result, batch or acknowledgement; False if ``msg`` is none."""
        cnt = msg.counters
        flag = cnt[1] if len(cnt) >= 2 else None
        relay = self.relay
        if _is_batch(cnt):
            # from a child: acknowledge the batch on that link, queue every result upwards
            ctx.send(port, _batch_ack(msg))
            for cell, coord, heading in _batch_entries(msg):
                relay.submit(cell, coord, heading, cnt[0], now)
            return True
        if flag == LOC_RESULTS_ACK and len(cnt) == 3:
            relay.ack_batch(cnt[2], now)
            return True
        if flag == LOC_RESULT and len(cnt) == 2:
            ctx.send(port, _relay_ack(msg))
            relay.submit(msg.cell, msg.coord, msg.heading, cnt[0], now)
            return True
        if flag == LOC_RELAY_ACK and len(cnt) == 2:
            relay.ack(msg.cell, msg.coord, msg.heading, cnt[0], now)
            return True
        return False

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
        ):
            # an idle cell at rest (most of a large array): FixedPI.update(0, 0) with a zero
            # integrator, not saturated, is the identity on its state and returns duty 0
            # (e = p = inc = 0, whatever the gains and the anti-windup setting)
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
            self.relay.poll(ctx, now, self._fallback_parent(), self.config.cell)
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
            elif isinstance(a, ReportResult):  # sent by the relay at the end of the tick
                self.relay.submit(cell, a.coord, a.heading, a.epoch, ctx.now)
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
        coord = loc.coord
        pos = self._pos
        if pos is None or pos[0] is not coord:  # computed once per localisation result
            s = self.config.spacing
            pos = self._pos = (coord, (coord[1] * s, coord[0] * s))
        return pos[1]

    def _update_reference(self, now: float) -> None:
        timeout = self.config.command_timeout
        pos = self.position
        # the fresh command (younger than the timeout) whose object CM is nearest, ties to
        # the lower object id; and when the first fresh one expires
        msg = None
        n_fresh = 0
        best = (math.inf, 0)
        expires = math.inf
        for m, t in self.commands.values():
            if not now - t < timeout:
                continue
            n_fresh += 1
            if t + timeout < expires:
                expires = t + timeout
            if pos is not None:
                d = ((m.pose[0] - pos[0]) ** 2 + (m.pose[1] - pos[1]) ** 2, m.object_id)
                if msg is None or d < best:
                    msg, best = m, d
        if msg is None:
            if self.command is not None and not n_fresh:
                self.stats["stale_stops"] += 1
            self.command = None
            self._set_reference(0.0, 0.0)
            self._ref_expires = math.inf
            return
        self.command = msg
        self._ref_expires = expires
        # one cell's row of the fields, as plain floats (the scalar kernels of fields.*_at:
        # the same IEEE operations as the vectorised functions, bitwise equal, without numpy
        # dispatch; a Command's numbers were validated finite when it was decoded)
        rx = pos[0] - msg.pose[0]
        ry = pos[1] - msg.pose[1]
        vx, vy = msg.velocity
        mode = msg.rot_mode
        if mode == RotMode.KINEMATIC:  # alpha = 1
            wx, wy = fields.kinematic_rotational_kernel(rx, ry, msg.rot_command * 1.0)
            vx += wx
            vy += wy
        elif mode == RotMode.COMPUTED:
            # mu = W = 1: rot_command is tau / (mu W) already
            wx, wy = fields.computed_rotational_kernel(
                rx, ry, msg.rot_command / 1.0, self.config.v_max
            )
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
            if info["type"] == "results":
                for cell, coord, heading in info["results"]:
                    tr.on_result(cell, coord, heading, info["epoch"], now)
                sup.send(_batch_ack(msg))  # the last hop of the relay
            elif info["type"] == "result":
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
