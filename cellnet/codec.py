"""msgpack encoding of messages as compact positional arrays.

Rules: the wire format of a message lives here and nowhere else; what a message may contain
is ``cellnet.messages``' business (its schema), so the codec never validates a field itself.

Theory of operation: a message is written as the msgpack array
``[SCHEMA_VERSION, TAG, field0, field1, ...]`` in the order of its class's ``SCHEMA`` —
no field names on the wire. Tuples become arrays, floats are msgpack float32 (message
constructors already round every float to single precision, so a round trip is exact and a
pose costs 15 bytes, not 27, on a 9600-baud line), bytes are msgpack ``bin``. The
network-layer wrappers (:class:`Flood`, :class:`Geocast`, :class:`Upcast`) carry their inner
message as a nested array of the same form.

Decoding never trusts its input: ``msgpack.unpackb`` runs with small size limits and with
extension types refused; any exception it raises becomes :class:`MessageError`; then the
version, the type tag and the arity are checked, and the fields are handed to the message
constructor, which validates types and ranges (``cellnet.messages``). So whatever bytes
arrive, :func:`decode` either returns a valid message or raises :class:`MessageError` —
the receiver counts it (``decode_errors``) and carries on.
"""

from __future__ import annotations

from typing import Any

import msgpack

from .errors import MessageError
from .messages import MESSAGE_TYPES, WRAPPERS, Message

__all__ = ["SCHEMA_VERSION", "Encoder", "MessageError", "decode", "encode", "encode_wrapper"]

SCHEMA_VERSION = 1
_MAX_LEN = 4096


def _to_wire(msg: Message) -> list[Any]:
    out: list[Any] = [SCHEMA_VERSION, msg.TAG]
    for name, kind in msg.SCHEMA:
        v = getattr(msg, name)
        out.append(_to_wire(v) if kind == "msg" else v)
    return out


_PACKING = {"use_bin_type": True, "use_single_float": True}  # the wire format's options


def _message_wire(msg: Message) -> list[Any]:
    if not isinstance(msg, Message):
        raise ValueError(f"msg must be a cellnet message, got {type(msg).__name__}")
    return _to_wire(msg)


def _wrapper_head(wrapper: Message) -> list[Any]:
    if type(wrapper) not in WRAPPERS:
        raise ValueError(
            f"wrapper must be a Flood, Geocast or Upcast, got {type(wrapper).__name__}"
        )
    head: list[Any] = [SCHEMA_VERSION, wrapper.TAG]
    for name, _kind in wrapper.SCHEMA[:-1]:
        head.append(getattr(wrapper, name))
    return head


def _join(head_bytes: bytes, inner_bytes: bytes) -> bytes:
    # fixarray header 0x90 | n (n <= 15 here: 5, 6 or 8 elements), one element more
    return bytes((head_bytes[0] + 1,)) + head_bytes[1:] + inner_bytes


def encode(msg: Message) -> bytes:
    """The msgpack bytes of ``msg``."""
    return msgpack.packb(_message_wire(msg), **_PACKING)


def encode_wrapper(wrapper: Message, inner_bytes: bytes) -> bytes:
    """``encode(wrapper)`` for a network-layer wrapper (:data:`~cellnet.messages.WRAPPERS`)
    whose inner message is already encoded as ``inner_bytes`` (``== encode(wrapper.inner)``).

    msgpack is concatenative: an array is its header followed by its elements' encodings,
    each the same as standalone. The wrapper's own fields are packed as a fixarray one
    element short, whose header byte is bumped by one, and the inner bytes appended —
    byte for byte ``encode(wrapper)``, without re-walking the inner message (a forwarded
    broadcast or convergecast keeps its inner message across every hop)."""
    return _join(msgpack.packb(_wrapper_head(wrapper), **_PACKING), inner_bytes)


class Encoder:
    """:func:`encode` and :func:`encode_wrapper` — the same bytes — with one msgpack packer
    kept for every call instead of one made per call. A packer has a buffer: an encoder is
    for one owner in one thread (each network's :class:`~cellnet.wire_cache.WireCache`)."""

    __slots__ = ("_pack",)

    def __init__(self) -> None:
        self._pack = msgpack.Packer(autoreset=True, **_PACKING).pack

    def encode(self, msg: Message) -> bytes:
        """``encode(msg)``."""
        return self._pack(_message_wire(msg))

    def encode_wrapper(self, wrapper: Message, inner_bytes: bytes) -> bytes:
        """``encode_wrapper(wrapper, inner_bytes)``."""
        return _join(self._pack(_wrapper_head(wrapper)), inner_bytes)


def _ext_hook(code: int, data: bytes) -> Any:
    raise MessageError(f"msgpack extension type {code} not allowed")


def _from_wire(obj: Any, depth: int) -> Message:
    if not isinstance(obj, list) or len(obj) < 2:
        raise MessageError("message must be an array [version, tag, ...]")
    version, tag = obj[0], obj[1]
    if type(version) is not int or version != SCHEMA_VERSION:
        raise MessageError(f"unknown schema version {version!r}")
    cls = MESSAGE_TYPES.get(tag) if type(tag) is int else None
    if cls is None:
        raise MessageError(f"unknown message type tag {tag!r}")
    schema = cls.SCHEMA
    if len(obj) != 2 + len(schema):
        raise MessageError(f"{cls.__name__} needs {len(schema)} fields, got {len(obj) - 2}")
    args = obj[2:]
    if cls in WRAPPERS:
        if depth > 0:
            raise MessageError(f"{cls.__name__} cannot be nested")
        args[-1] = _from_wire(args[-1], depth + 1)
    try:
        return cls(*args)
    except MessageError:
        raise
    except (TypeError, ValueError) as exc:  # pragma: no cover - constructors raise MessageError
        raise MessageError(f"{cls.__name__}: {exc}") from None


def decode(data: bytes) -> Message:
    """The message encoded in ``data``; raises :class:`MessageError` for anything else."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MessageError(f"data must be bytes, got {type(data).__name__}")
    try:
        obj = msgpack.unpackb(
            data,
            raw=False,
            use_list=True,
            strict_map_key=True,
            ext_hook=_ext_hook,
            max_str_len=_MAX_LEN,
            max_bin_len=_MAX_LEN,
            max_array_len=_MAX_LEN,
            max_map_len=_MAX_LEN,
            max_ext_len=_MAX_LEN,
        )
    except MessageError:
        raise
    except Exception as exc:  # msgpack raises many types (ExtraData, FormatError, ...)
        raise MessageError(f"not a msgpack message: {type(exc).__name__}") from None
    return _from_wire(obj, 0)
