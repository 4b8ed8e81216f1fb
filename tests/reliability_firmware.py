"""Firmware classes for the reliability tests (issue 13), importable as
``reliability_firmware:Name`` with ``tests/`` on the path: a user's firmware lives outside
our packages and uses only ``firmware.api``."""

from __future__ import annotations

from firmware.builtin import BuiltinFirmware


class AsyncTick(BuiltinFirmware):
    """An ``async def`` handler: it would never run, so loading refuses it."""

    async def on_tick(self, ctx):  # deliberately async
        super().on_tick(ctx)


class KeyErrorAfter50ms(BuiltinFirmware):
    """Raises a ``KeyError`` inside the emulation after 50 ms: a failure of the emulated
    system (exit 1), not bad input."""

    def on_tick(self, ctx):
        if ctx.now >= 0.05:
            raise KeyError("no such register")
        super().on_tick(ctx)
