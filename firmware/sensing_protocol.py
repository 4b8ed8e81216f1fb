"""The cells' side of distributed sensing: presence edges reported with their times.

Rules: a user-level protocol written against the public contract only (``firmware.api``
handlers and context, and the public :class:`firmware.builtin.BuiltinFirmware` it
extends); every report goes up by ``ctx.send_up`` (best-effort convergecast), so it is
subject to the emulated network's baud-rate delays, losses and faults. The supervisor's
side is :mod:`supervisor.sensing.cells` (docs/sensing.md).

Theory of operation
-------------------
:class:`SensingFirmware` is the built-in firmware (localisation, fields, PI loops; its
debounced presence edges already go up as ``Report(kind=PRESENCE, t=edge time)``) plus
what a supervisor needs to estimate a pose from the presence bits alone:

* the **initial state**: a cell that is covered when it is first localised
  (``ctx.location`` set) reports it, with ``t = 0`` meaning "since boot, not an edge" —
  the built-in firmware reports changes only;
* **refreshes** against lost frames: a cell re-sends its state every
  ``presence_refresh_fast`` seconds (``[cell] params``, default 0.25) for
  ``presence_fast`` seconds (default 1.0) after its last edge — when a lost edge costs
  most —, then a covered cell every ``presence_refresh`` seconds (default 1.0) and an
  uncovered one until ``presence_linger`` seconds (default 2.0) after its edge, each
  refresh carrying the
  time of the state's edge (``t``), so a refresh of a report that did arrive is a no-op
  at the supervisor and one that replaces a lost edge carries the edge's time. Refreshes
  are staggered by cell id so neighbours do not send together.

The edge time is the cell's clock at the tick the debounced change is confirmed
(``debounce_ticks`` after the raw latch); the supervisor subtracts that fixed delay.
"""

from __future__ import annotations

import math

from cellnet.messages import Report, ReportKind

from .api import CellContext
from .builtin import BuiltinFirmware

__all__ = ["SensingFirmware"]


class SensingFirmware(BuiltinFirmware):
    """Built-in firmware + initial presence state + refreshed presence reports (module doc)."""

    def __init__(self, config) -> None:
        super().__init__(config)
        p = config.params
        self.refresh = float(p.get("presence_refresh", 1.0))
        self.refresh_fast = float(p.get("presence_refresh_fast", 0.25))
        self.fast = float(p.get("presence_fast", 1.0))
        self.linger = float(p.get("presence_linger", 2.0))
        self._state = None  # (present, edge time) last reported, None before localised
        self._next = math.inf
        self._stagger = (config.cell % 16) * config.rti_period
        self.stats["presence_refreshes"] = 0

    def on_tick(self, ctx: CellContext) -> None:
        super().on_tick(ctx)
        now = ctx.now
        st = self._state
        if st is None:
            if ctx.location is None:
                return
            self._state = (self.present, 0.0)
            if self.present:
                self._send(ctx, self.present, 0.0)
            self._schedule(now)
            return
        if self.present != st[0]:  # a debounced edge, reported by the built-in firmware
            self._state = (self.present, now)
            self._schedule(now)
            return
        if now >= self._next:
            if st[0] or now - st[1] <= self.linger:
                self.stats["presence_refreshes"] += 1
                self._send(ctx, st[0], st[1])
            self._schedule(now)

    def _schedule(self, now: float) -> None:
        st = self._state
        recent = st is not None and st[1] > 0.0 and now - st[1] < self.fast
        self._next = now + (self.refresh_fast if recent else self.refresh) + self._stagger

    def _send(self, ctx: CellContext, present: bool, t: float) -> None:
        loc = ctx.location
        ctx.send_up(
            Report(
                cell=self.config.cell,
                kind=ReportKind.PRESENCE,
                present=bool(present),
                coord=loc.coord,
                heading=loc.heading,
                counters=(1,),
                t=t,
            )
        )
