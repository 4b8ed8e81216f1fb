"""The package's error types.

Rules: every error the package raises about bytes or message fields is one of these.

Theory of operation: everything that can go wrong with bytes coming off an emulated wire is
reported as :class:`MessageError` (a ``ValueError``), so a receiver needs exactly one
``except`` clause: framing faults (bad COBS stuffing, bad CRC) raise its subclass
:class:`FrameError`; a payload that decodes but does not describe a valid message (unknown
schema version or type tag, wrong arity, wrong types, out-of-range values) raises
:class:`MessageError` itself. Message constructors use the same error for invalid arguments,
always naming the offending field.
"""

from __future__ import annotations

__all__ = ["FrameError", "MessageError"]


class MessageError(ValueError):
    """Invalid message: bad field value, or bytes that are not a valid encoded message."""


class FrameError(MessageError):
    """Bytes that are not a valid frame: bad COBS stuffing, too short, or a CRC mismatch."""
