"""Benchmark (not a test): emulated links against a bare trio memory channel, and the codec.

Measured in one run and printed:

1. frames delivered per second through emulated links: a 20 x 20 array at 115200 baud,
   virtual time (MockClock); on every 5 ms tick each cell polls its ports and sends one
   Heartbeat on each of its links (framed, CRC'd, serialised at the baud rate, queued, buffered,
   delivered in the deterministic event order);
2. the same number of the same Heartbeat objects through one ``trio`` memory channel
   (a producer task and a consumer task), and the ratio of the two rates;
3. ``encode`` + ``decode`` round trips per second of a flooded ``Command``.

Run: ``.venv/bin/python bench/net_bench.py``.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import trio
import trio.testing

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cellnet import Command, Flood, Heartbeat, Network, Topology, decode, encode

ROWS = COLS = 20
TICKS = 200
TICK = 0.005


def emulated() -> tuple[int, float]:
    topo = Topology.from_grid([(r, c) for r in range(ROWS) for c in range(COLS)])
    net = Network(topo, baud=115200, queue_frames=16)
    eps = net.endpoints
    msgs = [Heartbeat(ep.cell, 0, 0.0) for ep in eps]
    received = 0

    async def main():
        nonlocal received
        async with trio.open_nursery() as n:
            n.start_soon(net.run)
            for k in range(1, TICKS + 1):
                t = k * TICK
                await trio.sleep_until(t)
                for ep in eps:
                    received += len(ep.poll(before=t))
                    m = msgs[ep.cell]
                    for p in ep.ports:
                        ep.send(p, m)
            n.cancel_scope.cancel()

    t0 = time.perf_counter()
    trio.run(main, clock=trio.testing.MockClock(autojump_threshold=0))
    wall = time.perf_counter() - t0
    c = net.counters
    assert c["delivered"] >= received and c["overruns"] == 0 and c["queue_full"] == 0
    return received, wall


def bare(n_frames: int) -> float:
    obj = Heartbeat(1, 0, 0.0)

    async def main():
        send, recv = trio.open_memory_channel(math.inf)

        async def producer():
            async with send:
                for _ in range(n_frames):
                    await send.send(obj)

        async with trio.open_nursery() as n:
            n.start_soon(producer)
            count = 0
            async with recv:
                async for _ in recv:
                    count += 1
        assert count == n_frames

    t0 = time.perf_counter()
    trio.run(main, clock=trio.testing.MockClock(autojump_threshold=0))
    return time.perf_counter() - t0


def codec(n: int = 50_000) -> float:
    msg = Flood(-1, 123, 4, Command(123, 1, (0.1, -0.2, 0.3), (0.05, 0.0), 2, 0.5, 12.5))
    t0 = time.perf_counter()
    for _ in range(n):
        decode(encode(msg))
    return n / (time.perf_counter() - t0)


def main() -> None:
    frames, wall = emulated()
    bare_wall = bare(frames)
    emu_rate, bare_rate = frames / wall, frames / bare_wall
    rt = codec()
    print(
        f"emulated links ({ROWS}x{COLS} cells, 115200 baud, {TICKS} ticks): "
        f"{frames} frames in {wall:.2f} s = {emu_rate:,.0f} frames/s"
    )
    print(f"bare trio memory channel, same {frames} objects: {bare_rate:,.0f} frames/s")
    print(
        f"ratio emulated / bare: {emu_rate / bare_rate:.3f} (bare is {bare_rate / emu_rate:.1f}x faster)"
    )
    print(f"codec: {rt:,.0f} encode+decode round trips/s (Flood(Command))")


if __name__ == "__main__":
    main()
