"""Typed, immutable messages exchanged by cells and the supervisor.

Rules: every message that crosses a link is defined here, with its wire ``TAG`` (never
reused) and the kind of every field; a message is valid by construction, and the kinds of
:data:`KINDS` are the only checks a field gets.

Theory of operation: every message is a frozen dataclass whose class carries a wire
``TAG`` and a ``SCHEMA`` — the ordered list of its fields with a *kind* each (``u8``,
``u32``, ``f32``, ``port``, ``coord`` ...). The constructor checks and normalises every field
against its kind (ints must be ints and in range, floats finite, tuples of the right length,
ports 0..3; floats are rounded to single precision, the wire format, so that a round trip
is exact) and raises :class:`~cellnet.errors.MessageError` (a ``ValueError``) naming the
field. ``cellnet.codec`` uses the same schema to write a message as a positional msgpack
array ``[SCHEMA_VERSION, TAG, field0, field1, ...]`` and, on decoding, hands the fields back
to the constructor, so decoding validates exactly as construction does.

Application messages: :class:`LocAnnounce`, :class:`LocAck`, :class:`LocRequest` (the
localisation exchange between neighbours); :class:`LocResult`, :class:`LocResultAck`,
:class:`LocResults`, :class:`LocResultsAck` (the hop-by-hop relay of localisation results
towards the supervisor, ``firmware.relay``), :class:`LocConflict` (a cell's conflict
report) and :class:`LocPoll` (the supervisor's poll for missing results);
:class:`Command` (the supervisor's broadcast: sequence number, object id and pose, desired
uniform-field velocity, rotational command — paper §4, eq. 53, 59, 65, 67-70),
:class:`Report` (a cell's report: presence change, counters, or what a user firmware
likes), :class:`Heartbeat` and :class:`UserMessage` (an opaque application payload for user
protocols).

Kinds (:data:`KINDS`): ``u8`` ``u16`` ``u32``; ``origin`` (a cell id or
``SUPERVISOR``); ``f32``; ``bool``; ``port`` (0..3, a :class:`Port`); ``port_or_gateway``
(also 4, ``GATEWAY``); ``heading`` (0..3); ``heading_or_unknown`` (also -1); ``coord``
(row, col); ``pose`` and ``vec2`` (3 / 2 floats); ``counters`` and ``cells`` (at most 32
u32); ``results`` (at most 32 ``(cell, coord, heading)``); ``bytes`` (at most 1024);
``msg`` (an application message, inside a wrapper).

Network-layer wrappers, handled by the endpoints themselves and never seen by firmware:
:class:`Flood` (broadcast from the gateway, duplicate-suppressed by ``(origin, seq)``),
:class:`Geocast` (the same, scoped to a rectangle of grid coordinates) and :class:`Upcast`
(convergecast from a cell to the supervisor along the flood tree): :data:`WRAPPERS`.

``Port`` is a cell's OWN port label (N, E, S, W in its mounting frame). ``GATEWAY`` is the
pseudo-port through which the gateway cell talks to the supervisor; it is not a ``Port``
member, so ``for p in Port`` visits only the four neighbour ports.
"""

from __future__ import annotations

import math
import numbers
import struct
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, ClassVar

from .errors import MessageError

__all__ = [
    "GATEWAY",
    "MAX_CELLS",
    "MAX_COUNTERS",
    "MAX_PAYLOAD",
    "MAX_RESULTS",
    "MESSAGE_TYPES",
    "SUPERVISOR",
    "WRAPPERS",
    "Command",
    "Flood",
    "Gateway",
    "Geocast",
    "Heartbeat",
    "LocAck",
    "LocAnnounce",
    "LocConflict",
    "LocPoll",
    "LocRequest",
    "LocResult",
    "LocResultAck",
    "LocResults",
    "LocResultsAck",
    "Message",
    "Port",
    "Report",
    "ReportKind",
    "RotMode",
    "Upcast",
    "UserMessage",
]

U8 = (0, 0xFF)
U16 = (0, 0xFFFF)
U32 = (0, 0xFFFFFFFF)
I32 = (-(2**31), 2**31 - 1)
MAX_PAYLOAD = 1024  # bytes in a UserMessage payload
MAX_COUNTERS = 32  # entries in Report.counters
MAX_CELLS = 32  # cell ids in LocPoll.cells
MAX_RESULTS = 32  # results in LocResults.results
SUPERVISOR = -1  # the ``origin`` of floods sent by the supervisor


class Port(IntEnum):
    """A cell's own port label, in its own mounting frame."""

    N = 0
    E = 1
    S = 2
    W = 3


class Gateway(IntEnum):
    """The pseudo-port of the gateway link (supervisor <-> gateway cell)."""

    GATEWAY = 4


GATEWAY = Gateway.GATEWAY


class ReportKind(IntEnum):
    PRESENCE = 0  # presence-sensor change: ``present``
    LOCALISATION = 1  # a user firmware's localisation result: ``coord``, ``heading``
    COUNTERS = 2  # fault / network counters: ``counters``
    USER = 3  # anything else: ``counters`` as the application likes


class RotMode(IntEnum):
    NONE = 0  # translation only (uniform field, eq. 53)
    COMPUTED = 1  # computed rotational field (eq. 59)
    KINEMATIC = 2  # kinematic rotational field (eq. 65)


def _int(name: str, v: Any, lo: int, hi: int) -> int:
    if type(v) is int and lo <= v <= hi:  # the common case (a bool is not an int here)
        return v
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise MessageError(f"{name} must be an int, got {type(v).__name__}")
    v = int(v)
    if not lo <= v <= hi:
        raise MessageError(f"{name} must be in [{lo}, {hi}], got {v}")
    return v


_F32 = struct.Struct("<f")


def _float(name: str, v: Any) -> float:
    """A finite float, rounded to the nearest single-precision value (the wire format)."""
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise MessageError(f"{name} must be a float, got {type(v).__name__}")
    f = float(v)
    if not math.isfinite(f):
        raise MessageError(f"{name} must be finite, got {f}")
    try:
        return _F32.unpack(_F32.pack(f))[0]
    except OverflowError:
        raise MessageError(f"{name} out of single-precision range, got {f}") from None


def _seq(name: str, v: Any, n: int | None, maxlen: int = 0) -> tuple:
    if not isinstance(v, (tuple, list)):
        raise MessageError(f"{name} must be a tuple, got {type(v).__name__}")
    if n is not None and len(v) != n:
        raise MessageError(f"{name} must have {n} elements, got {len(v)}")
    if n is None and len(v) > maxlen:
        raise MessageError(f"{name} must have at most {maxlen} elements, got {len(v)}")
    return tuple(v)


def _bool(name: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise MessageError(f"{name} must be a bool, got {type(v).__name__}")
    return v


def _coord(name: str, v: Any) -> tuple[int, int]:
    t = _seq(name, v, 2)
    r, c = t
    lo, hi = I32
    if type(r) is int and type(c) is int and lo <= r <= hi and lo <= c <= hi:
        return t  # (what the checks below return: the same ints)
    return (_int(f"{name}[0]", t[0], *I32), _int(f"{name}[1]", t[1], *I32))


def _floats(name: str, v: Any, n: int) -> tuple[float, ...]:
    t = _seq(name, v, n)
    return tuple(_float(f"{name}[{i}]", x) for i, x in enumerate(t))


def _u32s(name: str, v: Any, maxlen: int) -> tuple[int, ...]:
    t = _seq(name, v, None, maxlen)
    return tuple(_int(f"{name}[{i}]", x, *U32) for i, x in enumerate(t))


def _bytes(name: str, v: Any) -> bytes:
    if not isinstance(v, (bytes, bytearray, memoryview)):
        raise MessageError(f"{name} must be bytes, got {type(v).__name__}")
    b = bytes(v)
    if len(b) > MAX_PAYLOAD:
        raise MessageError(f"{name} must be at most {MAX_PAYLOAD} bytes, got {len(b)}")
    return b


def _port_or_gateway(name: str, v: Any) -> Port | Gateway:
    p = _int(name, v, 0, 4)
    return GATEWAY if p == GATEWAY else Port(p)


def _results(name: str, v: Any) -> tuple[tuple[int, tuple[int, int], int], ...]:
    out = []
    for i, entry in enumerate(_seq(name, v, None, MAX_RESULTS)):
        e = _seq(f"{name}[{i}]", entry, 3)
        out.append(
            (
                _int(f"{name}[{i}][0]", e[0], *U32),
                _coord(f"{name}[{i}][1]", e[1]),
                _int(f"{name}[{i}][2]", e[2], 0, 3),
            )
        )
    return tuple(out)


def _inner(name: str, v: Any) -> Message:
    if not isinstance(v, Message) or isinstance(v, WRAPPERS):
        raise MessageError(f"{name} must be an application message, got {type(v).__name__}")
    return v


#: field kind -> its check: ``check(field name, value)`` returns the normalised value or
#: raises MessageError naming the field
KINDS: dict[str, Callable[[str, Any], Any]] = {
    "u8": lambda name, v: _int(name, v, *U8),
    "u16": lambda name, v: _int(name, v, *U16),
    "u32": lambda name, v: _int(name, v, *U32),
    "origin": lambda name, v: _int(name, v, SUPERVISOR, I32[1]),  # a cell or SUPERVISOR
    "f32": _float,
    "bool": _bool,
    "port": lambda name, v: v if type(v) is Port else Port(_int(name, v, 0, 3)),
    "port_or_gateway": _port_or_gateway,  # a Port, or GATEWAY (4)
    "heading": lambda name, v: _int(name, v, 0, 3),
    "heading_or_unknown": lambda name, v: _int(name, v, -1, 3),  # -1: unknown
    "coord": _coord,  # (row, col), i32 each
    "pose": lambda name, v: _floats(name, v, 3),
    "vec2": lambda name, v: _floats(name, v, 2),
    "counters": lambda name, v: _u32s(name, v, MAX_COUNTERS),
    "cells": lambda name, v: _u32s(name, v, MAX_CELLS),  # cell ids
    "results": _results,  # ((cell, coord, heading), ...)
    "bytes": _bytes,
    "msg": _inner,  # an application message (not a network-layer wrapper)
}


class Message:
    """Base class of all messages (frozen dataclasses with a ``TAG`` and a ``SCHEMA``)."""

    __slots__ = ()
    TAG: ClassVar[int]
    SCHEMA: ClassVar[tuple[tuple[str, str], ...]]

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        schema = getattr(cls, "SCHEMA", None)
        if schema is not None:  # each field's check and the name its messages give it
            cls._checks = tuple((name, f"{cls.__name__}.{name}", KINDS[k]) for name, k in schema)
            cls._field_names = tuple(name for name, _ in schema)

    def __post_init__(self) -> None:
        for name, label, check in self._checks:
            value = getattr(self, name)
            checked = check(label, value)
            if checked is not value:  # normalised (e.g. a list to a tuple, an IntEnum to int)
                object.__setattr__(self, name, checked)

    @classmethod
    def trusted(cls, *values: Any) -> Message:
        """Build a message from field values (in ``SCHEMA`` order) whose fields are
        already validated: no check is made.

        The fast path for values known to be valid — fields copied from a received (hence
        validated) message plus constants known to be in range, e.g. a forwarded wrapper or
        a relay acknowledgement. The caller vouches for every value: given the same values,
        the result equals, field for field and type for type, what the validating
        constructor builds (tests/test_cellnet_fastpaths.py checks the callers' cases)."""
        obj = object.__new__(cls)
        setattr_ = object.__setattr__
        for name, v in zip(cls._field_names, values, strict=True):
            setattr_(obj, name, v)
        return obj


@dataclass(frozen=True, slots=True)
class LocAnnounce(Message):
    """Localisation: "I am at ``coord``, mounted with rotation ``heading``, talking on my own
    port ``port``" (``epoch`` distinguishes localisation rounds)."""

    coord: tuple[int, int]
    heading: int
    port: Port
    epoch: int = 0
    TAG: ClassVar[int] = 1
    SCHEMA: ClassVar = (
        ("coord", "coord"),
        ("heading", "heading"),
        ("port", "port"),
        ("epoch", "u32"),
    )


@dataclass(frozen=True, slots=True)
class LocAck(Message):
    """Localisation: acknowledge an announce from ``coord`` received on my own port ``port``."""

    coord: tuple[int, int]
    port: Port
    epoch: int = 0
    TAG: ClassVar[int] = 2
    SCHEMA: ClassVar = (("coord", "coord"), ("port", "port"), ("epoch", "u32"))


@dataclass(frozen=True, slots=True)
class LocRequest(Message):
    """Localisation: "where are you?" from an unlocalised (e.g. rebooted) cell."""

    epoch: int = 0
    TAG: ClassVar[int] = 3
    SCHEMA: ClassVar = (("epoch", "u32"),)


@dataclass(frozen=True, slots=True)
class _LocResultFields(Message):
    """The fields of one localisation result: cell ``cell`` is at ``coord`` with heading
    ``heading`` (round ``epoch``)."""

    cell: int
    coord: tuple[int, int]
    heading: int
    epoch: int
    SCHEMA: ClassVar = (
        ("cell", "u32"),
        ("coord", "coord"),
        ("heading", "heading"),
        ("epoch", "u32"),
    )


@dataclass(frozen=True, slots=True)
class LocResult(_LocResultFields):
    """Localisation result relay: "cell ``cell`` is at ``coord`` with heading ``heading``
    (round ``epoch``)", sent one hop towards the supervisor (to the parent port)."""

    TAG: ClassVar[int] = 8


@dataclass(frozen=True, slots=True)
class LocResultAck(_LocResultFields):
    """Localisation result relay: the hop's acknowledgement of the :class:`LocResult` with
    these very fields, sent back on the link it came in on."""

    TAG: ClassVar[int] = 9


@dataclass(frozen=True, slots=True)
class LocResults(Message):
    """Localisation result relay: a batch of results of round ``epoch``, ``results`` =
    ``((cell, coord, heading), ...)`` (at most 32), numbered ``seq`` by the relay that
    sends it (its batches on this link are acknowledged by that number)."""

    seq: int
    epoch: int
    results: tuple[tuple[int, tuple[int, int], int], ...]
    TAG: ClassVar[int] = 10
    SCHEMA: ClassVar = (("seq", "u32"), ("epoch", "u32"), ("results", "results"))


@dataclass(frozen=True, slots=True)
class LocResultsAck(Message):
    """Localisation result relay: the hop's acknowledgement of batch ``seq``."""

    seq: int
    TAG: ClassVar[int] = 11
    SCHEMA: ClassVar = (("seq", "u32"),)


@dataclass(frozen=True, slots=True)
class LocConflict(Message):
    """Localisation, to the supervisor: cell ``cell`` (at ``own_coord`` with ``own_heading``
    in round ``epoch``) heard a claim that contradicts it on its own ``port`` (``GATEWAY``:
    the supervisor's seed) — ``claimed_coord`` with ``claimed_heading`` (-1: unknown, when
    the claim came from an acknowledgement, which carries no heading)."""

    cell: int
    epoch: int
    port: int
    claimed_coord: tuple[int, int]
    claimed_heading: int
    own_coord: tuple[int, int]
    own_heading: int
    TAG: ClassVar[int] = 12
    SCHEMA: ClassVar = (
        ("cell", "u32"),
        ("epoch", "u32"),
        ("port", "port_or_gateway"),
        ("claimed_coord", "coord"),
        ("claimed_heading", "heading_or_unknown"),
        ("own_coord", "coord"),
        ("own_heading", "heading"),
    )


@dataclass(frozen=True, slots=True)
class LocPoll(Message):
    """Localisation, the supervisor's broadcast poll for round ``epoch``: the cells listed
    in ``cells`` (at most 32 ids), or every cell if ``everyone``, report their result
    again. A poll that lists nobody is harmless; being a flood, it builds the tree the
    convergecast travels along."""

    epoch: int
    everyone: bool = False
    cells: tuple[int, ...] = ()
    TAG: ClassVar[int] = 13
    SCHEMA: ClassVar = (("epoch", "u32"), ("everyone", "bool"), ("cells", "cells"))


@dataclass(frozen=True, slots=True)
class Command(Message):
    """The supervisor's command broadcast (paper §4, eq. 67-70): sequence number, the object
    and its measured pose (x, y, theta; m, rad) at time ``t``, the desired uniform-field
    velocity (vx, vy; m/s, eq. 53) and the rotational command (``rot_mode`` a
    :class:`RotMode`; ``rot_command`` the torque of eq. 59 or the desired rate of eq. 65)."""

    seq: int
    object_id: int
    pose: tuple[float, float, float]
    velocity: tuple[float, float]
    rot_mode: int = RotMode.NONE
    rot_command: float = 0.0
    t: float = 0.0
    TAG: ClassVar[int] = 4
    SCHEMA: ClassVar = (
        ("seq", "u32"),
        ("object_id", "u8"),
        ("pose", "pose"),
        ("velocity", "vec2"),
        ("rot_mode", "u8"),
        ("rot_command", "f32"),
        ("t", "f32"),
    )


@dataclass(frozen=True, slots=True)
class Report(Message):
    """A cell's report to the supervisor. ``kind`` is a :class:`ReportKind`; the fields that
    do not apply to the kind keep their defaults."""

    cell: int
    kind: int
    present: bool = False
    coord: tuple[int, int] = (0, 0)
    heading: int = 0
    counters: tuple[int, ...] = ()
    t: float = 0.0
    TAG: ClassVar[int] = 5
    SCHEMA: ClassVar = (
        ("cell", "u32"),
        ("kind", "u8"),
        ("present", "bool"),
        ("coord", "coord"),
        ("heading", "heading"),
        ("counters", "counters"),
        ("t", "f32"),
    )


@dataclass(frozen=True, slots=True)
class Heartbeat(Message):
    """Liveness: cell ``cell`` is up; ``counter`` increments per heartbeat."""

    cell: int
    counter: int = 0
    t: float = 0.0
    TAG: ClassVar[int] = 6
    SCHEMA: ClassVar = (("cell", "u32"), ("counter", "u32"), ("t", "f32"))


@dataclass(frozen=True, slots=True)
class UserMessage(Message):
    """An application-defined message: ``kind`` (0..65535) and an opaque ``payload``
    (at most 1024 bytes)."""

    kind: int
    payload: bytes = b""
    TAG: ClassVar[int] = 7
    SCHEMA: ClassVar = (("kind", "u16"), ("payload", "bytes"))


@dataclass(frozen=True, slots=True)
class Flood(Message):
    """Network layer: a broadcast flooded from ``origin`` (``SUPERVISOR`` = -1), numbered
    ``seq``, having crossed ``hops`` links so far, carrying ``inner``."""

    origin: int
    seq: int
    hops: int
    inner: Message
    TAG: ClassVar[int] = 16
    SCHEMA: ClassVar = (("origin", "origin"), ("seq", "u32"), ("hops", "u16"), ("inner", "msg"))


@dataclass(frozen=True, slots=True)
class Upcast(Message):
    """Network layer: ``inner`` travelling from cell ``origin`` to the supervisor along the
    flood tree, having crossed ``hops`` links so far."""

    origin: int
    hops: int
    inner: Message
    TAG: ClassVar[int] = 17
    SCHEMA: ClassVar = (("origin", "origin"), ("hops", "u16"), ("inner", "msg"))


@dataclass(frozen=True, slots=True)
class Geocast(Message):
    """Network layer: a broadcast scoped to the grid rectangle ``lo`` .. ``hi`` (inclusive
    ``(row, col)`` corners), flooded from ``origin`` like a :class:`Flood` and sharing its
    ``(origin, seq)`` numbering, having crossed ``hops`` links so far, carrying ``inner``.

    A cell that knows its coordinate takes and forwards it only inside the rectangle
    (:meth:`covers`); a cell that does not know it yet takes and forwards it like a flood
    (``cellnet.endpoints``)."""

    origin: int
    seq: int
    hops: int
    lo: tuple[int, int]
    hi: tuple[int, int]
    inner: Message
    TAG: ClassVar[int] = 18
    SCHEMA: ClassVar = (
        ("origin", "origin"),
        ("seq", "u32"),
        ("hops", "u16"),
        ("lo", "coord"),
        ("hi", "coord"),
        ("inner", "msg"),
    )

    def __post_init__(self) -> None:
        Message.__post_init__(self)
        if self.lo[0] > self.hi[0] or self.lo[1] > self.hi[1]:
            raise MessageError(f"Geocast: lo {self.lo} must not exceed hi {self.hi}")

    def covers(self, coord: tuple[int, int]) -> bool:
        """True if grid coordinate ``coord`` lies in the rectangle."""
        lo, hi = self.lo, self.hi
        return lo[0] <= coord[0] <= hi[0] and lo[1] <= coord[1] <= hi[1]


#: the network-layer wrappers (handled by the endpoints, never seen by firmware)
WRAPPERS: tuple[type[Message], ...] = (Flood, Upcast, Geocast)

MESSAGE_TYPES: dict[int, type[Message]] = {
    c.TAG: c
    for c in (
        LocAnnounce,
        LocAck,
        LocRequest,
        LocResult,
        LocResultAck,
        LocResults,
        LocResultsAck,
        LocConflict,
        LocPoll,
        Command,
        Report,
        Heartbeat,
        UserMessage,
        Flood,
        Upcast,
        Geocast,
    )
}
