"""Messages and their msgpack encoding: round trips, validation, and garbage resistance."""

from __future__ import annotations

import contextlib
import struct

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cellnet
from cellnet import (
    GATEWAY,
    MESSAGE_TYPES,
    Command,
    Flood,
    FrameError,
    LocAnnounce,
    LocConflict,
    LocPoll,
    LocResult,
    LocResults,
    LocResultsAck,
    MessageError,
    Port,
    Report,
    Upcast,
    UserMessage,
    decode,
    encode,
    frame,
    unframe,
)
from cellnet.codec import SCHEMA_VERSION

I32 = st.integers(-(2**31), 2**31 - 1)
F32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
KIND = {
    "u8": st.integers(0, 255),
    "u16": st.integers(0, 65535),
    "u32": st.integers(0, 2**32 - 1),
    "origin": st.integers(-1, 2**31 - 1),
    "f32": F32,
    "bool": st.booleans(),
    "port": st.sampled_from(list(Port)),
    "heading": st.integers(0, 3),
    "coord": st.tuples(I32, I32),
    "pose": st.tuples(F32, F32, F32),
    "vec2": st.tuples(F32, F32),
    "counters": st.lists(st.integers(0, 2**32 - 1), max_size=32).map(tuple),
    "cells": st.lists(st.integers(0, 2**32 - 1), max_size=32).map(tuple),
    "results": st.lists(
        st.tuples(st.integers(0, 2**32 - 1), st.tuples(I32, I32), st.integers(0, 3)),
        max_size=32,
    ).map(tuple),
    "port_or_gateway": st.sampled_from([*Port, GATEWAY]),
    "heading_or_unknown": st.integers(-1, 3),
    "bytes": st.binary(max_size=1024),
}
APP_TYPES = [c for c in MESSAGE_TYPES.values() if c not in cellnet.messages.WRAPPERS]


def _ordered_corners(args):
    """A Geocast's (lo, hi) drawn as any two coordinates, sorted per axis (lo <= hi)."""
    origin, seq, hops, a, b, inner = args
    lo = (min(a[0], b[0]), min(a[1], b[1]))
    hi = (max(a[0], b[0]), max(a[1], b[1]))
    return origin, seq, hops, lo, hi, inner


def message_strategy(cls):
    fields = []
    for _, kind in cls.SCHEMA:
        if kind == "msg":
            fields.append(st.one_of([message_strategy(c) for c in APP_TYPES]))
        else:
            fields.append(KIND[kind])
    args = st.tuples(*fields)
    if cls is cellnet.Geocast:
        args = args.map(_ordered_corners)
    return args.map(lambda a: cls(*a))


ANY_MESSAGE = st.one_of([message_strategy(c) for c in MESSAGE_TYPES.values()])


@settings(max_examples=400, deadline=None)
@given(ANY_MESSAGE)
def test_round_trip_every_message_type(msg):
    data = encode(msg)
    back = decode(data)
    assert back == msg
    assert type(back) is type(msg)
    assert encode(back) == data
    # and through a frame on the wire
    assert decode(unframe(frame(data))) == msg
    # positional array led by the schema version and the type tag
    raw = msgpack.unpackb(data)
    assert raw[0] == SCHEMA_VERSION and raw[1] == msg.TAG
    assert len(raw) == 2 + len(msg.SCHEMA)


def test_every_type_is_covered_and_tags_unique():
    tags = [c.TAG for c in MESSAGE_TYPES.values()]
    assert len(set(tags)) == len(tags) == 16
    kinds = {kind for c in MESSAGE_TYPES.values() for _, kind in c.SCHEMA}
    assert kinds == set(cellnet.messages.KINDS) == set(KIND) | {"msg"}  # all fuzzed


def test_floats_are_single_precision_on_the_wire():
    c = Command(1, 2, (0.1, 0.2, 0.3), (1.0, -2.0), 1, 0.5, 7.25)
    assert c.pose[0] == struct.unpack("<f", struct.pack("<f", 0.1))[0]
    assert c.pose[0] != 0.1
    # 7 fields; each float costs 5 bytes (0xca + 4), not 9
    assert b"\xcb" not in encode(c) and encode(c).count(b"\xca") == 7


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: LocAnnounce((0, 0), 4, Port.N), "LocAnnounce.heading"),
        (lambda: LocAnnounce((0, 0), 0, 5), "LocAnnounce.port"),
        (lambda: LocAnnounce((0,), 0, 0), "LocAnnounce.coord"),
        (lambda: LocAnnounce((0, 0.5), 0, 0), "LocAnnounce.coord[1]"),
        (lambda: Command(-1, 0, (0, 0, 0), (0, 0)), "Command.seq"),
        (lambda: Command(0, 256, (0, 0, 0), (0, 0)), "Command.object_id"),
        (lambda: Command(0, 0, (0, float("nan"), 0), (0, 0)), "Command.pose[1]"),
        (lambda: Command(0, 0, (0, 0, 0), (1e39, 0)), "Command.velocity[0]"),
        (lambda: Report(0, 0, present=1), "Report.present"),
        (lambda: Report(0, 0, counters=tuple(range(33))), "Report.counters"),
        (lambda: UserMessage(0, "text"), "UserMessage.payload"),
        (lambda: UserMessage(0, bytes(1025)), "UserMessage.payload"),
        (lambda: LocResult(-1, (0, 0), 0, 1), "LocResult.cell"),
        (lambda: LocResult(0, (0, 0), 4, 1), "LocResult.heading"),
        (lambda: LocResults(0, 1, ((1, (0, 0), 0),) * 33), "LocResults.results"),
        (lambda: LocResults(0, 1, ((1, (0, 0)),)), "LocResults.results[0]"),
        (lambda: LocResults(0, 1, ((1, (0, 0), 0), (1, (0, 0.5), 0))), r"results[1][1][1]"),
        (lambda: LocResults(0, 1, ((1, (0, 0), 7),)), r"results[0][2]"),
        (lambda: LocResultsAck(2**32), "LocResultsAck.seq"),
        (lambda: LocConflict(0, 1, 5, (0, 0), 0, (0, 0), 0), "LocConflict.port"),
        (lambda: LocConflict(0, 1, 0, (0, 0), -2, (0, 0), 0), "LocConflict.claimed_heading"),
        (lambda: LocConflict(0, 1, 0, (0, 0), 0, (0, 0), -1), "LocConflict.own_heading"),
        (lambda: LocPoll(1, 1), "LocPoll.everyone"),
        (lambda: LocPoll(1, False, tuple(range(33))), "LocPoll.cells"),
        (lambda: Flood(-2, 0, 0, UserMessage(0)), "Flood.origin"),
        (lambda: Flood(-1, 0, 0, Flood(-1, 0, 0, UserMessage(0))), "Flood.inner"),
        (lambda: cellnet.Geocast(-1, 0, 0, (2, 0), (1, 5), UserMessage(0)), "lo .* hi"),
        (lambda: cellnet.Geocast(-1, 0, 0, (0, 6), (1, 5), UserMessage(0)), "lo .* hi"),
        (lambda: cellnet.Geocast(-1, 0, 0, (0, 0), (1, 0.5), UserMessage(0)), r"hi[1]"),
        (
            lambda: cellnet.Geocast(-1, 0, 0, (0, 0), (1, 1), Flood(-1, 0, 0, UserMessage(0))),
            "Geocast.inner",
        ),
        (
            lambda: Flood(
                -1,
                0,
                0,
                cellnet.Geocast(-1, 0, 0, (0, 0), (0, 0), Command(1, 1, (0, 0, 0), (0, 0))),
            ),
            "Flood.inner",
        ),
    ],
)
def test_constructors_validate_and_name_the_field(make, field):
    with pytest.raises(MessageError, match=field.replace("[", r"\[").replace("]", r"\]")):
        make()
    assert issubclass(MessageError, ValueError)


def test_unknown_version_type_and_arity_are_rejected():
    good = msgpack.unpackb(encode(UserMessage(3, b"hi")))
    for bad, what in [
        ([SCHEMA_VERSION + 1, *good[1:]], "version"),
        ([SCHEMA_VERSION, 99, *good[2:]], "tag"),
        ([*good, 1], "fields"),
        (good[:-1], "fields"),
        ([SCHEMA_VERSION, 7, 3, "hi"], "payload"),
        ({"a": 1}, "array"),
        ([True, 7, 3, b""], "version"),
    ]:
        with pytest.raises(MessageError, match=what):
            decode(msgpack.packb(bad))
    with pytest.raises(MessageError, match="extension"):
        decode(msgpack.packb(msgpack.ExtType(5, b"xx")))
    with pytest.raises(MessageError):
        decode(encode(UserMessage(1)) + b"\x00")  # trailing bytes
    with pytest.raises(ValueError, match="msg"):
        encode("not a message")


def _samples():
    return [
        encode(m)
        for m in (
            Command(7, 1, (0.1, -0.2, 3.0), (0.05, 0.0), 2, 0.25, 1.5),
            Flood(-1, 12, 3, Command(7, 1, (0.1, -0.2, 3.0), (0.05, 0.0))),
            Upcast(5, 2, Report(5, 1, coord=(2, 3), heading=1, counters=(1, 2, 3))),
            LocAnnounce((1, 2), 3, Port.W, 9),
            UserMessage(77, bytes(range(40))),
            LocResults(5, 1, tuple((c, (c // 10, c % 10), c % 4) for c in range(10))),
            Upcast(9, 4, LocConflict(9, 1, GATEWAY, (1, 2), -1, (2, 2), 3)),
            Flood(-1, 13, 2, LocPoll(1, False, (3, 5, 700))),
            cellnet.Geocast(-1, 14, 1, (3, 4), (20, 61), Command(8, 0, (0.5, 0.25, 0.0), (0.1, 0))),
        )
    ]


def test_100k_random_byte_strings_only_raise_the_package_error():
    g = np.random.default_rng(12345)
    lengths = g.integers(0, 48, size=100_000)
    blob = g.integers(0, 256, size=int(lengths.sum()), dtype=np.uint8).tobytes()
    # bias half of them towards plausible msgpack arrays led by version and a real tag
    tags = np.array(list(MESSAGE_TYPES))
    pos = 0
    accepted = 0
    for i, n in enumerate(lengths):
        data = blob[pos : pos + n]
        pos += n
        if i % 2 and n >= 3:
            data = bytes([0x90 | (n % 10), SCHEMA_VERSION, int(tags[i % len(tags)])]) + data[3:]
        try:
            decode(data)
            accepted += 1
        except MessageError:
            pass
        with contextlib.suppress(FrameError):
            unframe(data)
    assert accepted < 1000  # garbage is rarely a valid message


def _ref_crc(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc ^ 0xFFFF


def test_100k_mutated_frames_never_accepted_with_bad_crc():
    from cobs import cobs

    g = np.random.default_rng(777)
    payloads = _samples()
    frames = [frame(p) for p in payloads]
    accepted_mutants = 0
    for i in range(100_000):
        wire = bytearray(frames[i % len(frames)])
        op = i % 4
        if op == 0:  # flip 1..8 random bits anywhere
            for b in g.integers(0, 8 * len(wire), size=1 + i % 8):
                wire[b // 8] ^= 1 << (b % 8)
        elif op == 1:  # overwrite a random byte
            wire[int(g.integers(len(wire)))] = int(g.integers(256))
        elif op == 2:  # delete a byte
            del wire[int(g.integers(len(wire)))]
        else:  # insert a byte
            wire.insert(int(g.integers(len(wire) + 1)), int(g.integers(256)))
        data = bytes(wire)
        try:
            payload = unframe(data)
        except FrameError:
            continue
        # accepted: its CRC must really be good (independent bitwise CRC-16/GENIBUS)
        body = cobs.decode(data[:-1] if data.endswith(b"\x00") else data)
        assert _ref_crc(body[:-2]) == int.from_bytes(body[-2:], "big")
        assert payload == body[:-2]
        if payload != payloads[i % len(payloads)]:  # (a damaged delimiter only is harmless)
            accepted_mutants += 1
        with contextlib.suppress(MessageError):
            decode(payload)
    # a CRC-16 lets through about 2**-16 of random corruptions
    assert accepted_mutants < 20


def test_public_api_is_reexported():
    for name in cellnet.__all__:
        assert getattr(cellnet, name) is not None
