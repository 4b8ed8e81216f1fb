"""Cell forces: the traction each cell applied to the objects over the last step.

Rules
-----
- Everything that turns the last step into per-cell forces (the load on the wheels of a
  full emulation, read after every step) lives here. The force of a cell is its
  traction averaged over the step with the RK4 weights, so that
  ``sum_i F_i == m dv / dt`` exactly as the integrator moved the object, across support
  switches too.
- Computed lazily, from the substeps the integrator kept (:class:`plant.body.Substep`):
  nothing is evaluated unless the forces are read.
- The traction law is :func:`plant.traction.traction` (the per-cell reference), except
  for the viscous model, whose RK4 mean is reduced to stage moments (below);
  tests/test_run_hardware.py checks it against an RK4 built from the public
  ``plant.cell_forces`` / ``plant.normal_forces``, and against momentum.
- With a traction limit, a substep that reached it (:func:`plant.traction_limit.saturates`,
  the integrator's own test) is averaged from the clipped per-cell law at its four stages.
- Objects do not interact: a cell under two objects carries the sum of both.

Theory of operation
-------------------
Cell i carries ``N_i = W M_i . z`` (eq. 13, ``z = (1, X - o_x, Y - o_y)``) and is
dragged at ``V_i - u_i`` with ``u_i = (v_x - omega (P_iy - y), v_y + omega (P_ix - x))``
the object's velocity at the cell (eq. 14), so its RK4-weighted mean over a substep,
``F_i = sum_s w_s mu N_i(s) (V_i - u_i(s))`` with ``w = (1, 2, 2, 1) h / (6 dt)``, is

    F_i = mu W [ V_i (M_i . m_1) - M_i . (m_x, m_y) + (P_iy - o_y, o_x - P_ix) (M_i . m_w) ]

with the stage moments ``m_q = sum_s w_s z_s q_s`` of ``q = 1``,
``q_x = v_x + omega (Y - o_y)``, ``q_y = v_y - omega (X - o_x)`` and ``q = omega``
(:func:`stage_moments`, :func:`viscous_cell_forces`): one (n_A, 3) x (3, 4) product per
substep instead of four per-cell evaluations of eq. 13-14. No-slip evaluates the traction law at the four
stages; Coulomb friction is the sum of the impulses of the step's two kicks
(:mod:`plant.stick_slip`: sliding axes ``mu N_i`` against the slip, sticking axes their
static share), divided by dt.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from .body import Body
from .dynamics import right_hand_side, step_map
from .traction import traction
from .traction_limit import LimitedStep, limited_step, saturates

__all__ = ["CellForces", "stage_moments", "viscous_cell_forces"]


def stage_moments(stages, h: float, ox: float, oy: float, scale: float) -> np.ndarray:
    """The (3, 4) stage moments ``[m_1, m_x, m_y, m_w]`` (module docstring) of an RK4
    substep of length h from its stage values (:func:`plant.dynamics.rk4`; positions
    relative to the support origin ``(ox, oy)``), times ``scale`` (= mu W / dt)."""
    (x1, y1, vx, vy, w, x2, y2, vx2, vy2, w2, x3, y3, vx3, vy3, w3, x4, y4, vx4, vy4, w4) = stages
    X1, Y1, X2, Y2 = x1 - ox, y1 - oy, x2 - ox, y2 - oy
    X3, Y3, X4, Y4 = x3 - ox, y3 - oy, x4 - ox, y4 - oy
    o1 = h / 6.0 * scale
    o2 = 2.0 * o1
    # rows: the weights w_s z_s (3, 4) and the stage values q_s (4, 4), built flat
    Z = np.array([
        o1, o2, o2, o1,
        o1 * X1, o2 * X2, o2 * X3, o1 * X4,
        o1 * Y1, o2 * Y2, o2 * Y3, o1 * Y4,
    ]).reshape(3, 4)  # fmt: skip
    Q = np.array([
        1.0, vx + w * Y1, vy - w * X1, w,
        1.0, vx2 + w2 * Y2, vy2 - w2 * X2, w2,
        1.0, vx3 + w3 * Y3, vy3 - w3 * X3, w3,
        1.0, vx4 + w4 * Y4, vy4 - w4 * X4, w4,
    ]).reshape(4, 4)  # fmt: skip
    # the sum over the four stages in stage order (np.add.accumulate: the compiled kernel's
    # order, module plant.drive; a BLAS product may fuse or block)
    return np.add.accumulate(Z[:, :, None] * Q, axis=1)[:, -1]


def viscous_cell_forces(M: np.ndarray, m: np.ndarray, V_A: np.ndarray, perp: np.ndarray):
    """The (n_A, 2) viscous forces of the carrying cells from the stage moments ``m`` (3, 4)
    (module docstring): ``V_i (M_i . m_1) - M_i . (m_x, m_y) + perp_i (M_i . m_w)``, each
    ``M_i . m`` summed over its three terms in order (the compiled kernel's order)."""
    Mm = np.add.accumulate(M[:, :, None] * m, axis=1)[:, -1]
    f = V_A * Mm[:, :1]
    f -= Mm[:, 1:3]
    f += perp * Mm[:, 3:]
    return f


class CellForces:
    """The (n_cells, 2) step-averaged cell forces of a plant, recomputed on demand.

    ``view`` is the read-only array users get. The plant sets ``valid = False`` after every
    step and calls :meth:`update` before a read that finds it False (only the rows
    written last time are cleared)."""

    __slots__ = ("_buf", "_rows", "dt", "friction", "law", "limit", "mu", "valid", "view")

    def __init__(self, n_cells: int, friction: str, mu: float, dt: float, law, limit=None):
        self._buf = np.zeros((n_cells, 2))  # written here; users get a read-only view
        self.view = self._buf.view()
        self.view.setflags(write=False)
        self._rows: tuple = ()  # the row sets written by the last update
        self.valid = True
        self.friction = friction
        self.mu = mu
        self.dt = dt
        self.law = law
        self.limit = limit  # plant.traction_limit.TractionLimit or None

    def __getstate__(self):
        return {k: getattr(self, k) for k in self.__slots__ if k != "view"}

    def __setstate__(self, state) -> None:
        for k, v in state.items():
            setattr(self, k, v)
        self.view = self._buf.view()
        self.view.setflags(write=False)

    @property
    def rows(self) -> tuple:
        """The row sets (cell index arrays) the buffer holds forces in; every other row is
        zero."""
        return self._rows

    @property
    def buffer(self) -> np.ndarray:
        """The (n_cells, 2) buffer itself, writable: :mod:`plant.drive`'s compiled kernel
        writes the forces of its steps here and then calls :meth:`written`."""
        return self._buf

    def written(self, rows: tuple) -> None:
        """The buffer now holds the forces of the last step in the row sets ``rows`` (the
        rows :meth:`update` would have written, every other row zero): valid."""
        self._rows = rows
        self.valid = True

    def update(self, bodies: Iterable[Body]) -> None:
        """Step-averaged traction of every carrying cell over the bodies' last substeps."""
        cf = self._buf
        prev = self._rows
        written = []
        viscous = self.friction == "viscous"
        for b in bodies:
            for sset, coeffs, V_A, start, h, stages in b.substeps:  # Substep fields
                if h <= 0.0:
                    continue
                geom = sset.geom
                if stages is None:  # the substep's RK4 stages (Coulomb: impulses) again
                    stepf = step_map(self.friction)
                    if self.friction == "coulomb":
                        acc = coeffs  # the stick-slip data of the substep
                    else:
                        cW = self.mu * b.W
                        acc = right_hand_side(
                            self.friction, coeffs, geom, V_A, cW, b.inv_m, b.inv_J
                        )
                        if self.limit is not None:  # the integrator's map, checked
                            acc = LimitedStep(acc, geom, V_A, b.W, b.inv_m, b.inv_J, self.limit)
                            stepf = limited_step
                    stages = stepf(start, h, acc)[1]
                clipped = self.limit is not None and (
                    self.friction != "coulomb" and saturates(geom, V_A, b.W, self.limit, stages)
                )
                if viscous and not clipped:
                    scale = self.mu * b.W / self.dt
                    m = stage_moments(stages, h, coeffs.o_x, coeffs.o_y, scale)
                    f = viscous_cell_forces(geom.M, m, V_A, sset.perp)
                elif self.friction == "coulomb":
                    f = (stages[0] + stages[1]) * (1.0 / self.dt)  # the two kicks' impulses
                else:
                    f = self._per_cell(b, geom, V_A, stages[0:5])
                    f += self._per_cell(b, geom, V_A, stages[15:20])
                    f += 2.0 * (
                        self._per_cell(b, geom, V_A, stages[5:10])
                        + self._per_cell(b, geom, V_A, stages[10:15])
                    )
                    f *= h / (6.0 * self.dt)
                written.append((sset.active, f))
        if len(written) == 1 and len(prev) == 1 and prev[0] is written[0][0]:
            cf[written[0][0]] = f  # the common case: one object, same supports as last time
        else:
            for a in prev:  # the rows written last time (all other rows are zero)
                cf[a] = 0.0
            for act, f in written:  # act: sorted, no repeats, so += is exact; a cell under
                cf[act] += f  # two objects, or a set met twice in one step, accumulates
        self._rows = tuple(act for act, _ in written)
        self.valid = True

    def _per_cell(self, b: Body, geom, V_A: np.ndarray, stage) -> np.ndarray:
        """The traction law (eq. 14 / 24 / 27) per carrying cell at one RK4 stage
        ``(x, y, vx, vy, omega)``."""
        x, y, vx, vy, w = stage
        limit = None if self.limit is None else self.limit.mu_s
        N = None
        if self.friction != "no-slip" or limit is not None:
            N = np.maximum(geom.normal_forces(b.W, x, y), 0.0)
        return traction(
            geom.P, N, V_A, (x, y), (vx, vy), w, self.mu, self.friction, self.law, limit
        )
