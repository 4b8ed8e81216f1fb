"""Distributed localisation: how each cell learns its grid coordinate and mounting rotation.

Rules: everything that decides a cell's coordinate and heading lives here; no I/O anywhere
(the built-in firmware maps the actions to messages).

Theory of operation (sans-io, in the style of h11)
--------------------------------------------------
Nothing here touches trio, a clock or a network. :class:`Localiser` is one cell's protocol
state machine: the caller feeds it *events* (``seed``, ``receive_announce``, ``receive_ack``,
``receive_request``, ``receive_poll``) and *timer polls* (``poll(now)``), each returning a
list of *actions* (:class:`SendAnnounce`, :class:`SendAck`, :class:`SendRequest`,
:class:`ReportResult`, :class:`ReportConflict`) for the caller to carry out on its ports.
:class:`LocalisationTracker` is the supervisor's side: it collects the results that arrive by
convergecast and knows when every cell is localised. The built-in firmware
(:mod:`firmware.builtin`) maps actions to ``cellnet`` messages.

Frames. Grid coordinates are ``(row, col)``. World directions are indexed like the ports:
N=0 is ``row+1`` (+y), E=1 is ``col+1`` (+x), S=2 is ``row−1``, W=3 is ``col−1``
(:data:`STEP`). A cell mounted with *heading* (rotation) ``h`` — turned ``h·90°`` CCW — has
its own port ``P`` facing world direction ``(P − h) mod 4``.

Rule. A localised cell at ``c`` with heading ``h`` announces on each of its own ports
``P``: "I am at ``c``, heading ``h``, sending on my port ``P``". A cell that hears it on its
own port ``Q`` knows the announcement travelled in world direction ``d = (P − h) mod 4``, so

    my coordinate = c + STEP[d],   my heading k from (Q − k) ≡ d + 2 (mod 4): k = (Q − d − 2) mod 4

(e.g. "at (i, j), sending on my E" heard on my W, both unrotated, ⇒ I am at (i, j+1)).

Robustness to the faults of cellnet (drop, duplicate, reorder, corrupt → CRC drop):

* *Re-announcement with exponential backoff until acknowledged*: per port, the announce is
  re-sent after ``base_interval·2^m`` (capped at ``max_interval``) until a :class:`SendAck`
  from that neighbour arrives. A port whose neighbour never answers (crashed, partitioned)
  keeps being retried at ``max_interval``, so a healed partition or a rebooted neighbour is
  reached within ``max_interval``.
* *Idempotent updates*: hearing the same claim again changes nothing and is re-acknowledged
  (duplicates and retransmissions are harmless; an ack is never a state change).
* *Conflicts*: a localised cell that hears a claim inconsistent with its own coordinate or
  heading (same epoch), or gets an ack whose coordinate is not the expected neighbour's,
  keeps its first result and emits :class:`ReportConflict` (once per distinct claim).
* *Epochs*: the supervisor's seed carries an epoch; a claim from a newer epoch replaces an
  older one (re-localisation), an older one is answered by re-announcing the newer.
* *Reboot*: a cell that boots after a crash (``rebooted=True``, RAM cleared) asks its
  neighbours with :class:`SendRequest` (backoff as above) until it is localised; a localised
  neighbour answers with an immediate announce. (A cold power-on start does not request: the
  wave from the gateway reaches every cell anyway, and silent cells keep the links free.)
* *Completion known to the supervisor*: on every change of result the cell emits
  :class:`ReportResult` (sent by convergecast to the supervisor); it repeats it with backoff
  ``report_interval·2^m`` up to ``max_reports`` times, or until the supervisor confirms with
  ``receive_poll(epoch, confirmed=True)``; a supervisor poll naming the cell (or all cells)
  makes it report again (``max_reports`` more times). The supervisor polls for the missing
  cells with backoff (1 s doubling to ``poll_interval``, and never while new results are
  still arriving: ``poll_quiet``) until complete; each poll is a
  flood, so it also repairs the flood tree along which the convergecast travels. The :class:`LocalisationTracker` counts distinct cells; cells cut
  off by a partition never report and are listed by :attr:`LocalisationTracker.unlocalised`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

__all__ = [
    "STEP",
    "LocalisationTracker",
    "Localiser",
    "ReportConflict",
    "ReportResult",
    "SendAck",
    "SendAnnounce",
    "SendRequest",
    "neighbour_claim",
    "port_direction",
]

#: World-direction grid steps (drow, dcol), indexed N=0, E=1, S=2, W=3.
STEP: tuple[tuple[int, int], ...] = ((1, 0), (0, 1), (-1, 0), (0, -1))


def port_direction(port: int, heading: int) -> int:
    """World direction (0..3) faced by own port ``port`` of a cell with heading ``heading``."""
    return (int(port) - int(heading)) % 4


def neighbour_claim(
    coord: tuple[int, int], heading: int, sent_port: int, heard_port: int
) -> tuple[tuple[int, int], int]:
    """What an announcement implies for its receiver: (coordinate, heading)."""
    d = port_direction(sent_port, heading)
    dr, dc = STEP[d]
    return (int(coord[0]) + dr, int(coord[1]) + dc), (int(heard_port) - d - 2) % 4


# --------------------------------------------------------------------------- actions


@dataclass(frozen=True, slots=True)
class SendAnnounce:
    """Send "I am at coord with heading, sending on my port" on ``port``."""

    port: int
    coord: tuple[int, int]
    heading: int
    epoch: int


@dataclass(frozen=True, slots=True)
class SendAck:
    """Acknowledge on ``port``: "I am at coord, I heard you on my port ``port``"."""

    port: int
    coord: tuple[int, int]
    epoch: int


@dataclass(frozen=True, slots=True)
class SendRequest:
    """Ask the neighbour on ``port`` to announce itself (sent by a rebooted cell)."""

    port: int


@dataclass(frozen=True, slots=True)
class ReportResult:
    """Tell the supervisor (convergecast): this cell is at coord with heading, epoch."""

    coord: tuple[int, int]
    heading: int
    epoch: int


@dataclass(frozen=True, slots=True)
class ReportConflict:
    """Tell the supervisor: a claim heard on ``port`` contradicts this cell's own result."""

    port: int
    claimed_coord: tuple[int, int]
    claimed_heading: int
    own_coord: tuple[int, int]
    own_heading: int
    epoch: int


Action = SendAnnounce | SendAck | SendRequest | ReportResult | ReportConflict


def _check_interval(name: str, value) -> float:
    if type(value) is float and 0.0 < value < math.inf:  # the common case, checked at once
        return value
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _check_coord(name: str, coord) -> tuple[int, int]:
    try:
        r, c = coord
        out = (int(r), int(c))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a (row, col) pair of ints, got {coord!r}") from exc
    if out != (r, c):
        raise ValueError(f"{name} must be a (row, col) pair of ints, got {coord!r}")
    return out


class _Timer:
    """Exponential-backoff retransmission timer."""

    __slots__ = ("base", "cap", "due", "interval")

    def __init__(self, base: float, cap: float, now: float) -> None:
        self.base = base
        self.cap = cap
        self.interval = base
        self.due = now  # fire at the next poll

    def fire(self, now: float) -> None:
        self.due = now + self.interval
        self.interval = min(self.cap, self.interval * 2.0)


class Localiser:
    """One cell's localisation state machine (see the module docstring).

    Parameters
    ----------
    ports : the cell's own ports that have a link (ints 0..3 or cellnet.Port)
    rebooted : True after a crash reboot: ask neighbours (:class:`SendRequest`)
    base_interval, max_interval : announce/request backoff [s]
    report_interval, max_reports : result re-report backoff [s] and number of reports

    Public state: ``coord`` ((row, col) or None), ``heading`` (0..3 or None), ``epoch``
    (−1 before the first result), ``localised``, ``parent`` (the port the result came from;
    None when seeded — following parents leads to the gateway: the localisation wave is a
    spanning tree), ``acked`` (ports that acknowledged),
    ``conflicts`` (list of :class:`ReportConflict` emitted), counters ``sent`` (by kind).
    """

    def __init__(
        self,
        ports: Iterable[int],
        *,
        rebooted: bool = False,
        base_interval: float = 0.05,
        max_interval: float = 1.0,
        report_interval: float = 0.25,
        max_reports: int = 6,
        now: float = 0.0,
    ) -> None:
        self.ports = tuple(sorted(int(p) for p in ports))
        if any(p not in (0, 1, 2, 3) for p in self.ports) or len(set(self.ports)) != len(
            self.ports
        ):
            raise ValueError(f"ports must be distinct values in 0..3, got {self.ports!r}")
        self.base_interval = _check_interval("base_interval", base_interval)
        self.max_interval = _check_interval("max_interval", max_interval)
        self.report_interval = _check_interval("report_interval", report_interval)
        if not (isinstance(max_reports, int) and max_reports >= 1):
            raise ValueError(f"max_reports must be an int >= 1, got {max_reports!r}")
        self.max_reports = max_reports
        self.coord: tuple[int, int] | None = None
        self.heading: int | None = None
        self.epoch = -1
        self.parent: int | None = None
        self.acked: set[int] = set()
        self.conflicts: list[ReportConflict] = []
        self._conflict_keys: set[tuple] = set()
        self._announce: dict[int, _Timer] = {}
        self._request: dict[int, _Timer] = {}
        if rebooted:
            for p in self.ports:
                self._request[p] = _Timer(self.base_interval, self.max_interval, now)
        self._report_due: float | None = None
        self._report_interval = self.report_interval
        self._reports_left = 0
        self.sent = {"announce": 0, "ack": 0, "request": 0, "report": 0, "conflict": 0}
        self.localised_at: float | None = None

    @property
    def localised(self) -> bool:
        return self.coord is not None

    # --- internals ------------------------------------------------------------------------
    def _adopt(self, coord, heading, epoch, now, skip_port=None) -> list[Action]:
        self.coord = (int(coord[0]), int(coord[1]))
        self.heading = int(heading) % 4
        self.epoch = int(epoch)
        self.parent = skip_port  # None when seeded by the supervisor
        self.localised_at = now
        self.acked = set()
        self._request.clear()
        self._announce = {p: _Timer(self.base_interval, self.max_interval, now) for p in self.ports}
        if skip_port is not None and skip_port in self._announce:
            # the neighbour on this port told us where it is: it is localised already
            del self._announce[skip_port]
            self.acked.add(skip_port)
        self._reports_left = self.max_reports
        self._report_interval = self.report_interval
        self._report_due = now
        return self.poll(now)

    def _conflict(self, port, claimed_coord, claimed_heading) -> list[Action]:
        key = (port, tuple(claimed_coord), claimed_heading, self.epoch)
        if key in self._conflict_keys:
            return []
        self._conflict_keys.add(key)
        c = ReportConflict(
            port, tuple(claimed_coord), claimed_heading, self.coord, self.heading, self.epoch
        )
        self.conflicts.append(c)
        self.sent["conflict"] += 1
        return [c]

    def _ack(self, port) -> SendAck:
        self.sent["ack"] += 1
        return SendAck(port, self.coord, self.epoch)

    # --- events ---------------------------------------------------------------------------
    def seed(self, coord, heading: int, epoch: int, now: float) -> list[Action]:
        """The supervisor tells this (gateway) cell its coordinate and heading."""
        coord = _check_coord("coord", coord)
        if heading not in (0, 1, 2, 3):
            raise ValueError(f"heading must be in 0..3, got {heading!r}")
        if not self.localised or epoch > self.epoch:
            return self._adopt(coord, heading, epoch, now)
        if epoch < self.epoch:
            return []
        if (coord, heading) != (self.coord, self.heading):
            return self._conflict(-1, coord, heading)
        # duplicate seed (the supervisor had no answer yet): report again
        self._reports_left = max(self._reports_left, 1)
        self._report_due = now
        return self.poll(now)

    def receive_announce(
        self, port: int, coord, heading: int, sent_port: int, epoch: int, now: float
    ) -> list[Action]:
        """A neighbour's announcement heard on own port ``port``."""
        port = int(port)
        my_coord, my_heading = neighbour_claim(coord, heading, sent_port, port)
        if not self.localised or epoch > self.epoch:
            return [*self._adopt(my_coord, my_heading, epoch, now, skip_port=port), self._ack(port)]
        if epoch < self.epoch:
            # stale neighbour: make sure it hears our newer claim
            self._announce[port] = _Timer(self.base_interval, self.max_interval, now)
            self.acked.discard(port)
            return [self._ack(port), *self.poll(now)]
        out: list[Action] = []
        if (my_coord, my_heading) != (self.coord, self.heading):
            out += self._conflict(port, my_coord, my_heading)
        else:
            # the neighbour is localised: no need to keep announcing to it
            self._announce.pop(port, None)
            self.acked.add(port)
        out.append(self._ack(port))
        return out

    def receive_ack(self, port: int, coord, epoch: int, now: float) -> list[Action]:
        """The neighbour on own port ``port`` acknowledged our announcement."""
        port = int(port)
        if not self.localised or epoch < self.epoch:
            return []
        d = port_direction(port, self.heading)
        expect = (self.coord[0] + STEP[d][0], self.coord[1] + STEP[d][1])
        if epoch == self.epoch and tuple(coord) != expect:
            return self._conflict(port, tuple(coord), -1)
        self._announce.pop(port, None)
        self.acked.add(port)
        return []

    def receive_request(self, port: int, now: float) -> list[Action]:
        """The neighbour on ``port`` (rebooted) asks us to announce."""
        port = int(port)
        if not self.localised or port not in self.ports:
            return []
        self.acked.discard(port)
        self._announce[port] = _Timer(self.base_interval, self.max_interval, now)
        return self.poll(now)

    def receive_poll(
        self, epoch: int, cells: Iterable[int] | None, me: int, now: float, confirmed=False
    ) -> list[Action]:
        """A supervisor poll: ``confirmed`` = "your result is known, stop re-reporting";
        otherwise re-report if ``me`` is listed (``cells=None`` lists everyone)."""
        if confirmed:
            if epoch == self.epoch:
                self._reports_left = 0
                self._report_due = None
            return []
        if not self.localised or (cells is not None and me not in set(cells)):
            return []
        self._reports_left = self.max_reports
        self._report_interval = self.report_interval
        self._report_due = now
        return self.poll(now)

    # --- timers ---------------------------------------------------------------------------
    def poll(self, now: float) -> list[Action]:
        """Actions due at ``now`` (retransmissions, requests, reports)."""
        out: list[Action] = []
        if self._announce:
            for p, timer in self._announce.items():
                if timer.due <= now:
                    timer.fire(now)
                    self.sent["announce"] += 1
                    out.append(SendAnnounce(p, self.coord, self.heading, self.epoch))
        elif self._request:
            for p, timer in self._request.items():
                if timer.due <= now:
                    timer.fire(now)
                    self.sent["request"] += 1
                    out.append(SendRequest(p))
        if self._report_due is not None and self._report_due <= now and self._reports_left > 0:
            self._reports_left -= 1
            self.sent["report"] += 1
            out.append(ReportResult(self.coord, self.heading, self.epoch))
            if self._reports_left:
                self._report_due = now + self._report_interval
                self._report_interval *= 2.0
            else:
                self._report_due = None
        return out

    def next_deadline(self) -> float | None:
        """Earliest time at which :meth:`poll` would do something (None: nothing pending)."""
        best = None  # the announce timers', or without any the request timers', and the report's
        for t in (self._announce or self._request).values():
            if best is None or t.due < best:
                best = t.due
        due = self._report_due
        if due is not None and self._reports_left > 0 and (best is None or due < best):
            best = due
        return best


# --------------------------------------------------------------------------- supervisor side


@dataclass
class LocalisationTracker:
    """Supervisor-side collector of localisation results (sans-io).

    ``expected``: the cell ids the supervisor expects (e.g. ``range(n_cells)``). Feed it
    :meth:`on_result` / :meth:`on_conflict` for every report that arrives; it records the
    latest result per cell, when the set first became complete (``converged_at``), and lists
    the unlocalised cells. :meth:`seed_due` tells the supervisor when to (re)send the seed to
    a gateway (exponential backoff until that gateway's own result has arrived) and
    :meth:`poll_due` when to broadcast a poll for missing cells.

    ``gateway``: the gateway cell, or ``gateways``: several (each is seeded on its own; the
    results of every gateway's cells count alike: a cell is a cell, whichever gateway its
    result came through).
    """

    expected: Iterable[int]
    gateway: int = 0
    gateways: Iterable[int] | None = None
    epoch: int = 1
    seed_interval: float = 0.25
    seed_max_interval: float = 4.0
    poll_interval: float = 2.0
    #: a poll waits until no new result has arrived for this long [s]
    poll_quiet: float = 0.5
    results: dict[int, tuple[tuple[int, int], int]] = field(default_factory=dict)
    result_times: dict[int, float] = field(default_factory=dict)
    #: per cell, the gateway its result (as now recorded) first came through, where known
    result_gateways: dict[int, int] = field(default_factory=dict)
    #: with several gateways, each gateway is probed (its seed sent again: a localised
    #: gateway cell answers with its result) every ``probe_interval`` s once its result is in
    probe_interval: float = 0.5
    #: per gateway, when anything last came up through it [s]
    heard_at: dict[int, float] = field(default_factory=dict)
    conflicts: list[tuple[int, ReportConflict]] = field(default_factory=list)
    converged_at: float | None = None
    reports: int = 0

    def __post_init__(self) -> None:
        self.expected = frozenset(int(c) for c in self.expected)
        gws = (self.gateway,) if self.gateways is None else tuple(int(g) for g in self.gateways)
        if not gws or len(set(gws)) != len(gws):
            raise ValueError(f"gateways must be distinct cells, at least one, got {gws!r}")
        for g in gws:
            if g not in self.expected:
                raise ValueError(f"gateway {g!r} is not among the expected cells")
        self.gateways = gws
        self.gateway = gws[0]
        # per gateway: when its seed is next due (None: its result is in), and the backoff
        self._seed_due: dict[int, float | None] = dict.fromkeys(gws, 0.0)
        self._seed_iv = dict.fromkeys(gws, float(self.seed_interval))
        # per gateway: when it is next probed (None: not yet localised, or one gateway)
        self._probe_due: dict[int, float | None] = dict.fromkeys(gws)
        # polls (which also rebuild the flood tree the convergecast needs) start after 1 s
        # and back off to poll_interval
        self._poll_iv = min(1.0, float(self.poll_interval))
        self._poll_due: float | None = self._poll_iv
        self._last_new: float | None = None  # when the last new result arrived

    # events
    def on_result(
        self, cell: int, coord, heading: int, epoch: int, now: float, gateway: int | None = None
    ) -> None:
        """A result arrived at ``now`` (``gateway``: the cell it came up through, if known)."""
        self.reports += 1
        cell = int(cell)
        if gateway is not None:
            self.heard(gateway, now)
        if epoch != self.epoch or cell not in self.expected:
            return
        new = ((int(coord[0]), int(coord[1])), int(heading) % 4)
        if self.results.get(cell) != new:
            self.results[cell] = new
            self.result_times[cell] = now
            if gateway is not None:
                self.result_gateways[cell] = int(gateway)
            self._last_new = now
        if cell in self._seed_due:
            if self._seed_due[cell] is not None and len(self.gateways) > 1:
                self._probe_due[cell] = now + self.probe_interval
            self._seed_due[cell] = None
        if self.converged_at is None and self.complete:
            self.converged_at = now

    def on_conflict(self, cell: int, conflict: ReportConflict, now: float) -> None:
        self.conflicts.append((int(cell), conflict))

    def forget(self, cell: int) -> None:
        """A cell is known to have rebooted: its old result no longer holds until re-reported."""
        self.results.pop(int(cell), None)

    # timers
    def seed_due(self, now: float, gateway: int | None = None) -> bool:
        """True when the supervisor should (re)send the seed to ``gateway`` (default the
        first gateway) now."""
        g = self.gateway if gateway is None else int(gateway)
        due = self._seed_due[g]
        if due is None or now < due:
            return False
        iv = self._seed_iv[g]
        self._seed_due[g] = now + iv
        self._seed_iv[g] = min(self.seed_max_interval, iv * 2.0)
        return True

    def heard(self, gateway: int, now: float) -> None:
        """Something came up through ``gateway`` at ``now`` (its link carries traffic up)."""
        self.heard_at[int(gateway)] = now

    def probe_due(self, now: float, gateway: int) -> bool:
        """True when the supervisor should probe ``gateway`` now (send its seed again: the
        localised gateway cell answers with its result). Only with several gateways, every
        ``probe_interval`` once that gateway's result is in."""
        g = int(gateway)
        due = self._probe_due.get(g)
        if due is None or now < due:
            return False
        self._probe_due[g] = now + self.probe_interval
        return True

    def live_gateways(self, now: float) -> set[int]:
        """The gateways something came up through in the last ``2.5 probe_interval`` s (two
        unanswered probes and a round trip): with several gateways, the ones a command may
        enter at (a gateway whose link or cell has failed goes quiet)."""
        window = 2.5 * self.probe_interval
        return {g for g, t in self.heard_at.items() if now - t <= window}

    def poll_due(self, now: float) -> list[int] | None:
        """Missing cells to poll now (a list, possibly long), or None when not due.

        While new results keep arriving (the last one less than ``poll_quiet`` ago) the
        poll waits: the missing results are most likely in flight behind them, queued at
        the gateway link, and a poll of many cells (every cell, beyond 31) would only make
        every cell send its result again into the same queue."""
        if self._poll_due is None or now < self._poll_due or self.complete:
            return None
        last = self._last_new
        if last is not None and now - last < self.poll_quiet:
            self._poll_due = last + self.poll_quiet
            return None
        self._poll_iv = min(float(self.poll_interval), self._poll_iv * 2.0)
        self._poll_due = now + self._poll_iv
        return self.unlocalised

    # queries
    @property
    def complete(self) -> bool:
        # the count first: asked at every result, the subset test alone made the run
        # quadratic in the number of cells (results holds expected cells only, as
        # on_result keeps it, so the subset test runs once the count is reached)
        results = self.results
        return len(results) >= len(self.expected) and self.expected.issubset(results)

    @property
    def unlocalised(self) -> list[int]:
        return sorted(self.expected.difference(self.results))

    def summary(self, true_coords=None, true_headings=None) -> dict:
        """docs/architecture.md ``localisation`` block: cells_total, cells_correct, converged_at_s
        (+ unlocalised, conflicts). ``true_coords`` maps cell -> (row, col) (sequence or
        dict); ``true_headings`` likewise (default all 0)."""
        correct = 0
        if true_coords is not None:
            for cell, (coord, heading) in self.results.items():
                tc = tuple(int(v) for v in true_coords[cell])
                th = 0 if true_headings is None else int(true_headings[cell]) % 4
                correct += coord == tc and heading == th
        return {
            "cells_total": len(self.expected),
            "cells_correct": correct if true_coords is not None else len(self.results),
            "converged_at_s": self.converged_at,
            "unlocalised": self.unlocalised,
            "conflicts": len(self.conflicts),
        }
