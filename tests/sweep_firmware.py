"""A cell firmware for the sweep tests: the built-in one, except that it raises a
``ValueError`` inside the emulation after 50 ms (a failing point of a sweep)."""

from __future__ import annotations

from firmware.builtin import BuiltinFirmware


class RaisingFirmware(BuiltinFirmware):
    def on_tick(self, ctx):
        if ctx.now >= 0.05:
            raise ValueError("boom from the test firmware")
        super().on_tick(ctx)
