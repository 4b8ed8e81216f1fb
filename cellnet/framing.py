"""Frames on the emulated byte stream: COBS with a zero delimiter, and a CRC-16.

Rules: the only module that knows the byte stuffing and the CRC; it sees payloads as bytes.

Theory of operation: a frame is ``COBS(payload + CRC) + b"\\x00"``. COBS (Consistent
Overhead Byte Stuffing, the ``cobs`` package) removes every zero byte from the body at a
cost of one byte per 254, so a zero always means "end of frame": a receiver that joins
mid-stream, or sees garbage, resynchronises at the next zero. The CRC is CRC-16/GENIBUS
(``binascii.crc_hqx(payload, 0xFFFF) ^ 0xFFFF``: polynomial x^16 + x^12 + x^5 + 1 = 0x1021,
initial value 0xFFFF, no reflection, final xor 0xFFFF; check value 0xD64E for b"123456789")
over the payload, appended big-endian. Because the generator has degree 16 and a non-zero
constant term, it detects every single-bit error and every burst of up to 16 bits in
payload + CRC (initial value and final xor do not change which error patterns are detected:
the CRC is affine in the data). The final xor matters for another reason: without it
(CRC-16/CCITT-FALSE) the CRC of ``payload + CRC`` is zero, so a frame that gains trailing
zero bytes — e.g. a delimiter hit by noise, which COBS then decodes as an extra zero — still
passes; with it such extensions are caught like any other error.

:func:`frame` builds a frame, :func:`unframe` checks one (raising :class:`FrameError`), and
:class:`Deframer` is the sans-io receiver: feed it bytes in any chunks and it returns the
payloads of the good frames, counting the bad ones (``crc_rejected``) and discarding
over-long garbage (``oversize``), never raising.
"""

from __future__ import annotations

import binascii

from cobs import cobs

from .errors import FrameError

__all__ = [
    "CRC_INIT",
    "CRC_XOROUT",
    "MAX_FRAME",
    "Deframer",
    "crc16",
    "frame",
    "frame_body",
    "unframe",
]

CRC_INIT = 0xFFFF
CRC_XOROUT = 0xFFFF
MAX_FRAME = 2048  # bytes of stuffed frame the Deframer accepts before declaring garbage


def crc16(data: bytes) -> int:
    """CRC-16/GENIBUS of ``data`` (poly 0x1021, init 0xFFFF, xorout 0xFFFF)."""
    return binascii.crc_hqx(data, CRC_INIT) ^ CRC_XOROUT


def frame(payload: bytes) -> bytes:
    """The wire bytes of one frame carrying ``payload`` (delimiter included)."""
    if type(payload) is not bytes:
        if not isinstance(payload, (bytes, bytearray, memoryview)):
            raise ValueError(f"payload must be bytes, got {type(payload).__name__}")
        payload = bytes(payload)
    body = payload + (binascii.crc_hqx(payload, CRC_INIT) ^ CRC_XOROUT).to_bytes(2, "big")
    return cobs.encode(body) + b"\x00"


def frame_body(wire: bytes) -> bytes:
    """Unstuff ``wire`` (with or without its delimiter) to payload + CRC, unchecked."""
    if wire[-1:] == b"\x00":
        wire = wire[:-1]
    if b"\x00" in wire:
        raise FrameError("zero byte inside a frame")
    try:
        return cobs.decode(wire)
    except cobs.DecodeError as exc:
        raise FrameError(f"bad COBS stuffing: {exc}") from None


def unframe(wire: bytes) -> bytes:
    """The payload of frame ``wire``; raises :class:`FrameError` if it is not a good frame."""
    if not isinstance(wire, (bytes, bytearray, memoryview)):
        raise FrameError(f"wire must be bytes, got {type(wire).__name__}")
    body = frame_body(bytes(wire))
    if len(body) < 2:
        raise FrameError("frame too short for a CRC")
    payload = body[:-2]
    if binascii.crc_hqx(payload, CRC_INIT) ^ CRC_XOROUT != int.from_bytes(body[-2:], "big"):
        raise FrameError("CRC mismatch")
    return payload


class Deframer:
    """Sans-io frame receiver: ``feed(bytes) -> [payload, ...]``; never raises on bad input.

    Counters: ``frames`` (good), ``crc_rejected`` (bad stuffing or CRC), ``oversize``
    (more than ``max_frame`` bytes without a delimiter; discarded up to the next zero).
    Empty frames (consecutive delimiters) are ignored."""

    def __init__(self, max_frame: int = MAX_FRAME) -> None:
        if isinstance(max_frame, bool) or not isinstance(max_frame, int) or max_frame < 4:
            raise ValueError(f"max_frame must be an int >= 4, got {max_frame!r}")
        self.max_frame = max_frame
        self._buf = bytearray()
        self._discarding = False
        self.frames = 0
        self.crc_rejected = 0
        self.oversize = 0

    def feed(self, data: bytes) -> list[bytes]:
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise ValueError(f"data must be bytes, got {type(data).__name__}")
        out: list[bytes] = []
        parts = bytes(data).split(b"\x00")
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            if not self._discarding:
                self._buf += part
                if len(self._buf) > self.max_frame:
                    self.oversize += 1
                    self._buf.clear()
                    self._discarding = True
            if last:
                break
            # a delimiter follows this part
            if self._discarding:
                self._discarding = False
            elif self._buf:
                try:
                    out.append(unframe(bytes(self._buf)))
                    self.frames += 1
                except FrameError:
                    self.crc_rejected += 1
            self._buf.clear()
        return out
