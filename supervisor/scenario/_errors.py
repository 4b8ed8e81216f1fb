"""How a scenario problem reads: one line ``key.path[0].sub: what is wrong``.

Rules of this module: everything that decides the wording of a problem that pydantic found
lives here (:func:`format_errors`), and so does the carrier of the problems the rules find
(:class:`Located`) and the error a user sees (:class:`ScenarioError`). The rules themselves
(what is wrong) live in ``_rules.py``; this module only says it.

Theory of operation: a problem is a pair (key path, message); the path is a tuple of TOML
key names and list indices, written ``object[0].size`` by :func:`format_loc`. Pydantic
reports its own problems as error dicts (``type``, ``loc``, ``ctx``, ``input``);
:func:`format_error` turns each into such a line, with the TOML key names (the path is
walked through the models to find which keys exist where) and, for an unknown key or a
misspelt choice, the nearest valid name (:func:`suggest`, :func:`difflib.get_close_matches`).
A model validator raises :class:`Located` with paths relative to its section; pydantic
hands it back inside a ``value_error`` and the path of the section is prepended.
"""

from __future__ import annotations

import difflib
import re
import typing
from collections.abc import Iterable, Sequence
from typing import Any

from pydantic import BaseModel, ValidationError

from supervisor.errors import UserError
from supervisor.scenario._types import is_model, unwrap

__all__ = [
    "Loc",
    "Located",
    "Problem",
    "ScenarioError",
    "format_errors",
    "format_loc",
    "raise_problems",
    "refuse",
    "short",
    "suggest",
]

Loc = tuple[str | int, ...]
Problem = tuple[Loc, str]


class ScenarioError(UserError):
    """A scenario that cannot be used; ``.problems`` holds one line per problem."""

    def __init__(self, problems: Sequence[str], source: str | None = None) -> None:
        self.problems = list(problems)
        self.source = source
        where = f" {source}" if source else ""
        n = len(self.problems)
        head = f"invalid scenario{where} ({n} problem{'s' if n != 1 else ''})"
        super().__init__("\n".join([head, *("  " + p for p in self.problems)]))


class Located(ValueError):
    """Raised by model validators: problems as (relative key path, message) pairs."""

    def __init__(self, problems: list[Problem]) -> None:
        self.problems = problems
        shown = "; ".join(f"{format_loc(p)}: {m}" for p, m in problems[:10])
        more = f" (and {len(problems) - 10} more)" if len(problems) > 10 else ""
        super().__init__(shown + more)


def raise_problems(problems: list[Problem]) -> None:
    """Raise :class:`Located` if there is any problem (in a model validator)."""
    if problems:
        raise Located(problems)


def refuse(problem: str | None) -> None:
    """Raise ``ValueError(problem)`` if there is a problem (in a field validator: pydantic
    reports it at the key, in key order with the other key errors)."""
    if problem:
        raise ValueError(problem)


def format_loc(loc: Iterable[str | int]) -> str:
    """A key path as written in a problem line: ``object[0].size``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def suggest(word: str, choices: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the nearest of ``choices``, or ``""``."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


def short(value: Any) -> str:
    """``repr(value)``, cut to 60 characters."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def format_errors(exc: ValidationError, root: type[BaseModel]) -> list[str]:
    """Every error of ``exc`` (raised validating ``root``) as problem lines, without repeats."""
    out: list[str] = []
    seen: set[str] = set()
    for err in exc.errors(include_url=False):
        for line in format_error(err, root):
            if line not in seen:
                seen.add(line)
                out.append(line)
    return out


_BOUNDS = {
    "greater_than": ">",
    "greater_than_equal": ">=",
    "less_than": "<",
    "less_than_equal": "<=",
}
_SCALARS = {
    "float_type": "a number",
    "int_type": "an integer",
    "string_type": "a string",
    "bool_type": "true or false",
    "finite_number": "a finite number",
}
_TABLES = {"object": "[[object]]", "array": "[array]"}


def format_error(err: dict[str, Any], root: type[BaseModel]) -> list[str]:
    """One pydantic error dict as problem lines (several for a :class:`Located`)."""
    loc = tuple(err["loc"])
    kind = err["type"]
    ctx = err.get("ctx") or {}
    if kind == "value_error" and isinstance(ctx.get("error"), Located):
        return [f"{format_loc(loc + rel)}: {msg}" for rel, msg in ctx["error"].problems]
    path = format_loc(loc) or "(top level)"
    value = err.get("input")
    wording = _WORDING.get(kind)
    if wording is not None:
        return [wording(path, loc, value, ctx, root)]
    if kind in _BOUNDS:
        bound = next(iter(ctx.values())) if ctx else "?"
        return [f"{path}: must be {_BOUNDS[kind]} {bound}, got {short(value)}"]
    if kind in _SCALARS:
        return [f"{path}: must be {_SCALARS[kind]}, got {short(value)}"]
    msg = str(err.get("msg", "invalid"))
    msg = re.sub(r"^(Value error|Assertion failed), ", "", msg)
    msg = msg[:1].lower() + msg[1:]
    return [f"{path}: {msg}"]


def _unknown_key(path: str, loc: Loc, value: Any, ctx: dict, root: type[BaseModel]) -> str:
    parent = _model_at(root, loc[:-1])
    hint = suggest(str(loc[-1]), _keys_of(parent)) if parent else ""
    return f"{path}: unknown {'section' if parent is root else 'key'}{hint}"


def _missing(path: str, loc: Loc, value: Any, ctx: dict, root: type[BaseModel]) -> str:
    if loc and isinstance(loc[-1], int):
        return f"{format_loc(loc[:-1])}: too few values (item {loc[-1]} is missing)"
    if len(loc) == 1 and loc[0] in _TABLES:
        return f"{path}: missing required section {_TABLES[loc[0]]}"
    return f"{path}: missing required key"


def _too_long(path: str, loc: Loc, value: Any, ctx: dict, root: type[BaseModel]) -> str:
    return f"{path}: too many values ({ctx.get('actual_length')}, at most {ctx.get('max_length')})"


def _too_short(path: str, loc: Loc, value: Any, ctx: dict, root: type[BaseModel]) -> str:
    return f"{path}: too few values ({ctx.get('actual_length')}, at least {ctx.get('min_length')})"


def _not_a_choice(path: str, loc: Loc, value: Any, ctx: dict, root: type[BaseModel]) -> str:
    choices = re.findall(r"'([^']*)'", str(ctx.get("expected", "")))
    hint = suggest(str(value), choices) if isinstance(value, str) else ""
    return f"{path}: {short(value)} is not one of {', '.join(choices)}{hint}"


def _not_a_table(path: str, loc: Loc, value: Any, ctx: dict, root: type[BaseModel]) -> str:
    return f"{path}: must be a table, got {short(value)}"


def _not_a_list(path: str, loc: Loc, value: Any, ctx: dict, root: type[BaseModel]) -> str:
    if len(loc) == 1 and loc[0] in ("object", "faults"):
        return f"{path}: must be a list of tables — write [[{loc[0]}]], not [{loc[0]}]"
    return f"{path}: must be a list, got {short(value)}"


def _not_numbers(path: str, loc: Loc, value: Any, ctx: dict, root: type[BaseModel]) -> str:
    return f"{path}: must be a list of numbers, got {short(value)}"


_WORDING = {
    "extra_forbidden": _unknown_key,
    "missing": _missing,
    "too_long": _too_long,
    "too_short": _too_short,
    "literal_error": _not_a_choice,
    "model_type": _not_a_table,
    "dict_type": _not_a_table,
    "list_type": _not_a_list,
    "tuple_type": _not_numbers,
}


def _keys_of(model: type[BaseModel]) -> list[str]:
    return [
        (f.validation_alias if isinstance(f.validation_alias, str) else name)
        for name, f in model.model_fields.items()
    ]


def _model_at(root: type[BaseModel], loc: Sequence[str | int]) -> type[BaseModel] | None:
    """The model class whose keys live at ``loc`` (a path of TOML keys and list indices)."""
    tp: Any = root
    for part in loc:
        tp = unwrap(tp)
        if isinstance(part, int):
            if typing.get_origin(tp) is list:
                tp = typing.get_args(tp)[0]
            elif typing.get_origin(tp) is tuple:
                args = typing.get_args(tp)
                tp = args[min(part, len(args) - 1)]
            else:
                return None
        else:
            if not is_model(tp):
                return None
            match = None
            for name, f in tp.model_fields.items():
                if part in (name, f.validation_alias):
                    match = f.annotation
            if match is None:
                return None
            tp = match
    tp = unwrap(tp)
    return tp if is_model(tp) else None
