"""A cell's end of the reliable report path: the result relay tied to the cell's ports.

Rules: everything that moves a localisation result between a cell's
:class:`firmware.relay.ResultRelay` and its ports lives here — which messages are the
relay's, which port is the parent, when a due frame is held back or refused. What is due
and when is the relay's business (:mod:`firmware.relay`); when this runs is the caller's:
the built-in firmware drives it at its own points in the tick, the cell runtime drives it
for every other firmware (``ctx.uplink``, docs/firmware.md).

Theory of operation
-------------------
A :class:`ResultUplink` wraps one relay. :meth:`ResultUplink.submit` queues the cell's own
result; :meth:`ResultUplink.receive` takes a relay message that arrived (a child's
``LocResult`` / ``LocResults``: queued and acknowledged back on its port at once; the
parent's ``LocResultAck`` / ``LocResultsAck``: settled) and says whether it was one;
:meth:`ResultUplink.send` sends the due frames to the parent port — the flood tree's
``endpoint.parent_port`` (``GATEWAY`` at a gateway cell, where the supervisor's
``LocalisationDriver`` acknowledges the last hop), or before any flood was heard the
caller's ``fallback`` port (or the ``via`` port given to :meth:`ResultUplink.submit`, e.g. the
port the cell learnt its location from) — one after another while the transmit queue is empty, holding
the rest back while a frame waits for the line (so results that meet at a cell leave
together in one batch). :attr:`ResultUplink.next_due` is when :meth:`send` has work next.
"""

from __future__ import annotations

import math

from cellnet.messages import LocResult, LocResultAck, LocResults, LocResultsAck

from .relay import ResultRelay

__all__ = ["ResultUplink"]


class ResultUplink:
    """The relay of one cell between its ports (the module docstring).

    ``base``, ``cap``: bounds of the relay's retransmission timeout [s]
    (``CellConfig.loc_base_interval``, ``loc_max_interval``)."""

    __slots__ = ("next_due", "relay", "via")

    def __init__(self, base: float, cap: float) -> None:
        self.relay = ResultRelay(base, cap)
        #: when :meth:`send` has something to do next (``inf``: nothing pending)
        self.next_due = math.inf
        #: the port to send on while no flood has given the cell a parent port (None: wait)
        self.via = None

    def submit(self, cell: int, coord, heading: int, epoch: int, now: float, via=None) -> None:
        """Queue cell ``cell``'s result towards the supervisor (due at once); ``via``: the
        port to send on until a flood gives the cell a parent port (None: keep the last)."""
        if via is not None:
            self.via = via
        self.relay.submit(cell, coord, heading, epoch, now)
        self.next_due = self.relay.next_due()

    def receive(self, ctx, port, msg, now: float) -> bool:
        """Hand ``msg`` (arrived on ``port``) to the relay if it is one of the relay's
        messages, sending a child's acknowledgement back on ``port``; False if it is not."""
        tp = type(msg)
        relay = self.relay
        if tp is LocResults:  # from a child
            ctx.send(port, relay.receive_results(msg, now))
        elif tp is LocResult:  # from a child
            ctx.send(port, relay.receive_result(msg, now))
        elif tp is LocResultsAck:  # from the parent
            relay.receive_results_ack(msg, now)
        elif tp is LocResultAck:  # from the parent
            relay.receive_ack(msg, now)
        else:
            return False
        self.next_due = relay.next_due()
        return True

    def send(self, ctx, now: float, fallback=None) -> None:
        """Send the relay's due frames to the parent port (``fallback`` before any flood
        has been heard; nothing is sent while neither is known)."""
        ep = ctx.endpoint
        parent = getattr(ep, "parent_port", None) if ep is not None else None
        if parent is None:
            parent = fallback if fallback is not None else self.via
        relay = self.relay
        if parent is not None:
            while relay.due(now):
                if ctx.tx_pending(parent):  # a frame already waits for the line: hold the
                    relay.hold()  # due entries back and send them together later
                    break
                out = relay.take(now)
                if not ctx.send(parent, out.message):
                    relay.rejected(out)  # the queue is full: these and later entries stay due
                    break
                relay.accepted(out, now)
        self.next_due = relay.next_due()
