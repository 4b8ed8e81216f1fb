"""The network between cells: messages, framing, serial links, topology, broadcast, faults.

``cellnet`` knows nothing of wheels or boxes (it never imports plant, firmware or
supervisor). Modules, bottom up: :mod:`cellnet.streams` (named random streams),
:mod:`cellnet.messages` (typed messages), :mod:`cellnet.codec` (msgpack wire format),
:mod:`cellnet.framing` (COBS + CRC-16), :mod:`cellnet.topology` (four-neighbour lattice with
mounting rotations), :mod:`cellnet.fate` (what became of a frame), :mod:`cellnet.faults`
(fault records and decisions), :mod:`cellnet.links` (link directions: 8N1 timing, sender
queues, faults applied), :mod:`cellnet.events` (the one event queue and its trio task),
:mod:`cellnet.flooding` (duplicate suppression), :mod:`cellnet.wire_cache` (encoding
caches), :mod:`cellnet.endpoints` (a cell's and the supervisor's network interface: the
receiving side, flooding and convergecast) and :mod:`cellnet.network` (assembles a
network from a topology; counters). Each module's docstring states its rules and its
theory of operation.

The names of the modules that need trio (the endpoints and the network) are re-exported
lazily (PEP 562), so that ``import cellnet.faults`` or ``cellnet.messages`` — what a
scenario's validation needs — does not import trio.
"""

import importlib

from .codec import SCHEMA_VERSION, decode, encode
from .errors import FrameError, MessageError
from .fate import Fate
from .faults import (
    DELAY_DISTRIBUTIONS,
    FAULT_KINDS,
    Cut,
    Fault,
    GatewayLink,
    LinkFaults,
    corrupt_wire,
)
from .flooding import FloodFilter
from .frame_log import FRAME_COLUMNS, FrameLog
from .framing import Deframer, crc16, frame, unframe
from .links import COUNTER_NAMES, EXTRA_COUNTER_NAMES
from .messages import (
    GATEWAY,
    MESSAGE_TYPES,
    SUPERVISOR,
    Command,
    Flood,
    Gateway,
    Geocast,
    Heartbeat,
    LocAck,
    LocAnnounce,
    LocConflict,
    LocPoll,
    LocRequest,
    LocResult,
    LocResultAck,
    LocResults,
    LocResultsAck,
    Message,
    Port,
    Report,
    ReportKind,
    RotMode,
    Upcast,
    UserMessage,
)
from .streams import rng
from .topology import Link, Topology, array_direction, own_port

__all__ = [
    "COUNTER_NAMES",
    "DELAY_DISTRIBUTIONS",
    "EXTRA_COUNTER_NAMES",
    "FAULT_KINDS",
    "FRAME_COLUMNS",
    "GATEWAY",
    "MESSAGE_TYPES",
    "SCHEMA_VERSION",
    "SUPERVISOR",
    "CellEndpoint",
    "Command",
    "Cut",
    "Deframer",
    "Delivery",
    "Fate",
    "Fault",
    "Flood",
    "FloodFilter",
    "FrameError",
    "FrameLog",
    "Gateway",
    "GatewayLink",
    "Geocast",
    "Heartbeat",
    "Link",
    "LinkFaults",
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
    "MessageError",
    "Network",
    "Port",
    "Report",
    "ReportKind",
    "RotMode",
    "SupervisorEndpoint",
    "Topology",
    "Upcast",
    "UserMessage",
    "array_direction",
    "corrupt_wire",
    "crc16",
    "decode",
    "encode",
    "frame",
    "own_port",
    "rng",
    "unframe",
]

#: re-exported on first use: these modules import trio
_LAZY = {
    "CellEndpoint": ".endpoints",
    "Delivery": ".endpoints",
    "SupervisorEndpoint": ".endpoints",
    "Network": ".network",
}


def __getattr__(name: str):
    try:
        module = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    return getattr(importlib.import_module(module, __name__), name)
