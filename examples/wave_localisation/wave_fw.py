"""Wave localisation: a user cell protocol written only from docs/firmware.md.

A worked example of the firmware contract, outside the mdms packages: it imports nothing
of mdms but ``firmware.api`` (the contract) and ``cellnet`` (the typed messages).

The protocol (an alternative to the built-in localisation, without acknowledgements):

* the supervisor's seed — a ``LocAnnounce`` on the ``GATEWAY`` port — tells the gateway
  cell "you are at ``coord`` with heading ``heading``";
* a cell that knows its location declares it (``ctx.declare_location``), reports it
  upward (``ctx.report_location``: the runtime's reliable relay carries it, back along the
  port the wave came in on until the supervisor's poll flood has built a tree) and then
  *gossips* it: "I am at ``coord``, heading ``h``, talking on my port ``P``" on every port,
  ``announce_repeats`` times, ``announce_interval`` seconds apart. Repetition instead of
  acknowledgements: a frame lost to ``drop`` or ``corrupt`` is made up for by the next
  repeat, a duplicate is harmless (learning the same thing twice changes nothing);
* a cell that hears such an announcement on its own port ``Q`` knows it travelled in world
  direction ``d = (P - h) mod 4`` (N=0 is row+1, E=1 col+1, S=2 row-1, W=3 col-1), so it is
  at ``coord + STEP[d]`` with heading ``(Q - d - 2) mod 4``;
* a cell that rebooted (``ctx.reset_cause != "power_on"``: RAM lost) asks its neighbours
  with ``LocRequest`` every ``announce_interval`` until it knows again; a localised cell
  that hears a request gossips again;
* the supervisor's ``LocPoll`` (``ctx.polled``) is answered with ``ctx.report_location``,
  and so is a repeated seed of the same round at the gateway cell (with several gateways
  the supervisor probes each one that way).

Settings (``[cell] params`` / the fixture's ``params=``): ``announce_interval`` (s, default
0.05) and ``announce_repeats`` (default 8).
"""

from __future__ import annotations

import math

from cellnet import GATEWAY, LocAnnounce, LocRequest, Port
from firmware.api import CellFirmware

#: (drow, dcol) of the world directions N, E, S, W
STEP = ((1, 0), (0, 1), (-1, 0), (0, -1))


class WaveLocaliser(CellFirmware):
    """Localisation by repeated announcements (the module docstring)."""

    def on_boot(self, ctx):
        params = ctx.params
        self.interval = float(params.get("announce_interval", 0.05))
        self.repeats = int(params.get("announce_repeats", 8))
        self.epoch = -1
        self.left = 0  # announcements still to send
        self.next_send = math.inf
        self.asking = ctx.reset_cause != "power_on"  # rebooted: ask the neighbours
        if self.asking:
            self.next_send = ctx.now

    def on_message(self, ctx, port, msg):
        if type(msg) is LocAnnounce:
            if port == GATEWAY:  # the supervisor's seed: "you are at coord, heading h"
                if ctx.location is not None and msg.epoch == self.epoch:
                    ctx.report_location(msg.epoch, via=port)  # a repeat or a probe: answer
                else:
                    self._learn(ctx, port, msg.coord, msg.heading, msg.epoch)
            else:
                d = (int(msg.port) - msg.heading) % 4
                r, c = msg.coord
                dr, dc = STEP[d]
                self._learn(ctx, port, (r + dr, c + dc), (int(port) - d - 2) % 4, msg.epoch)
        elif type(msg) is LocRequest and ctx.location is not None:
            self._start_gossip(ctx.now)  # a rebooted neighbour asks: tell it again
        elif ctx.polled(msg) and ctx.location is not None:  # the supervisor's LocPoll
            ctx.report_location(msg.epoch)

    def on_tick(self, ctx):
        now = ctx.now
        if now < self.next_send:
            return
        ports = [p for p in ctx.ports if p != GATEWAY]
        loc = ctx.location
        if loc is None:  # rebooted and still unknown: ask
            for p in ports:
                ctx.send(p, LocRequest(0))
            self.next_send = now + self.interval
            return
        for p in ports:
            ctx.send(p, LocAnnounce(loc.coord, loc.heading, Port(p), self.epoch))
        self.left -= 1
        self.next_send = now + self.interval if self.left > 0 else math.inf

    def _learn(self, ctx, port, coord, heading, epoch):
        loc = ctx.location
        if loc is not None and epoch <= self.epoch:
            return  # known already (a repeat, a duplicate, or an older round)
        self.epoch = epoch
        ctx.declare_location(coord, heading)
        ctx.report_location(epoch, via=port)  # back the way the wave came, until a poll
        self._start_gossip(ctx.now)

    def _start_gossip(self, now):
        self.left = self.repeats
        self.next_send = now
