"""The cyclic garbage collector's tuning for one long emulation run — the CLI's, nobody else's.

Rules of this module: it is the only code in mdms that touches the collector, and only
inside a :class:`GcTuning` context that the caller entered itself (``mdms run``, i.e.
:mod:`supervisor.run_cmd`, and bench/run_bench.py, which measures what the CLI does). A
library call — ``orchestrator.run``, ``supervisor.run``, the pytest fixture, a notebook —
gets no tuning unless it passes one, so a user's process keeps its collector as it was.

Theory of operation
-------------------
An emulated array holds tens of GC-tracked objects per cell, and trio allocates on every
task wake-up, so with the default thresholds the collector runs full collections that
traverse the whole array over and over — while the array is being built, too: every full
collection then walks everything built so far. Before it builds the array the world calls
:meth:`GcTuning.building`, which raises the thresholds to at least :data:`THRESHOLDS` at
once (young collections still run, over a larger young generation). Once the array is
built, the world calls
:meth:`GcTuning.settle`: a full collection first on larger arrays (it also resets the
collector's count of long-lived objects, without which full collections come far more
often; on small arrays it is not worth its own cost), then ``gc.freeze()`` moves everything
alive into the permanent generation, out of the collector's reach, and the thresholds are
raised to at least :data:`THRESHOLDS`, so what the run allocates from then on (messages in
flight, encoding caches, trio's frames) is collected rarely. Leaving the context unfreezes
and puts the caller's thresholds back. What it is worth is measured in bench/run_bench.py.
"""

from __future__ import annotations

import gc

__all__ = ["COLLECT_MIN_CELLS", "THRESHOLDS", "GcTuning"]

#: cyclic-GC thresholds (at least) while a tuned run goes on
THRESHOLDS = (50000, 20, 20)
#: arrays with at least this many cells get a full collection before the freeze
COLLECT_MIN_CELLS = 100


class GcTuning:
    """Context manager: within it, a run may tune the collector once its array is built.

    ``with GcTuning() as tuning: orchestrator.run(scenario, gc_tuning=tuning)``; on exit the
    collector is as it was on entry (thresholds, nothing frozen by the run).
    """

    def __init__(self) -> None:
        self._saved: tuple[int, int, int] | None = None
        self._frozen = False

    def __enter__(self) -> GcTuning:
        self._saved = gc.get_threshold()
        self._frozen = False
        return self

    def building(self) -> None:
        """The run is about to build its array (hundreds of thousands of long-lived
        objects on a large one): raise the thresholds now, so that full collections do not
        walk the half-built array over and over; :meth:`settle` follows once it is built."""
        if self._saved is None:
            raise RuntimeError("GcTuning.building outside its with block")
        self._raise()

    def settle(self, n_cells: int) -> None:
        """The run's long-lived objects (its array of ``n_cells`` cells) are built: collect
        (large arrays), freeze them, raise the thresholds."""
        if self._saved is None:
            raise RuntimeError("GcTuning.settle outside its with block")
        if n_cells >= COLLECT_MIN_CELLS:
            gc.collect()
        gc.freeze()
        self._frozen = True
        self._raise()

    @staticmethod
    def _raise() -> None:
        current = gc.get_threshold()
        gc.set_threshold(*(max(a, b) for a, b in zip(current, THRESHOLDS, strict=True)))

    def __exit__(self, *exc) -> None:
        if self._frozen:
            gc.unfreeze()
            self._frozen = False
        if self._saved is not None:
            gc.set_threshold(*self._saved)
            self._saved = None
