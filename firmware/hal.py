"""The cell's hardware abstraction layer: double-buffered registers sampled at tick boundaries.

Rules: the only path between plant and firmware; firmware reads latched inputs and writes
pending outputs, and only :meth:`HalBank.latch` moves values between the two sides.

Theory of operation
-------------------
A real MDMS cell's MC68HC11 sees its hardware through a few registers: two 16-bit encoder
counters (timer input captures counting quadrature edges of the x- and y-wheel motors), two
signed PWM duty registers (8-bit magnitude + direction bit to the H-bridges) and one port bit
for the presence sensor. This module emulates exactly that interface and nothing else.

All cells share one :class:`HalBank`, whose backing store is one row per cell in shared
register memory (flat ``array('h')`` buffers with numpy views on the same bytes, see
:class:`HalBank`), so that 10,000 cells cost a few vector copies per tick and a cell's
register access is a plain Python int read or write. Every register is
*double buffered* (docs/architecture.md, Time):

* plant → firmware: the orchestrator writes the sampled hardware into the *pending* input
  buffers (:meth:`HalBank.write_inputs`); :meth:`HalBank.latch` copies them to the *latched*
  inputs that firmware reads during the tick;
* firmware → plant: a cell writes its duty into the *pending* output row
  (:meth:`Registers.set_duty`); :meth:`HalBank.latch` copies the pending outputs to the
  *applied* duty that the plant uses over the next tick period.

So during a tick firmware only reads latched inputs and writes pending outputs, the plant only
reads applied outputs and writes pending inputs, and the values exchanged never depend on
the order in which trio runs the cell tasks: a duty computed in tick k is applied from the
boundary of tick k+1 (one RTI period of transport delay, like a register written in the RTI
handler and picked up by the PWM generator at its next period).

Orchestrator, per tick boundary (time ``t_k``)::

    hal.write_inputs(wheels.encoder_counts, presence(layout, objects, poses))
    hal.latch()                 # firmware now sees samples at t_k; plant gets duty of tick k-1
    tick.fire()                 # every cell task runs its tick (firmware.task.SharedTick)
    ... for each plant step in [t_k, t_k+1):
        wheels.step(hal.duty_fraction(), plant.cell_forces, dt); plant.step(wheels.surface_velocity)
"""

from __future__ import annotations

from array import array

import numpy as np

__all__ = ["DUTY_MAX", "ENCODER_MODULUS", "HalBank", "Registers", "encoder_delta"]

#: Full-scale PWM duty register value (8-bit magnitude; sign = direction bit).
DUTY_MAX = 255
#: Encoder counters are 16-bit and wrap.
ENCODER_MODULUS = 1 << 16


def encoder_delta(new: int, old: int) -> int:
    """Signed difference of two 16-bit wrapping counter values (what the MCU computes)."""
    return ((int(new) - int(old) + 0x8000) & 0xFFFF) - 0x8000


class HalBank:
    """Registers of ``n_cells`` cells in shared memory (row i = cell i).

    Attributes (read-only views for the orchestrator; firmware uses :meth:`registers`):

    * ``encoder`` (n, 2) int16 — latched encoder counters (x-wheel, y-wheel, cell frame)
    * ``presence`` (n,) bool — latched presence bit
    * ``duty_pending`` (n, 2) int16 — the duty registers as the cells last wrote them
    * ``duty`` (n, 2) int16 — applied duty registers in [-DUTY_MAX, DUTY_MAX]
    * ``ticks`` — number of latches so far

    Memory layout. The latched encoder counters and the pending duty registers live in two
    flat ``array('h')`` buffers, ``encoder_buffer`` and ``duty_buffer`` (two int16 per cell,
    x then y, at offset ``2·cell``) — the "register file" the cells address, like
    memory-mapped registers — and ``encoder`` / ``duty_pending`` are numpy views *of the
    same memory*. So a cell reads or writes one register as a plain Python int (an ``array``
    item access, several times cheaper than a numpy scalar), while the plant side moves all
    cells with one vectorised copy per tick (:meth:`latch`) and no per-tick allocation. The
    latched presence bits are also mirrored in a Python list of bools, ``presence_buffer``
    (same reason). The buffers keep their identity for the bank's lifetime, so firmware may
    hold on to them (:attr:`Registers.encoder_buffer` and the others); only the bank writes
    the input buffers.
    """

    def __init__(self, n_cells: int) -> None:
        if not isinstance(n_cells, int | np.integer) or n_cells < 0:
            raise ValueError(f"n_cells must be a non-negative int, got {n_cells!r}")
        n = int(n_cells)
        self.n_cells = n
        self._encoder_pending = np.zeros((n, 2), dtype=np.int16)
        self._presence_pending = np.zeros(n, dtype=bool)
        self.encoder_buffer = array("h", bytes(4 * n))
        self.duty_buffer = array("h", bytes(4 * n))
        self.encoder = np.frombuffer(self.encoder_buffer, dtype=np.int16).reshape(n, 2)
        self.presence = np.zeros(n, dtype=bool)
        self.duty_pending = np.frombuffer(self.duty_buffer, dtype=np.int16).reshape(n, 2)
        self.duty = np.zeros((n, 2), dtype=np.int16)
        self.ticks = 0
        self.presence_buffer: list[bool] = [False] * n
        self._any_presence = False

    # --- plant side ----------------------------------------------------------------------
    def write_inputs(self, encoder_counts=None, presence=None) -> None:
        """Store the hardware sampled at this boundary in the pending input buffers."""
        if encoder_counts is not None:
            enc = np.asarray(encoder_counts)
            if enc.shape != (self.n_cells, 2):
                raise ValueError(f"encoder_counts must have shape ({self.n_cells}, 2)")
            self._encoder_pending[:] = enc
        if presence is not None:
            pres = np.asarray(presence, dtype=bool)
            if pres.shape != (self.n_cells,):
                raise ValueError(f"presence must have shape ({self.n_cells},)")
            self._presence_pending[:] = pres

    def latch(self) -> None:
        """Tick boundary: pending inputs → latched inputs, pending duty → applied duty."""
        self.encoder[:] = self._encoder_pending  # into the cells' register memory
        pres = self._presence_pending
        any_now = bool(pres.any())
        if any_now or self._any_presence:  # all-clear stays all-clear: no list rebuild
            self.presence[:] = pres
            self.presence_buffer[:] = pres.tolist()
        self._any_presence = any_now
        self.duty[:] = self.duty_pending
        self.ticks += 1

    def duty_fraction(self) -> np.ndarray:
        """Applied duty as a float (n, 2) array in [-1, 1] (input of ``WheelBank.step``)."""
        return self.duty * (1.0 / DUTY_MAX)

    def registers(self, cell: int) -> Registers:
        """The register view of one cell."""
        if not (0 <= int(cell) < self.n_cells):
            raise ValueError(f"cell must be in [0, {self.n_cells}), got {cell!r}")
        return Registers(self, int(cell))


class Registers:
    """One cell's view of the HAL: encoder counts in, signed duty out, presence bit in.

    For tight firmware loops the register memory itself is exposed (the bank's buffers,
    stable identity): ``encoder_buffer[offset]`` / ``[offset + 1]`` are the latched x / y
    encoder counters and ``duty_buffer[offset]`` / ``[offset + 1]`` the x / y duty registers
    (``array('h')``); ``presence_buffer[cell]`` is the latched presence bit (a list of
    bools; read only). Writing ``duty_buffer`` directly skips :meth:`set_duty`'s
    saturation: the caller must keep the value within ±DUTY_MAX.
    """

    __slots__ = ("_off", "cell", "duty_buffer", "encoder_buffer", "presence_buffer")

    def __init__(self, bank: HalBank, cell: int) -> None:
        self.cell = cell
        self._off = 2 * cell
        self.encoder_buffer = bank.encoder_buffer
        self.duty_buffer = bank.duty_buffer
        self.presence_buffer = bank.presence_buffer

    @property
    def offset(self) -> int:
        """Index of this cell's x register in ``encoder_buffer`` / ``duty_buffer``."""
        return self._off

    @property
    def encoder_counts(self) -> tuple[int, int]:
        """Latched (x, y) encoder counters, 16-bit wrapping."""
        e = self.encoder_buffer
        i = self._off
        return e[i], e[i + 1]

    @property
    def presence(self) -> bool:
        """Latched presence-sensor bit."""
        return self.presence_buffer[self.cell]

    def set_duty(self, dx: int, dy: int) -> None:
        """Write the (x, y) duty registers; saturated to ±DUTY_MAX like the 8-bit hardware."""
        if type(dx) is not int:
            dx = int(dx)
        if type(dy) is not int:
            dy = int(dy)
        d = self.duty_buffer
        i = self._off
        d[i] = -DUTY_MAX if dx < -DUTY_MAX else DUTY_MAX if dx > DUTY_MAX else dx
        d[i + 1] = -DUTY_MAX if dy < -DUTY_MAX else DUTY_MAX if dy > DUTY_MAX else dy

    @property
    def duty(self) -> tuple[int, int]:
        """The pending (last written) duty registers."""
        d = self.duty_buffer
        i = self._off
        return d[i], d[i + 1]
