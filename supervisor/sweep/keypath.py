"""Dotted key paths into nested TOML/JSON data: ``control.gains.ktheta``, ``faults[0].p``.

Rules of this file: everything that reads or writes a value at a key path lives here, for
both uses a sweep has — an axis sets a value in the base scenario's TOML data, a metric
reads one out of a run's ``summary.json`` data — so both spell paths the same way, the way
``mdms validate`` names keys (``object[0].size``).

Theory of operation
-------------------
A path is a dot-separated list of names, each optionally followed by ``[i]`` list indices:
``object[0].pose`` is ``("object", 0, "pose")``. :func:`parse` turns the text into that
tuple of parts (``str`` names, ``int`` indices) or raises :class:`KeyPathError`.

:func:`assign` writes in place (the caller copies the base scenario once per point): tables missing on the way are created (``control.gains.ktheta`` on a base without
a ``gains`` table makes one, as writing the key in the TOML file would), but a list index
must exist (``faults[1]`` on a base with one ``[[faults]]`` table is an error: there is no
sensible table to invent). :func:`lookup` reads and returns :data:`MISSING` where the path
does not exist, so a metric that a run's summary lacks is a blank cell, not a crash.
"""

from __future__ import annotations

import copy
import re
from typing import Any

__all__ = ["MISSING", "KeyPathError", "assign", "format_path", "lookup", "parse"]

_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_\-]*)((?:\[\d+\])*)")
_INDEX = re.compile(r"\[(\d+)\]")


class KeyPathError(ValueError):
    """A key path that is malformed or does not fit the data."""


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"

    def __bool__(self) -> bool:
        return False


MISSING: Any = _Missing()


def parse(path: str) -> tuple[str | int, ...]:
    """``"faults[0].p"`` -> ``("faults", 0, "p")``; KeyPathError if malformed."""
    if not isinstance(path, str) or not path:
        raise KeyPathError(f"must be a dotted key path like 'control.gains.ktheta', got {path!r}")
    parts: list[str | int] = []
    for piece in path.split("."):
        m = _PART.fullmatch(piece)
        if m is None:
            raise KeyPathError(
                f"{path!r} is not a dotted key path (name, name[0], ...; e.g. 'faults[0].p')"
            )
        parts.append(m.group(1))
        parts.extend(int(i) for i in _INDEX.findall(m.group(2)))
    return tuple(parts)


def format_path(parts: tuple[str | int, ...]) -> str:
    """The inverse of :func:`parse`."""
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def lookup(data: Any, path: str | tuple[str | int, ...]) -> Any:
    """The value at ``path`` in ``data``, or :data:`MISSING`."""
    parts = parse(path) if isinstance(path, str) else path
    cur = data
    for p in parts:
        if isinstance(p, int):
            if not isinstance(cur, list) or p >= len(cur):
                return MISSING
        elif not isinstance(cur, dict) or p not in cur:
            return MISSING
        cur = cur[p]
    return cur


def assign(data: dict, path: str | tuple[str | int, ...], value: Any) -> None:
    """Put (a copy of) ``value`` at ``path`` in ``data``, in place; missing tables are created.

    KeyPathError if the path runs through a value that is not a table/list of the right
    kind, or names a list index the data does not have."""
    parts = parse(path) if isinstance(path, str) else path
    cur: Any = data
    for i, p in enumerate(parts):
        last = i == len(parts) - 1
        here = format_path(parts[: i + 1])
        if isinstance(p, int):
            if not isinstance(cur, list):
                raise KeyPathError(f"{format_path(parts[:i])} is not a list of tables")
            if p >= len(cur):
                n = len(cur)
                raise KeyPathError(
                    f"{here} does not exist (the base scenario has {n} "
                    f"entr{'y' if n == 1 else 'ies'} in {format_path(parts[:i])})"
                )
        elif not isinstance(cur, dict):
            raise KeyPathError(f"{format_path(parts[:i])} is not a table")
        if last:
            cur[p] = copy.deepcopy(value)
        else:
            if isinstance(p, str) and p not in cur:
                cur[p] = [] if isinstance(parts[i + 1], int) else {}
            cur = cur[p]
