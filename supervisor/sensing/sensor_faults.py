"""Faults of the cells' presence sensors: ``sensor_stuck`` and ``sensor_flip``.

Rules: applied where the presence bits are read (:meth:`supervisor.hardware.EmulatedHardware.latch`,
once per RTI latch), after the plant has said which cells are under an object, so the
firmware and everything downstream see only the faulty bit; the network ignores these
kinds (``cellnet.faults.SENSOR_FAULT_KINDS``). Randomness: one numpy Generator per
fault, ``cellnet.streams.rng(seed, "sensor:<fault index>")``, drawn once per latch while
the fault is active, so adding a fault never shifts another stream.

Theory of operation
-------------------
* ``sensor_stuck`` (``cells``, ``value`` 0 or 1, window [start, end)): the listed cells
  read ``value`` whatever is above them;
* ``sensor_flip`` (``p``, ``cells`` or every cell, window): each listed cell's reading is
  inverted with probability ``p`` at each latch.

Faults apply in the order they are listed (a flip after a stuck fault flips the stuck
value).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SensorFaults"]


class SensorFaults:
    """The sensor faults of one run. ``faults``: ``cellnet.Fault`` records (others are
    ignored); ``layout``: the ``plant.ArrayLayout`` (fault cells are ``[row, col]``)."""

    def __init__(self, faults, layout, seed: int) -> None:
        from cellnet import rng
        from cellnet.faults import SENSOR_FAULT_KINDS

        self.entries = []
        n = len(layout.positions)
        for i, f in enumerate(faults):
            if f.kind not in SENSOR_FAULT_KINDS:
                continue
            if f.cells:
                idx = [layout.cell_at(int(r), int(c)) for r, c in f.cells]
                if any(c is None for c in idx):
                    raise ValueError(f"faults[{i}].cells: every entry must be a cell of the array")
                cells = np.asarray(sorted(set(idx)), dtype=np.int64)
            else:
                cells = np.arange(n, dtype=np.int64)
            self.entries.append((f, cells, rng(int(seed), f"sensor:{i}")))

    def __bool__(self) -> bool:
        return bool(self.entries)

    def apply(self, t: float, present: np.ndarray) -> np.ndarray:
        """The bits the sensors read at ``t`` given the true ``present`` (n,) bool
        (modified in place and returned)."""
        for f, cells, g in self.entries:
            if not f.start <= t < f.end:
                continue
            if f.kind == "sensor_stuck":
                present[cells] = bool(f.value)
            else:
                flip = g.random(len(cells)) < f.p
                present[cells[flip]] ^= True
        return present
