"""What the cell runtimes observe about the firmware: errors, cell events, command ages.

Rules: observations only — nothing here changes what a cell does or sends (a run with the
log on or off produces the same bytes). One :class:`CellLog` is shared by every
:class:`firmware.task.CellRuntime` of an array; the supervisor reads it for
``summary.json`` (``firmware_errors``, ``network.command_age_s``), ``cell_events.csv`` and
the stop rule of ``[cell] on_error = "abort"``.

Theory of operation
-------------------
* **Firmware errors.** A handler that raises is contained by its runtime, which records a
  :class:`HandlerError` (cell, emulated time, handler, exception type and message, the
  formatted traceback) with :meth:`CellLog.error`. The first :data:`MAX_ERRORS` are kept
  (``errors_total`` counts them all: a handler that raises at every watchdog reset would
  otherwise grow the list without bound); :attr:`CellLog.aborted` is the first error under
  ``on_error = "abort"``, which ends the run.
* **Cell events** (``events=True``): ``(t, cell, event, detail)`` rows in the order the
  runtimes report them — ``boot`` (power-on), ``reboot`` (after a crash fault or a
  watchdog reset; detail the cause), ``crash``, ``halt``, ``localised`` (a new declared
  location), ``firmware_error``, ``first_command``. Rows of one tick come in the order the
  cells ran, which differs between cell executors; :meth:`CellLog.event_rows` sorts them by
  ``(t, cell, sequence)`` so the file is the same whatever ran the cells.
* **Command age.** At every delivery of a ``cellnet.Command`` to a cell, its age
  ``now - Command.t`` (the camera frame time the command was computed from): per cell the
  count, sum and maximum, and over the array a histogram of :data:`AGE_BIN` bins for the
  percentiles (exact maximum).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["AGE_BIN", "MAX_ERRORS", "CellLog", "HandlerError"]

#: errors kept in :attr:`CellLog.errors` (the rest are only counted)
MAX_ERRORS = 100
#: resolution of the command-age percentiles, s
AGE_BIN = 0.0005
_AGE_BINS = 20000  # up to 10 s; older commands go into the last bin


@dataclass(frozen=True)
class HandlerError:
    """A firmware handler raised: which cell, when (emulated s), which handler, the
    exception's type name and message, and the formatted traceback."""

    cell: int
    t: float
    handler: str
    exception: str
    message: str
    traceback: str = field(default="", repr=False)
    error: BaseException | None = field(default=None, repr=False, compare=False)

    def record(self) -> dict[str, Any]:
        """The ``summary.json`` form (``firmware_errors`` entries)."""
        return {
            "cell": self.cell,
            "t": self.t,
            "handler": self.handler,
            "exception": self.exception,
            "message": self.message,
        }


class CellLog:
    """The observations of the runtimes of ``n_cells`` cells (the module docstring);
    ``events``: keep cell events (``cell_events.csv``)."""

    def __init__(self, n_cells: int, events: bool = False) -> None:
        self.n_cells = int(n_cells)
        self.errors: list[HandlerError] = []
        self.errors_total = 0
        self.aborted: HandlerError | None = None
        self.events: list[tuple[float, int, int, str, str]] | None = [] if events else None
        self.age_n = [0] * self.n_cells
        self.age_sum = [0.0] * self.n_cells
        self.age_max = [0.0] * self.n_cells
        self._hist = [0] * _AGE_BINS

    # --- errors -------------------------------------------------------------------------
    def error(self, err: HandlerError, abort: bool) -> None:
        self.errors_total += 1
        if len(self.errors) < MAX_ERRORS:
            self.errors.append(err)
        if abort and self.aborted is None:
            self.aborted = err
        self.event(err.t, err.cell, "firmware_error", f"{err.handler}: {err.exception}")

    # --- cell events --------------------------------------------------------------------
    def event(self, t: float, cell: int, name: str, detail: str = "") -> None:
        ev = self.events
        if ev is not None:
            ev.append((t, cell, len(ev), name, detail))

    def localised(self, t: float, cell: int, loc) -> None:
        if self.events is not None:
            (r, c), h = loc
            self.event(t, cell, "localised", f"row {r} col {c} heading {h}")

    def event_rows(self) -> list[tuple[float, int, str, str]]:
        """``(t, cell, event, detail)`` sorted by time, then cell, then report order."""
        rows = sorted(self.events or ())
        return [(t, cell, name, detail) for t, cell, _, name, detail in rows]

    # --- command age --------------------------------------------------------------------
    def command(self, t: float, cell: int, msg) -> None:
        """The Command ``msg`` was delivered to ``cell`` at ``t``."""
        age = t - msg.t
        if age < 0.0:  # (Command.t is single precision)
            age = 0.0
        n = self.age_n[cell]
        self.age_n[cell] = n + 1
        self.age_sum[cell] += age
        if age > self.age_max[cell]:
            self.age_max[cell] = age
        i = int(age / AGE_BIN)
        self._hist[i if i < _AGE_BINS else _AGE_BINS - 1] += 1
        if n == 0 and self.events is not None:
            self.event(t, cell, "first_command", f"object {msg.object_id}, age {age:.4f} s")

    def command_age(self) -> dict[str, Any]:
        """``{count, p50, p95, max, mean}`` over every delivery [s] (percentiles to
        :data:`AGE_BIN`); null figures when no command was delivered."""
        n = sum(self.age_n)
        if n == 0:
            return {"count": 0, "p50": None, "p95": None, "max": None, "mean": None}
        top = max(self.age_max)
        return {
            "count": n,
            "p50": min(top, self._quantile(0.5, n)),
            "p95": min(top, self._quantile(0.95, n)),
            "max": top,
            "mean": sum(self.age_sum) / n,
        }

    def _quantile(self, q: float, n: int) -> float:
        need = q * n
        acc = 0
        for i, k in enumerate(self._hist):
            acc += k
            if k and acc >= need:
                return (i + 1) * AGE_BIN
        return _AGE_BINS * AGE_BIN

    def cell_command_age(self) -> list[tuple[int, float | None, float | None]]:
        """Per cell ``(deliveries, mean age, max age)`` [s] (None without a delivery)."""
        out = []
        for n, s, m in zip(self.age_n, self.age_sum, self.age_max, strict=True):
            out.append((n, s / n if n else None, m if n else None))
        return out
