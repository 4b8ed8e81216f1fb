"""The ``mdms`` command line.

Theory of operation: ``argparse`` builds one sub-parser per command of the
docs/architecture.md contract; each command's handler lives in the module that owns
the work and is imported only when that command runs, so ``mdms validate``
does not pay for matplotlib. A handler returns the exit code. Bad input
(:class:`supervisor.errors.UserError`, or a ``ValueError`` raised by argument
validation in ``plant``/``firmware``/``cellnet``) becomes one line on stderr
and exit code 2 — never a traceback. ``argparse`` itself exits 2 on a bad
command line.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from supervisor.errors import UserError

_HANDLERS = {
    "run": "supervisor.run_cmd:main",
    "validate": "supervisor.validate_cmd:main",
    "orientability": "supervisor.analysis.orientability:cli_main",
    "stability-map": "supervisor.analysis.stability_map:cli_main",
    "circle": "supervisor.analysis.circle:cli_main",
    "sweep": "supervisor.sweep.cli:main",
}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mdms")
    except PackageNotFoundError:  # pragma: no cover - a plain checkout, not installed
        return "unknown (not installed)"


def _flag(parser: argparse.ArgumentParser, name: str, help: str) -> None:
    """An on/off option (off by default: its help says what "on" does and its default)."""
    parser.add_argument(name, action="store_true", help=help)


def _pair(parser: argparse.ArgumentParser, name: str, default, metavar, help: str) -> None:
    """A pair of numbers (a range, an offset)."""
    parser.add_argument(name, type=float, nargs=2, default=default, metavar=metavar, help=help)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mdms",
        description="Emulate the Modular Distributed Manipulator System (Luntz, Messner, Choset).",
    )
    parser.add_argument(
        "--version", action="version", version=f"mdms {_version()}", help="print the version"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a scenario (default: the 18-cell closed-loop demo)")
    run.add_argument(
        "scenario",
        nargs="?",
        help="scenario TOML file (default: the built-in demo mdms18_closed_loop.toml)",
    )
    run.add_argument("--out", default="mdms-out", help="output directory (default: mdms-out/)")
    run.add_argument("--seed", type=int, help="override [run] seed (default: the scenario's)")
    run.add_argument(
        "--duration", type=float, help="override [run] duration, s (default: the scenario's)"
    )
    _flag(run, "--realtime", "run on the wall clock (default: virtual time)")
    _flag(run, "--plot", "write overhead.png, timeseries.png and network.png (default: off)")
    _flag(run, "--animate", "write run.gif (run.mp4 with ffmpeg) (default: off)")
    _flag(run, "--quiet", "no progress bar or summary line (default: off)")
    _flag(
        run,
        "--events",
        "write frames.csv and cell_events.csv, the event log (default: [run] events, off)",
    )
    run.add_argument(
        "--events-cell",
        action="append",
        metavar="ROW,COL",
        help="frames.csv keeps only frames to or from this cell; repeat for more "
        "(default: [run] events_cells, every cell)",
    )
    run.add_argument(
        "--events-type",
        action="append",
        metavar="TYPE",
        help="frames.csv keeps only this message type (e.g. Command); repeat for more "
        "(default: [run] events_types, every type)",
    )
    run.add_argument(
        "--watchdog",
        type=float,
        default=10.0,
        metavar="S",
        help="report a firmware handler that has not returned after S wall-clock seconds; "
        "0 turns the watchdog off (default: 10)",
    )

    val = sub.add_parser("validate", help="check a scenario file; exit 2 on any problem")
    val.add_argument("scenario", help="scenario TOML file (required)")
    _flag(
        val,
        "--strict",
        "treat warnings (faults that do nothing, ...) as problems: exit 2 (default: off)",
    )

    from supervisor.sweep.cli import add_parser as add_sweep_parser

    add_sweep_parser(sub)

    ana = sub.add_parser("analyse", aliases=["analyze"], help="analysis tools")
    asub = ana.add_subparsers(dest="analysis", required=True, metavar="ANALYSIS")

    ori = asub.add_parser(
        "orientability",
        help="positive rotation property of a W x H rectangle on the elliptic field (§3.3-3.4)",
    )
    ori.add_argument(
        "--width", type=float, required=True, help="width W in cell spacings (required)"
    )
    ori.add_argument(
        "--height", type=float, required=True, help="height H in cell spacings (required)"
    )
    _pair(
        ori,
        "--offset",
        (0.0, 0.0),
        ("OX", "OY"),
        "equilibrium offset from a lattice cell, in cell spacings (default: 0 0)",
    )
    _flag(ori, "--json", "print the result as JSON (default: text)")

    smap = asub.add_parser("stability-map", help="rotational stability map of Fig. 13 (CSV + PNG)")
    _pair(
        smap, "--width", (1.0, 6.0), ("MIN", "MAX"), "range of widths, cell spacings (default: 1 6)"
    )
    _pair(
        smap,
        "--height",
        (1.0, 6.0),
        ("MIN", "MAX"),
        "range of heights, cell spacings (default: 1 6)",
    )
    smap.add_argument(
        "--step", type=float, default=0.05, help="grid step in cell spacings (default: 0.05)"
    )
    _pair(
        smap,
        "--offset",
        (0.0, 0.0),
        ("OX", "OY"),
        "equilibrium offset from a lattice cell, in cell spacings (default: 0 0)",
    )
    smap.add_argument("--out", default="mdms-out", help="output directory (default: mdms-out/)")

    circ = asub.add_parser(
        "circle", help="circle-criterion gain bound for the kinematic rotational field (eq. 71-73)"
    )
    circ.add_argument(
        "scenario",
        nargs="?",
        help="scenario giving the object and the array (default: the built-in demo)",
    )
    circ.add_argument(
        "--width", type=float, help="rectangle width in metres (default: the scenario's)"
    )
    circ.add_argument(
        "--height", type=float, help="rectangle height in metres (default: the scenario's)"
    )
    circ.add_argument("--mass", type=float, help="object mass in kg (default: the scenario's)")
    circ.add_argument(
        "--mu",
        type=float,
        help="viscous friction coefficient mu, s/m (default: the scenario's)",
    )
    circ.add_argument(
        "--spacing", type=float, help="lattice spacing in metres (default: the scenario's)"
    )
    circ.add_argument(
        "--out", default="mdms-out", help="output directory for nyquist.png (default: mdms-out/)"
    )
    _flag(
        circ,
        "--json",
        "print the result as JSON and write no picture unless --plot (default: text)",
    )
    _flag(circ, "--plot", "write nyquist.png (default: on, off with --json)")
    circ.add_argument(
        "--alpha",
        type=float,
        help="kinematic field scale alpha, to report K_theta = K'/alpha (default: the "
        "scenario's [control] alpha)",
    )
    circ.add_argument(
        "--grid",
        type=int,
        default=12,
        help="configuration grid points per lattice period on the first level (default: 12)",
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
    except (UserError, ValueError) as exc:
        print(f"mdms {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mdms {name}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # stdout closed early (e.g. piped into `head`): not an error of ours.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
