"""What runs on one cell's MC68HC11: sans-io logic plus a thin trio task per cell.

- :mod:`firmware.fields` — the field laws (eq. 35-65), vectorised over cell positions;
- :mod:`firmware.hal` — double-buffered registers (encoders, duty, presence);
- :mod:`firmware.pi` — the PI wheel-speed loop, 16-bit fixed point or float;
- :mod:`firmware.localisation` — the localisation protocol (sans-io) and its tracker;
- :mod:`firmware.relay` — the reliable convergecast of localisation results (sans-io);
- :mod:`firmware.api` — the pluggable firmware interface; :mod:`firmware.builtin` the
  built-in firmware and the supervisor's side of its protocols; :mod:`firmware.task` —
  the shared RTI tick and the cell tasks.

The names of :mod:`firmware.task` (the only module that needs trio) are re-exported
lazily (PEP 562): the sans-io logic and the field laws import without trio.
"""

import importlib

from . import fields
from .api import DEFAULT_FIRMWARE, CellConfig, CellContext, CellFirmware, load_firmware
from .builtin import (
    BuiltinFirmware,
    LocalisationDriver,
    PresenceChange,
    make_loc_poll,
    make_seed,
    parse_report,
)
from .fields import (
    computed_rotational,
    computed_rotational_at,
    computed_rotational_kernel,
    elliptic,
    kinematic_rotational,
    kinematic_rotational_at,
    kinematic_rotational_kernel,
    pseudoinverse_force_torque,
    radial,
    squeeze,
    uniform,
    uniform_at,
    uniform_open,
)
from .hal import DUTY_MAX, HalBank, Registers, encoder_delta
from .localisation import (
    LocalisationTracker,
    Localiser,
    ReportConflict,
    ReportResult,
    SendAck,
    SendAnnounce,
    SendRequest,
    neighbour_claim,
)
from .pi import FixedPI, FloatPI, WheelPI
from .relay import ResultRelay

__all__ = [
    "DEFAULT_FIRMWARE",
    "DUTY_MAX",
    "BuiltinFirmware",
    "CellConfig",
    "CellContext",
    "CellFirmware",
    "CellRuntime",
    "FixedPI",
    "FloatPI",
    "HalBank",
    "LocalisationDriver",
    "LocalisationTracker",
    "Localiser",
    "PresenceChange",
    "Registers",
    "ReportConflict",
    "ReportResult",
    "ResultRelay",
    "SendAck",
    "SendAnnounce",
    "SendRequest",
    "SharedTick",
    "WheelPI",
    "computed_rotational",
    "computed_rotational_at",
    "computed_rotational_kernel",
    "crash_schedule",
    "elliptic",
    "encoder_delta",
    "fields",
    "kinematic_rotational",
    "kinematic_rotational_at",
    "kinematic_rotational_kernel",
    "load_firmware",
    "make_loc_poll",
    "make_runtimes",
    "make_seed",
    "neighbour_claim",
    "parse_report",
    "pseudoinverse_force_torque",
    "radial",
    "run_cell",
    "squeeze",
    "start_cells",
    "uniform",
    "uniform_at",
    "uniform_open",
]

#: re-exported on first use: firmware.task imports trio
_LAZY = dict.fromkeys(
    ("CellRuntime", "SharedTick", "crash_schedule", "make_runtimes", "run_cell", "start_cells"),
    ".task",
)


def __getattr__(name: str):
    try:
        module = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    return getattr(importlib.import_module(module, __name__), name)
