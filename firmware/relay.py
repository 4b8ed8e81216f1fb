"""The reliable convergecast of localisation results: a store-and-forward relay (sans-io).

Rules: everything that decides when a localisation result moves one hop towards the
supervisor lives here — which results are due, how they are grouped into a frame, when
they are sent again, what an acknowledgement settles. Nothing here touches trio, a clock
or a network: the caller feeds in the messages that arrive and the time, asks for the
frame to send, and says what became of it; the built-in firmware (``firmware.builtin``)
is that thin layer on a cell.

Theory of operation
-------------------
Every cell runs one :class:`ResultRelay`. A result — "cell c is at (row, col) with heading
h in round e" — enters it from the cell's own localiser (:meth:`ResultRelay.submit`) or
from a child (:meth:`ResultRelay.receive_result` / :meth:`ResultRelay.receive_results`,
which return the acknowledgement to send back on that link). It waits as a
:class:`Pending` entry until the parent acknowledges it, and is sent to the parent port:
``endpoint.parent_port`` (the flood tree; ``GATEWAY`` at a gateway cell, where the
supervisor is the parent) or, before the cell has heard any flood, the port it was
localised from (the localisation wave is itself a spanning tree rooted at the gateway; with
several gateways, a forest: one tree per gateway).

* *Per-hop ARQ.* An entry is due at once; once sent it is due again after its interval
  unless acknowledged first — the retransmission timeout ``rto`` at its first send,
  doubling up to ``cap`` after that. Under frame loss ``p`` an end-to-end send over ``h``
  hops arrives with probability ``(1 - p)^h``; hop-by-hop retransmission makes arrival
  certain as long as a path exists.
* *Batches.* The due entries go in order of due time (then of scheduling); consecutive
  due entries of one epoch share a frame, up to :data:`RESULTS_MAX`: a
  :class:`~cellnet.messages.LocResults` numbered by the relay's batch sequence, acknowledged
  by one :class:`~cellnet.messages.LocResultsAck` naming that number. An entry with
  nothing to share its frame goes alone as a :class:`~cellnet.messages.LocResult`,
  acknowledged by a :class:`~cellnet.messages.LocResultAck` with the same fields. All the
  array's results converge on the gateway's one link: a batch replaces up to ten frames
  and their ten acknowledgements there. The relay remembers its last :data:`INFLIGHT_MAX`
  batches for their acknowledgements (a later one only costs a retransmission).
* *Adaptive timeout* (RFC 6298 with Karn's rule): only results acknowledged after a single
  send give a round-trip sample; ``rto = max(2 srtt, srtt + 4 rttvar)`` within ``[base,
  cap]``, so a slow link is not flooded with retransmissions of frames that are merely
  still on their way; a retransmission backs ``rto`` off to its own interval until the
  next sample (RFC 6298 5.5).
* *Back-pressure.* The caller sends frame after frame (:meth:`ResultRelay.take`) while
  :meth:`ResultRelay.due`, reporting each outcome (:meth:`ResultRelay.accepted`). A frame
  the transmit queue refuses (:meth:`ResultRelay.rejected`) is not a lost frame: its entries and every later one stay due, with their intervals
  unchanged, and are tried at the next poll. While a frame already waits for the line the
  caller holds back (:meth:`ResultRelay.hold`): results that come in meanwhile wait and
  leave together, in one batch, when the line is free. A firmware polls the relay at the
  end of its tick, after the tick's messages, so results that reach a cell during one tick
  go on in one frame.
* *No "already done".* A result received again after it was acknowledged upstream is
  forwarded again: the flood tree can change while results are in flight, and a relay
  that had passed a result on may now be *below* the cell it passed it to (trusting "done"
  would lose the result in a transient loop). Duplicates reaching the supervisor are
  harmless (its tracker is idempotent).

Cost: the due times are kept in a heap of ``(due, order, cell)`` with lazy deletion (an
item whose entry was acknowledged, replaced or rescheduled is dropped when it reaches the
top), so taking a frame costs O(log n) per entry sent, not a scan of every pending entry
(tests/test_firmware_fastpaths.py checks it against a plain scan).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import NamedTuple

from cellnet.messages import LocResult, LocResultAck, LocResults, LocResultsAck

__all__ = ["INFLIGHT_MAX", "RESULTS_MAX", "Outgoing", "Pending", "Result", "ResultRelay"]

#: results per batch frame
RESULTS_MAX = 10
#: batches a relay remembers for their acknowledgements
INFLIGHT_MAX = 64


class Result(NamedTuple):
    """A localisation result as the relay keys it (the reported cell aside)."""

    coord: tuple[int, int]
    heading: int
    epoch: int


@dataclass(slots=True)
class Pending:
    """A result waiting at this relay for the parent's acknowledgement."""

    result: Result
    #: when it is (re)sent next
    due: float
    #: the interval after which it is due again once sent next (0.0 before its first send)
    interval: float = 0.0
    #: the order of its live heap item (an item with another order is stale)
    order: int = 0
    #: when it was last sent (the start of its round trip)
    sent_at: float = 0.0
    #: how many times it was sent
    sends: int = 0


@dataclass(frozen=True, slots=True)
class Outgoing:
    """The frame :meth:`ResultRelay.take` hands out: the message to send to the parent
    port, and the heap items of its entries (``(due, order, cell)``)."""

    message: LocResult | LocResults
    items: tuple[tuple[float, int, int], ...]


class ResultRelay:
    """One cell's store-and-forward relay of localisation results (see the module docstring).

    ``base``, ``cap``: bounds of the retransmission timeout [s]. State: ``pending`` (reported
    cell -> :class:`Pending`), ``done`` (cell -> the :class:`Result` last acknowledged
    upstream; statistics only), ``rto`` / ``srtt`` / ``rttvar`` (the timer); counters
    ``forwarded`` (entries sent; a batch counts each), ``batches`` (frames sent),
    ``refused`` (frames the transmit queue refused) and ``held`` (polls held back behind a
    frame waiting for the line).
    """

    __slots__ = ("_heap", "_inflight", "_order", "_seq", "base", "batches", "cap", "done")
    __slots__ += ("forwarded", "held", "pending", "refused", "rto", "rttvar", "srtt")

    def __init__(self, base: float, cap: float) -> None:
        self.base = base
        self.cap = cap
        self.pending: dict[int, Pending] = {}
        self.done: dict[int, Result] = {}
        self.forwarded = 0
        self.batches = 0
        self.refused = 0
        self.held = 0
        self._heap: list[tuple[float, int, int]] = []
        self._order = 0
        self._seq = 0  # sequence number of the last batch sent
        # seq -> [(cell, result)] of the last INFLIGHT_MAX batches sent, for their acks
        self._inflight: dict[int, list[tuple[int, Result]]] = {}
        self.rto = base  # retransmission timeout of a first send [s]
        self.srtt: float | None = None  # smoothed round trip [s]
        self.rttvar = 0.0

    # --- results in ---------------------------------------------------------------------
    def submit(self, cell: int, coord, heading: int, epoch: int, now: float) -> None:
        """Queue cell ``cell``'s result towards the supervisor (due at once); the same
        result already queued is left as it is."""
        result = Result(coord, heading, epoch)
        cur = self.pending.get(cell)
        if cur is not None and cur.result == result:
            return
        entry = Pending(result, now)
        self.pending[cell] = entry
        self._schedule(cell, entry)

    def receive_result(self, msg: LocResult, now: float) -> LocResultAck:
        """A child's result: queue it; returns the acknowledgement to send back."""
        self.submit(msg.cell, msg.coord, msg.heading, msg.epoch, now)
        # every field is taken from the received (validated) message
        return LocResultAck.trusted(msg.cell, msg.coord, msg.heading, msg.epoch)

    def receive_results(self, msg: LocResults, now: float) -> LocResultsAck:
        """A child's batch: queue every result; returns the acknowledgement to send back."""
        epoch = msg.epoch
        for cell, coord, heading in msg.results:
            self.submit(cell, coord, heading, epoch, now)
        return LocResultsAck.trusted(msg.seq)

    # --- acknowledgements in ------------------------------------------------------------
    def receive_ack(self, msg: LocResultAck, now: float) -> None:
        """The parent acknowledged a result (at ``now``): stop sending it."""
        self._ack(msg.cell, Result(msg.coord, msg.heading, msg.epoch), now)

    def receive_results_ack(self, msg: LocResultsAck, now: float) -> None:
        """The parent acknowledged batch ``msg.seq`` (at ``now``): stop sending its results."""
        for cell, result in self._inflight.pop(msg.seq, ()):
            self._ack(cell, result, now)

    def _ack(self, cell: int, result: Result, now: float) -> None:
        cur = self.pending.get(cell)
        if cur is not None and cur.result == result:
            if cur.sends == 1:  # sent once: an unambiguous round trip (Karn)
                self._rtt_sample(now - cur.sent_at)
            del self.pending[cell]
            self.done[cell] = result
            if len(self._heap) > 4 * len(self.pending) + 64:  # mostly stale items: rebuild
                self._heap = [(e.due, e.order, c) for c, e in self.pending.items()]
                heapq.heapify(self._heap)

    def _rtt_sample(self, r: float) -> None:
        if self.srtt is None:
            self.srtt, self.rttvar = r, 0.5 * r
        else:
            self.rttvar += 0.25 * (abs(self.srtt - r) - self.rttvar)
            self.srtt += 0.125 * (r - self.srtt)
        rto = max(2.0 * self.srtt, self.srtt + 4.0 * self.rttvar)
        self.rto = min(self.cap, max(self.base, rto))

    # --- frames out ---------------------------------------------------------------------
    def _schedule(self, cell: int, entry: Pending) -> None:
        self._order += 1
        entry.order = self._order
        heapq.heappush(self._heap, (entry.due, self._order, cell))

    def _top(self) -> tuple[float, int, int] | None:
        """The live heap item with the earliest due time (stale items popped), or None."""
        heap = self._heap
        pending = self.pending
        while heap:
            _due, order, cell = heap[0]
            e = pending.get(cell)
            if e is not None and e.order == order:
                return heap[0]
            heapq.heappop(heap)
        return None

    def next_due(self) -> float:
        """When the earliest entry is due (``inf``: nothing pending)."""
        top = self._top()
        return math.inf if top is None else top[0]

    def due(self, now: float) -> bool:
        """Is an entry due at ``now``?"""
        top = self._top()
        return top is not None and top[0] <= now

    def hold(self) -> None:
        """The caller holds the due entries back: a frame already waits for the line."""
        self.held += 1

    def take(self, now: float) -> Outgoing:
        """The next frame to send (call only while :meth:`due`): the earliest due entry and
        the due entries that can share its frame. Then report :meth:`accepted` or
        :meth:`rejected`."""
        heap = self._heap
        pending = self.pending
        top = self._top()
        heapq.heappop(heap)
        cell = top[2]
        result = pending[cell].result
        items = [top]
        entries = [(cell, result.coord, result.heading)]
        while len(items) < RESULTS_MAX:  # gather the due entries that can share its frame
            nxt = self._top()
            if nxt is None or nxt[0] > now:
                break
            r = pending[nxt[2]].result
            if r.epoch != result.epoch:
                break
            heapq.heappop(heap)
            items.append(nxt)
            entries.append((nxt[2], r.coord, r.heading))
        # every value comes from a validated message or from the cell's own localiser
        if len(items) > 1:
            seq = (self._seq + 1) & 0xFFFFFFFF
            msg = LocResults.trusted(seq, result.epoch, tuple(entries))
        else:  # alone: the plain result (no sequence number, no batch to remember)
            msg = LocResult.trusted(cell, result.coord, result.heading, result.epoch)
        return Outgoing(msg, tuple(items))

    def rejected(self, out: Outgoing) -> None:
        """The transmit queue refused ``out``: its entries (untouched) are due again."""
        self.refused += 1
        for it in out.items:
            heapq.heappush(self._heap, it)

    def accepted(self, out: Outgoing, now: float) -> None:
        """``out`` was accepted for transmission at ``now``: time its retransmission."""
        self.batches += 1
        pending = self.pending
        msg = out.message
        if type(msg) is LocResults:
            self._seq = msg.seq
            inflight = self._inflight
            inflight[msg.seq] = [(it[2], pending[it[2]].result) for it in out.items]
            if len(inflight) > INFLIGHT_MAX:
                del inflight[next(iter(inflight))]  # the oldest
        for _due, _order, cell in out.items:
            entry = pending[cell]
            self.forwarded += 1
            if entry.sends:  # a retransmission: back the timer off too (RFC 6298 5.5)
                iv = entry.interval
                if iv > self.rto:
                    self.rto = iv
            else:
                iv = self.rto
            entry.due = now + iv
            entry.interval = min(self.cap, iv * 2.0)
            entry.sent_at = now
            entry.sends += 1
            self._schedule(cell, entry)
