"""The ``mdms`` command line, and its one error boundary.

Theory of operation: ``argparse`` builds one sub-parser per command of the
docs/architecture.md contract; each command's handler lives in the module that owns
the work and is imported only when that command runs, so ``mdms validate``
does not pay for matplotlib. A handler returns the exit code. ``argparse`` itself exits
2 on a bad command line.

**The error boundary.** :func:`main` is the one place where anything a command raises
becomes what the user sees — one line on stderr (one per problem for a scenario) and the
documented exit code, never a traceback (``MDMS_TRACEBACK=1`` in the environment adds it,
for a bug report). An emulation runs under trio, which wraps what its tasks raise in an
``ExceptionGroup``; :func:`classify` looks through the groups at what was raised:

- ``KeyboardInterrupt`` only (Ctrl-C): "interrupted", exit 130;
- :class:`supervisor.errors.UserError` (a bad scenario, argument or output folder) or a
  ``ValueError`` (argument validation in ``plant``/``firmware``/``cellnet``, or a value
  validation should have refused — and then a validation rule is missing): exit 2;
- anything raised inside a cell firmware's handler (the user's code, or the built-in
  firmware's) is a failure of the emulated system: exit 1, naming the handler;
- anything else is a failure of the emulated system or of mdms itself: exit 1, with the
  exception's type and message.

**Ctrl-C.** During a run the orchestrator turns the first SIGINT into a clean stop; a run
that has stopped still writes its outputs (with SIGINT held off while the trace and the
summary are written and committed), so Ctrl-C, or two of them 50 ms apart, always ends in
exit 130 with complete outputs. :func:`entry` (the console script) ignores SIGINT once the
command has returned, so a late Ctrl-C cannot turn exit 130 into death by signal while the
interpreter shuts down.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import traceback

from supervisor.errors import UserError

_HANDLERS = {
    "run": "supervisor.run_cmd:main",
    "validate": "supervisor.validate_cmd:main",
    "orientability": "supervisor.analysis.orientability:cli_main",
    "stability-map": "supervisor.analysis.stability_map:cli_main",
    "circle": "supervisor.analysis.circle:cli_main",
    "sweep": "supervisor.sweep.cli:main",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mdms",
        description="Emulate the Modular Distributed Manipulator System (Luntz, Messner, Choset).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a scenario (default: the 18-cell closed-loop demo)")
    run.add_argument("scenario", nargs="?", help="scenario TOML file (default: built-in demo)")
    run.add_argument("--out", default="mdms-out", help="output directory (default: mdms-out/)")
    run.add_argument("--seed", type=int, help="override [run] seed")
    run.add_argument("--duration", type=float, help="override [run] duration (s)")
    run.add_argument("--realtime", action="store_true", help="run on the wall clock")
    run.add_argument("--plot", action="store_true", help="write overhead.png and timeseries.png")
    run.add_argument("--animate", action="store_true", help="write run.gif (run.mp4 with ffmpeg)")
    run.add_argument("--quiet", action="store_true", help="no progress bar or summary line")

    val = sub.add_parser("validate", help="check a scenario file; exit 2 on any problem")
    val.add_argument("scenario", help="scenario TOML file")

    from supervisor.sweep.cli import add_parser as add_sweep_parser

    add_sweep_parser(sub)

    ana = sub.add_parser("analyse", aliases=["analyze"], help="analysis tools")
    asub = ana.add_subparsers(dest="analysis", required=True, metavar="ANALYSIS")

    ori = asub.add_parser(
        "orientability",
        help="positive rotation property of a W x H rectangle on the elliptic field (§3.3-3.4)",
    )
    ori.add_argument("--width", type=float, required=True, help="width W in cell spacings")
    ori.add_argument("--height", type=float, required=True, help="height H in cell spacings")
    ori.add_argument(
        "--offset",
        type=float,
        nargs=2,
        default=(0.0, 0.0),
        metavar=("OX", "OY"),
        help="equilibrium offset from a lattice cell, in cell spacings (default 0 0)",
    )
    ori.add_argument("--json", action="store_true", help="print the result as JSON")

    smap = asub.add_parser("stability-map", help="rotational stability map of Fig. 13 (CSV + PNG)")
    smap.add_argument("--width", type=float, nargs=2, default=(1.0, 6.0), metavar=("MIN", "MAX"))
    smap.add_argument("--height", type=float, nargs=2, default=(1.0, 6.0), metavar=("MIN", "MAX"))
    smap.add_argument("--step", type=float, default=0.05, help="grid step in cell spacings")
    smap.add_argument("--offset", type=float, nargs=2, default=(0.0, 0.0), metavar=("OX", "OY"))
    smap.add_argument("--out", default="mdms-out", help="output directory")

    circ = asub.add_parser(
        "circle", help="circle-criterion gain bound for the kinematic rotational field (eq. 71-73)"
    )
    circ.add_argument("scenario", nargs="?", help="scenario giving the object and the array")
    circ.add_argument("--width", type=float, help="rectangle width in metres")
    circ.add_argument("--height", type=float, help="rectangle height in metres")
    circ.add_argument("--mass", type=float, help="object mass in kg")
    circ.add_argument("--mu", type=float, help="viscous friction coefficient mu (s/m)")
    circ.add_argument("--spacing", type=float, help="lattice spacing in metres")
    circ.add_argument("--out", default="mdms-out", help="output directory for the Nyquist plot")
    circ.add_argument("--json", action="store_true", help="print the result as JSON")
    circ.add_argument(
        "--alpha", type=float, help="kinematic field scale alpha, to report K_theta = K'/alpha"
    )
    circ.add_argument(
        "--grid",
        type=int,
        default=12,
        help="configuration grid points per lattice period on the first level (default 12)",
    )
    return parser


def _handler(name: str):
    module, func = _HANDLERS[name].split(":")
    return getattr(importlib.import_module(module), func)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    name = args.analysis if args.command in ("analyse", "analyze") else args.command
    try:
        code = _handler(name)(args)
    except SystemExit:
        raise
    except BrokenPipeError:
        # stdout closed early (e.g. piped into `head`): not an error of ours.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except BaseException as exc:  # the one error boundary (module docstring)
        code, message = classify(exc)
        try:
            if os.environ.get("MDMS_TRACEBACK") and code != 130:
                traceback.print_exception(exc, file=sys.stderr)
            print(f"mdms {name}: {message}", file=sys.stderr)
        except KeyboardInterrupt:  # a second Ctrl-C while reporting the first
            code = 130
        return code
    return int(code or 0)


def entry() -> None:
    """The ``mdms`` console script: :func:`main`, then exit with its code, ignoring SIGINT
    from then on (module docstring)."""
    code = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the console script runs in the main thread
    sys.exit(code)


def leaves(exc: BaseException) -> list[BaseException]:
    """The exceptions inside ``exc``'s (nested) exception groups, or ``[exc]``."""
    if isinstance(exc, BaseExceptionGroup):
        return [leaf for e in exc.exceptions for leaf in leaves(e)]
    return [exc]


def classify(exc: BaseException) -> tuple[int, str]:
    """``(exit code, message)`` of what a command raised (module docstring)."""
    found = leaves(exc)
    real = [e for e in found if not isinstance(e, KeyboardInterrupt)]
    if not real:
        return 130, "interrupted"
    first = real[0]
    text = str(first) or type(first).__name__
    handler = _firmware_handler(first)
    if handler is not None:  # a failure of the emulated system, whatever its type
        return 1, f"error: the run failed: firmware {handler} raised {type(first).__name__}: {text}"
    if isinstance(first, (UserError, ValueError)):
        return 2, f"error: {text}"
    if isinstance(first, MemoryError):
        return 1, "error: out of memory"
    return 1, f"error: the run failed: {type(first).__name__}: {text}"


def _firmware_handler(exc: BaseException) -> str | None:
    """``"Class.on_tick"`` if ``exc`` was raised inside a cell firmware's handler (its
    traceback passes through one), else None."""
    if "firmware.api" not in sys.modules:
        return None  # no firmware was loaded: none can have raised
    from firmware.api import HANDLERS, CellFirmware

    tb = exc.__traceback__
    while tb is not None:
        code = tb.tb_frame.f_code
        if code.co_name in HANDLERS:
            owner = tb.tb_frame.f_locals.get("self")
            if isinstance(owner, CellFirmware):
                return f"{type(owner).__name__}.{code.co_name}"
        tb = tb.tb_next
    return None


if __name__ == "__main__":  # pragma: no cover
    entry()
