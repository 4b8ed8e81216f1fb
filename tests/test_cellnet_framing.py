"""COBS framing and the CRC-16: check value, error detection, resynchronisation."""

from __future__ import annotations

import numpy as np
import pytest
from cobs import cobs

from cellnet import (
    Command,
    Deframer,
    Flood,
    FrameError,
    Port,
    Report,
    crc16,
    encode,
    frame,
    unframe,
)
from cellnet.faults import corrupt_wire
from cellnet.framing import frame_body


def _ref_crc(data: bytes) -> int:
    """Bitwise CRC-16/GENIBUS (poly 0x1021, init 0xFFFF, xorout 0xFFFF), independent of
    binascii."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc ^ 0xFFFF


SAMPLES = [
    encode(Command(3, 0, (0.5, 0.25, -1.0), (0.1, 0.0), 1, 0.75, 2.0)),
    encode(Flood(-1, 9, 2, Report(4, 1, coord=(1, 2), heading=3))),
    bytes(range(20)),
]


def test_crc_check_value_and_reference():
    assert crc16(b"123456789") == 0xD64E  # CRC-16/GENIBUS catalogue check value
    g = np.random.default_rng(1)
    for n in (0, 1, 2, 7, 64):
        data = g.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert crc16(data) == _ref_crc(data)


def test_frame_has_no_zero_but_its_delimiter():
    for p in [*SAMPLES, b"\x00" * 300]:
        w = frame(p)
        assert w.endswith(b"\x00") and b"\x00" not in w[:-1]
        assert unframe(w) == p
        assert unframe(w[:-1]) == p


def _flip(body: bytes, mask: int) -> bytes:
    n = int.from_bytes(body, "big") ^ mask
    return n.to_bytes(len(body), "big")


@pytest.mark.parametrize("payload", SAMPLES)
def test_crc_catches_every_single_bit_error(payload):
    body = frame_body(frame(payload))
    nbits = 8 * len(body)
    for b in range(nbits):
        wire = cobs.encode(_flip(body, 1 << b)) + b"\x00"
        with pytest.raises(FrameError, match="CRC"):
            unframe(wire)


@pytest.mark.parametrize("payload", SAMPLES)
def test_crc_catches_every_burst_up_to_16_bits(payload):
    """A burst of length L: first and last bit of an L-bit window flipped, anything between.
    Every offset and length, with 6 random interiors each, plus all 2**14 interiors of
    16-bit bursts at three offsets."""
    body = frame_body(frame(payload))
    nbits = 8 * len(body)
    g = np.random.default_rng(len(payload))

    def rejected(mask):
        try:
            unframe(cobs.encode(_flip(body, mask)))
        except FrameError:
            return True
        return False

    for length in range(1, 17):
        ends = 1 if length == 1 else (1 | (1 << (length - 1)))
        for off in range(nbits - length + 1):
            interiors = (
                [0]
                if length <= 2
                else [0, *(int(x) << 1 for x in g.integers(0, 1 << (length - 2), 6))]
            )
            for inner in interiors:
                pattern = ends | inner
                assert rejected(pattern << (nbits - length - off)), (length, off, pattern)
    for off in (0, nbits // 2, nbits - 16):
        for inner in range(1 << 14):
            assert rejected(((1 << 15) | 1 | (inner << 1)) << (nbits - 16 - off))


def test_corrupt_fault_flips_a_burst_the_crc_catches():
    w = frame(SAMPLES[0])
    g = np.random.default_rng(5)
    for _ in range(2000):
        bits = int(g.integers(1, 17))
        pattern = sum(1 << int(b) for b in g.choice(16, bits, replace=False))
        bad = corrupt_wire(w, (float(g.random()), pattern))
        diff = int.from_bytes(frame_body(bad), "big") ^ int.from_bytes(frame_body(w), "big")
        assert bin(diff).count("1") == bits
        assert diff.bit_length() - (diff & -diff).bit_length() < 16  # within 16 bits
        with pytest.raises(FrameError):
            unframe(bad)


def test_deframer_resynchronises_after_garbage():
    frames = [frame(p) for p in SAMPLES]
    garbage = bytes([0x55, 0x03, 0x99, 0xAA])
    stream = garbage + b"\x00" + frames[0] + garbage + frames[1] + frames[2]
    # second frame is preceded by garbage without a delimiter -> merged and rejected
    for chunk in (1, 3, 7, len(stream)):
        d = Deframer()
        got = []
        for i in range(0, len(stream), chunk):
            got += d.feed(stream[i : i + chunk])
        assert got == [SAMPLES[0], SAMPLES[2]]
        assert d.frames == 2 and d.crc_rejected == 2


def test_deframer_discards_oversize_garbage():
    d = Deframer(max_frame=16)
    assert d.feed(b"\x01" * 100) == []
    assert d.feed(b"\x02" * 5 + b"\x00" + frame(b"ok")) == [b"ok"]
    assert d.oversize == 1 and d.frames == 1 and d.crc_rejected == 0
    with pytest.raises(ValueError, match="max_frame"):
        Deframer(max_frame=2)
    with pytest.raises(ValueError, match="data"):
        d.feed("text")


def test_deframer_never_raises_on_random_bytes():
    g = np.random.default_rng(9)
    d = Deframer()
    data = g.integers(0, 256, 200_000, dtype=np.uint8)
    data[g.random(data.size) < 0.05] = 0
    out = d.feed(data.tobytes())
    assert d.crc_rejected > 1000
    assert len(out) == d.frames and d.frames < 5
    assert Port.N == 0
