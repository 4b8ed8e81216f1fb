"""The frame-level event log: a row for everything that happened to a frame (``frames.csv``).

Rules: observation only — the log never changes a frame, an order or a random draw, and
with no log (``Network(frame_log=None)``, the default) the network does no logging work at
all. Everything that decides what a row says lives here; the network, its link directions
and its endpoints only call :meth:`FrameLog.arrival`, :meth:`FrameLog.refused`,
:meth:`FrameLog.cancelled` and :meth:`FrameLog.unroutable` where those things happen.

Theory of operation
-------------------
A row is one *event* of one frame copy on one link direction, and the per-fate counts of
the rows equal the network's counters of the same meaning (``Network.counters``):

=================  ============================================  ===================
fate               the event                                     counter
=================  ============================================  ===================
``delivered``      reached the receiver's network layer intact   ``delivered``
``suppressed``     … and was a flood copy already seen           ``suppressed``
``no_route``       … an upcast the relaying cell cannot forward  ``no_route``
                   (or a ``send_up`` before any flood: no link)
``corrupted``      failed the receiver's CRC check               ``crc_rejected``
``decode_error``   passed the CRC, not a valid message           ``decode_errors``
``overrun``        the port's receive buffer was full            ``overruns``
``receiver_down``  arrived at a crashed cell                     ``receiver_down``
``dropped``        lost on the line (``drop``), or cancelled     ``dropped``
                   before it started by a sender crash
``link_down``      lost to a ``link_down`` fault (a partition)   ``link_down``
``queue_full``     refused at the sender: transmit queue full    ``queue_full``
``duplicated``     an extra copy a ``duplicate`` fault made      ``duplicated``
``delayed``        held back by a ``delay`` fault (``delay_s``)  ``delayed``
``reordered``      held back by a ``reorder`` fault              ``reordered``
=================  ============================================  ===================

So a suppressed flood copy has two rows (``delivered``, then ``suppressed``), like the
counters that count it twice; a copy a fault duplicated, delayed or held back has the
fault's row before its arrival row. The rows of what a fault did (lost, duplicated,
delayed, reordered) are logged when the fault decides, as the counters are, so the counts
agree at any moment, frames still in flight included. Rows carry the copy's ``t_start`` (its transmission
started, or was due to) and ``t_end`` (it arrived or was lost; for a refused or cancelled
frame the time of the refusal or the crash), the sending and receiving cell (``supervisor``
for the PC) and own ports (``GATEWAY`` for the gateway link), the application message
type (the payload of a ``Flood`` / ``Geocast`` / ``Upcast``, named in ``wrapper``), the frame's wire
bytes, ``delay_s`` (what faults added to its arrival), the link direction's name and the
copy's frame number on it.

Order: rows are sorted by ``(t_end, link direction, order of logging)`` — within one link
direction the network's own order, so the file is the same whichever cell executor ran the
cells (they may submit frames on different directions in another order).

Filters keep big runs small: ``cells`` (a row is kept if its sender or receiver is one of
them) and ``types`` (application message type names).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from .fate import Fate
from .messages import GATEWAY, MESSAGE_TYPES, WRAPPERS, Flood, Geocast, Port, Upcast

__all__ = ["FRAME_COLUMNS", "MESSAGE_TYPE_NAMES", "FrameLog"]

#: fates of a frame that reached the receiver's network layer: each is also a delivered row
_ALSO_DELIVERED = frozenset((Fate.SUPPRESSED, Fate.NO_ROUTE, Fate.OUT_OF_SCOPE))

#: the columns of ``frames.csv``
FRAME_COLUMNS = (
    "t_start",
    "t_end",
    "src",
    "src_port",
    "dst",
    "dst_port",
    "type",
    "bytes",
    "fate",
    "delay_s",
    "wrapper",
    "link",
    "seq",
)

#: the ``type`` a row can have: every application message type, and ``raw`` (bytes a test
#: sent with ``send_raw``)
MESSAGE_TYPE_NAMES = (
    *(c.__name__ for c in MESSAGE_TYPES.values() if c not in WRAPPERS),
    "raw",
)


def _endpoint_name(ep: Any) -> str:
    cell = getattr(ep, "cell", None)
    return "supervisor" if cell is None else str(cell)


def _port_name(port: Any) -> str:
    if port is None:
        return ""
    if type(port) is Port:
        return port.name
    if port == GATEWAY:
        return "GATEWAY"
    return str(port)


def _kind(msg: Any) -> tuple[str, str]:
    """(application message type, wrapper) of a frame's message."""
    if msg is None:
        return "raw", ""
    tp = type(msg)
    if tp is Flood:
        return type(msg.inner).__name__, "flood"
    if tp is Upcast:
        return type(msg.inner).__name__, "upcast"
    if tp is Geocast:
        return type(msg.inner).__name__, "geocast"
    return tp.__name__, ""


class FrameLog:
    """The rows of ``frames.csv`` (the module docstring). ``cells``: keep only rows whose
    sender or receiver is one of these cell indices (None: every cell); ``types``: keep
    only these application message types (names such as ``"Command"``; None: all)."""

    def __init__(self, cells: Iterable[int] | None = None, types: Iterable[str] | None = None):
        self.cells = None if cells is None else frozenset(int(c) for c in cells)
        self.types = None if types is None else frozenset(str(t) for t in types)
        self._rows: list[tuple] = []

    def __len__(self) -> int:
        return len(self._rows)

    def _keep(self, d, msg_type: str) -> bool:
        if self.types is not None and msg_type not in self.types:
            return False
        if self.cells is not None:
            cells = self.cells
            return getattr(d.src, "cell", None) in cells or getattr(d.dst, "cell", None) in cells
        return True

    def _add(self, d, start, end, msg, nbytes, fates, delay, seq) -> None:
        msg_type, wrapper = _kind(msg)
        if not self._keep(d, msg_type):
            return
        head = (
            start,
            end,
            _endpoint_name(d.src),
            _port_name(d.src_port),
            _endpoint_name(d.dst),
            _port_name(d.dst_port),
            msg_type,
            nbytes,
        )
        tail = (delay, wrapper, d.name, seq)
        rows = self._rows
        for fate in fates:
            rows.append((end, d.id, len(rows), (*head, str(fate), *tail)))

    # --- what the network reports -----------------------------------------------------------
    def arrival(self, tr, t: float, fate: Fate) -> None:
        """The copy ``tr`` (a ``cellnet.links.Transmission``) arrived at ``t``: ``fate``."""
        d = tr.direction
        delay = t - tr.start - 10.0 * tr.nbytes / d.baud
        fates = (fate,) if fate not in _ALSO_DELIVERED else (Fate.DELIVERED, fate)
        self._add(
            d, tr.start, t, tr.msg, tr.nbytes, fates, delay if delay > 1e-12 else None, tr.seq
        )

    def lost(self, d, seq: int, start: float, end: float, msg, nbytes: int, fate: Fate) -> None:
        """A fault lost frame ``seq`` of ``d`` (``fate``: dropped or link_down) when it
        started: logged at once, at ``end`` (when it would have arrived)."""
        self._add(d, start, end, msg, nbytes, (fate,), None, seq)

    def faulted(self, tr, arrival: float) -> None:
        """Faults duplicated, held back or delayed the copy ``tr`` (a
        ``cellnet.links.FaultedTransmission``), arriving at ``arrival``: logged at once, so
        the rows match the counters whenever they are read (the copy's own arrival row
        follows when it arrives)."""
        fates = []
        if tr.copy:
            fates.append(Fate.DUPLICATED)
        if tr.hold > 0.0:
            fates.append(Fate.REORDERED)
        if tr.delay > 0.0:
            fates.append(Fate.DELAYED)
        if fates:
            delay = tr.delay + tr.hold
            self._add(tr.direction, tr.start, arrival, tr.msg, tr.nbytes, fates, delay, tr.seq)

    def refused(self, d, t: float, msg, nbytes: int | None) -> None:
        """Link direction ``d``'s transmit queue refused ``msg`` at ``t``."""
        self._add(d, t, t, msg, nbytes, (Fate.QUEUE_FULL,), None, None)

    def cancelled(self, tr, t: float) -> None:
        """The copy ``tr`` had not started when its sender crashed at ``t``."""
        self._add(tr.direction, tr.start, t, tr.msg, tr.nbytes, (Fate.DROPPED,), None, tr.seq)

    def unroutable(self, endpoint, t: float, msg) -> None:
        """Cell ``endpoint`` had no parent port for a ``send_up`` of ``msg`` at ``t``."""
        msg_type = _kind(msg)[0]
        cell = endpoint.cell
        if self.types is not None and msg_type not in self.types:
            return
        if self.cells is not None and cell not in self.cells:
            return
        row = (t, t, str(cell), "", "supervisor", "", msg_type, None, str(Fate.NO_ROUTE))
        self._rows.append((t, -1 - cell, len(self._rows), (*row, None, "upcast", "", None)))

    # --- reading ----------------------------------------------------------------------------
    def rows(self) -> list[tuple]:
        """Every row (a tuple in :data:`FRAME_COLUMNS` order), sorted (the module docstring)."""
        return [r[3] for r in sorted(self._rows, key=lambda r: (r[0], r[1], r[2]))]

    def counts(self) -> dict[str, int]:
        """Rows per fate."""
        out: dict[str, int] = {}
        for r in self._rows:
            fate = r[3][8]
            out[fate] = out.get(fate, 0) + 1
        return out
