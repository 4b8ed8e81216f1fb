"""The user-pluggable cell firmware interface.

Rules: this is the whole contract between a firmware and the emulator (the runtime and the
pytest fixture read a firmware only through it): add to it, never rename.

Theory of operation
-------------------
A cell's firmware is a class with three handlers, called by the cell's runtime
(:class:`firmware.task.CellRuntime`) once per emulated real-time interrupt (RTI):

1. ``on_message(ctx, port, msg)`` for every message that arrived on the cell's ports
   (``port`` a ``cellnet.Port``; ``cellnet.GATEWAY`` for the supervisor link of the gateway
   cell; floods from the supervisor are delivered with the port they came in on) strictly
   before this tick, in the network's deterministic delivery order;
2. ``on_sensor(ctx, present)`` if the latched presence bit changed since the last tick (raw,
   not debounced: debouncing is firmware policy);
3. ``on_tick(ctx)`` — the RTI handler proper: read encoders, run loops, write duties.

``on_boot(ctx)`` runs once at power-on and after each crash reboot (``ctx.reset_cause`` is
``"power_on"`` or ``"reboot"``; the firmware object is new each time: RAM is cleared).

Everything a handler may touch is on the :class:`CellContext`: the cell's HAL registers
(``ctx.hal``: encoder counts in, duty out, presence in), its network endpoint
(``ctx.send(port, msg)``, ``ctx.send_up(msg)``, ``ctx.ports``), the emulated time
``ctx.now`` and the tick number, and its :class:`CellConfig`. Handlers are plain (not
async) functions: an RTI handler must not block.

Users name their class in a scenario, ``[cell] firmware = "package.module:ClassName"``;
:func:`load_firmware` resolves such a spec (or ``"builtin"``) to the class, with a clear
``ValueError`` when it cannot (an ``async def`` handler included: it is refused at load).
"""

from __future__ import annotations

import importlib
import inspect
import math
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "DEFAULT_FIRMWARE",
    "HANDLERS",
    "CellConfig",
    "CellContext",
    "CellFirmware",
    "load_firmware",
]

DEFAULT_FIRMWARE = "firmware.builtin:BuiltinFirmware"
HANDLERS = ("on_boot", "on_tick", "on_message", "on_sensor")
"""The handlers the runtime calls (the module docstring): plain functions, never async."""


@dataclass(frozen=True)
class CellConfig:
    """Configuration burnt into a cell (the same for every cell but ``cell``).

    cell : hardware id of the cell (the index in the layout; used as Report.cell)
    spacing : lattice spacing [m]; a localised cell's position is spacing·(col, row)
    rti_period : RTI tick period T [s]
    counts_per_metre : encoder counts per metre of wheel surface (plant.MotorParams)
    duty_max : full-scale duty register value
    kp, ki : PI gains [duty fraction per m/s], [duty fraction per m] (see firmware.pi)
    pi_mode : "fixed" (16-bit integer, default) or "float"
    anti_windup : conditional-integration anti-windup on/off
    command_timeout : a command older than this [s] is stale → wheels stop
    debounce_ticks : presence must be stable this many ticks before a change is reported
    v_max : wheel-speed limit [m/s] for the computed rotational field (None: none), and the
        magnitude every wheel reference is clipped to
    loc_base_interval, loc_max_interval : localisation retry backoff [s]; for the built-in
        result relay, the bounds of its adaptive retransmission timeout
    report_interval, max_reports : localisation-result re-report backoff [s] and count
        (1 by default: the built-in relay retransmits hop by hop until acknowledged)
    extra : free-form settings for user firmware
    """

    cell: int
    spacing: float = 0.12
    rti_period: float = 0.01
    counts_per_metre: float = 48 * 50 / (2 * math.pi * 0.02)
    duty_max: int = 255
    kp: float = 2.0
    ki: float = 56.0
    pi_mode: str = "fixed"
    anti_windup: bool = True
    command_timeout: float = 0.5
    debounce_ticks: int = 3
    v_max: float | None = 0.45
    loc_base_interval: float = 0.05
    loc_max_interval: float = 1.0
    report_interval: float = 0.5
    max_reports: int = 1
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.cell, int) or self.cell < 0:
            raise ValueError(f"cell must be an int >= 0, got {self.cell!r}")
        for name in ("spacing", "rti_period", "counts_per_metre", "command_timeout"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if self.pi_mode not in ("fixed", "float"):
            raise ValueError(f"pi_mode must be 'fixed' or 'float', got {self.pi_mode!r}")
        if not (isinstance(self.debounce_ticks, int) and self.debounce_ticks >= 1):
            raise ValueError(f"debounce_ticks must be an int >= 1, got {self.debounce_ticks!r}")
        if self.v_max is not None and not (
            isinstance(self.v_max, int | float) and math.isfinite(self.v_max) and self.v_max > 0
        ):
            raise ValueError(f"v_max must be a finite number > 0 or None, got {self.v_max!r}")


class CellContext:
    """What a handler sees: hardware registers, network endpoint, time, configuration."""

    __slots__ = ("config", "endpoint", "hal", "now", "reset_cause", "tick")

    def __init__(self, config: CellConfig, hal, endpoint) -> None:
        self.config = config
        self.hal = hal  # firmware.hal.Registers
        self.endpoint = endpoint  # cellnet CellEndpoint (or a test double)
        self.now = 0.0
        self.tick = 0
        self.reset_cause = "power_on"

    @property
    def cell(self) -> int:
        return self.config.cell

    @property
    def ports(self) -> tuple:
        """The cell's own ports that have a neighbour link."""
        return tuple(self.endpoint.ports) if self.endpoint is not None else ()

    def send(self, port, msg) -> bool:
        """Queue ``msg`` on own port ``port``; False if the queue was full (or no network)."""
        if self.endpoint is None:
            return False
        return self.endpoint.send(port, msg)

    def tx_pending(self, port) -> int:
        """Frames queued on own port ``port`` that have not started transmission: firmware
        can hold data back while the line is busy and send it together. 0 with no network
        or an endpoint (a test double) that does not report its queue."""
        level = getattr(self.endpoint, "tx_pending", None)
        return 0 if level is None else level(port)

    def send_up(self, msg) -> bool:
        """Send ``msg`` to the supervisor by convergecast along the flood tree."""
        if self.endpoint is None:
            return False
        r = self.endpoint.send_up(msg)
        return True if r is None else bool(r)


class CellFirmware:
    """Base class of cell firmware. Override any of the handlers; all default to no-ops.

    A new instance is made at power-on and at every reboot (RAM cleared), with the cell's
    :class:`CellConfig`.
    """

    def __init__(self, config: CellConfig) -> None:
        self.config = config

    def on_boot(self, ctx: CellContext) -> None:
        """Called once after power-on / reboot, before the first tick."""

    def on_tick(self, ctx: CellContext) -> None:
        """The RTI handler, once per tick after messages and sensor changes."""

    def on_message(self, ctx: CellContext, port, msg) -> None:
        """A message that arrived on ``port`` before this tick."""

    def on_sensor(self, ctx: CellContext, present: bool) -> None:
        """The latched presence bit changed (raw edge)."""


def load_firmware(spec) -> type[CellFirmware]:
    """Resolve ``"module:Class"`` (or ``"builtin"``, or a class) to a CellFirmware subclass.

    Raises ValueError naming ``spec`` and what is wrong: bad syntax, module not importable,
    no such attribute, or not a CellFirmware subclass.
    """
    if isinstance(spec, type):
        cls = spec
        where = f"{cls.__module__}:{cls.__qualname__}"
    else:
        if not isinstance(spec, str):
            raise ValueError(f"firmware spec must be a 'module:Class' string, got {spec!r}")
        if spec.strip() in ("builtin", "default", ""):
            spec = DEFAULT_FIRMWARE
        module_name, sep, attr = spec.strip().partition(":")
        if not sep or not module_name or not attr:
            raise ValueError(
                f"firmware spec {spec!r} must have the form 'package.module:ClassName'"
            )
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise ValueError(
                f"firmware spec {spec!r}: cannot import module {module_name!r} ({exc})"
            ) from exc
        cls = module
        for part in attr.split("."):
            try:
                cls = getattr(cls, part)
            except AttributeError:
                raise ValueError(
                    f"firmware spec {spec!r}: module {module_name!r} has no attribute {attr!r}"
                ) from None
        where = spec
    if not (isinstance(cls, type) and issubclass(cls, CellFirmware)):
        raise ValueError(f"firmware spec {where!r} is not a subclass of firmware.api.CellFirmware")
    for name in HANDLERS:
        fn = getattr(cls, name, None)
        if inspect.iscoroutinefunction(fn) or inspect.isasyncgenfunction(fn):
            raise ValueError(
                f"firmware spec {where!r}: {name} is an async function; handlers are plain "
                "functions called once per tick (an async one would never run)"
            )
    return cls
