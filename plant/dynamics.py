"""Equations of motion on a fixed set of supports, and the integrator's RK4 step.

Rules
-----
- Everything the integrator evaluates as a right-hand side lives here, once: the
  lifted dynamics of eq. 18 / 23 (and their no-slip form, eq. 28) as a function of the
  named constants :class:`LiftedConstants`, and the one classical RK4 step that every
  path of :class:`plant.Plant` takes for the viscous and no-slip models (a whole step, a
  part of a step up to a support switch, the trial steps of the switch location, the
  stage values behind the cell forces). Coulomb friction is set valued at zero slip and
  is stepped by :mod:`plant.stick_slip` instead; :func:`step_map` is the one place that
  picks the map of a model.
- Pure float arithmetic, no validation: these are the hot paths. A right-hand side is
  built once per set of constants (a closure over their unpacked values) and then
  called four times per RK4 step.
- The per-cell sum of :mod:`plant.traction` is the independent reference these are
  tested against (tests/test_plant_traction.py, tests/test_plant_motion.py).

Theory of operation
-------------------
The state of an object is ``s = (x, y, theta, vx, vy, omega)`` of its CM;
``m Xddot = f`` and ``J omegadot = tau``. While the set of carrying supports is fixed,
the normal forces are linear in X (eq. 13), so (eq. 18, 23, 28, with X relative to an
origin ``o`` near the supports and ``F(X) = k_s X + f_o``):

    f   = F(X) - b_trans Xdot + omega (L_y, -L_x)
    tau = tau_o + k_stau . X - X x F(X) - (L x Xdot) - omega c(X)

with the rotational damping ``c(X) = rot_0 + rot_x X + rot_y Y + rot_2 |X|^2`` (eq. 23,
``calX N^T`` lifted) and the no-slip lever ``L(X) = (lever_x, lever_y) - lever_1 X``
(eq. 28; zero for the sliding models). Neither depends on theta, so theta only
integrates omega. The constants are the paper's constants of motion: they are
recomputed only when the supports (or the wheel speeds) change (§3.5).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from .stick_slip import StickSlip, stick_slip_step

__all__ = [
    "Dynamics",
    "LiftedConstants",
    "lifted_dynamics",
    "right_hand_side",
    "rk4",
    "step_map",
]

Dynamics = Callable[[float, float, float, float, float], tuple[float, float, float]]
"""A right-hand side ``acc(x, y, vx, vy, omega) -> (ax, ay, alpha)``."""


class LiftedConstants(NamedTuple):
    """The constants of motion of one support set and one set of wheel speeds, in the
    coordinates ``X - o`` relative to the support set's origin ``o = (o_x, o_y)`` (eq. 18,
    23; 25/26; 28). Built by :mod:`plant.constants_of_motion`; read by
    :func:`lifted_dynamics` and the bulk path (:mod:`plant.bulk`)."""

    ks_xx: float  # k_s (2 x 2), eq. 18
    ks_xy: float
    ks_yx: float
    ks_yy: float
    fo_x: float  # f_o at X = o, eq. 18
    fo_y: float
    kst_x: float  # k_stau, eq. 23
    kst_y: float
    tau_o: float  # tau_o at X = o, eq. 23
    b_trans: float  # translational damping (mu W viscous, n b^N no-slip, 0 Coulomb)
    rot_0: float  # rotational damping c(X), eq. 23
    rot_x: float
    rot_y: float
    rot_2: float
    lever_x: float  # no-slip lever L(X), eq. 28
    lever_y: float
    lever_1: float
    o_x: float  # the origin o (array frame)
    o_y: float


def lifted_dynamics(c: LiftedConstants, inv_m: float = 1.0, inv_J: float = 1.0) -> Dynamics:
    """The right-hand side of the lifted dynamics (module docstring) for constants ``c``:
    ``acc(x, y, vx, vy, omega) = (f_x / m, f_y / m, tau / J)`` with ``inv_m = 1 / m``,
    ``inv_J = 1 / J``. With the defaults (1.0: exact) it returns the wrench ``(f_x, f_y,
    tau)`` itself.

    The constants are bound as default values of ``acc``'s trailing parameters (read as
    fast locals, and bound without building closure cells: a closed-loop field builds a
    new right-hand side at every step); call it with the five state values only."""
    # k: k_s, f: f_o, q: k_stau, t0: tau_o, bt: b_trans, e: rot_*, l: lever_*, o: origin
    (k00, k01, k10, k11, f0, f1, q0, q1, t0, bt, e0, ex, ey, e2, l0, l1, l2, ox, oy) = c

    def acc(
        x, y, vx, vy, w,
        k00=k00, k01=k01, k10=k10, k11=k11, f0=f0, f1=f1, q0=q0, q1=q1, t0=t0, bt=bt,
        e0=e0, ex=ex, ey=ey, e2=e2, l0=l0, l1=l1, l2=l2, ox=ox, oy=oy, im=inv_m, iJ=inv_J,
    ):  # fmt: skip
        X = x - ox
        Y = y - oy
        Fx = k00 * X + k01 * Y + f0
        Fy = k10 * X + k11 * Y + f1
        Lx = l0 - l2 * X
        Ly = l1 - l2 * Y
        ax = (Fx - bt * vx + w * Ly) * im
        ay = (Fy - bt * vy - w * Lx) * im
        al = (
            t0
            + q0 * X
            + q1 * Y
            - (X * Fy - Y * Fx)
            - (Lx * vy - Ly * vx)
            - w * (e0 + ex * X + ey * Y + e2 * (X * X + Y * Y))
        ) * iJ
        return ax, ay, al

    return acc


def right_hand_side(
    friction: str, c: LiftedConstants, geom, V_A: np.ndarray, cW: float, inv_m: float, inv_J: float
):
    """What the integrator steps with for the friction model ``friction`` (a name of
    ``FRICTION_MODELS``): :func:`lifted_dynamics` of the constants ``c`` (viscous eq. 18/23,
    no-slip eq. 28), or for Coulomb friction the stick-slip data of the support set
    ``geom`` and the wheel speeds ``V_A`` (:class:`plant.stick_slip.StickSlip`, ``cW = mu
    W``). :func:`step_map` says which map takes it."""
    if friction == "coulomb":
        return StickSlip(geom, V_A, cW, 1.0 / inv_m, 1.0 / inv_J)
    return lifted_dynamics(c, inv_m, inv_J)


def step_map(friction: str) -> Callable:
    """The one-step map ``(s, h, rhs) -> (new state, stages)`` of the friction model: the
    classical RK4 step (:func:`rk4`) for the viscous and no-slip models, the stick-slip
    step (:func:`plant.stick_slip.stick_slip_step`) for Coulomb friction."""
    return stick_slip_step if friction == "coulomb" else rk4


def rk4(s: tuple, h: float, acc: Dynamics) -> tuple[tuple, tuple]:
    """One classical RK4 step of length ``h`` from the state ``s`` (pure floats).

    Returns ``(new state, stages)``: ``stages`` holds the four stage values
    ``(x, y, vx, vy, omega)`` of the step, flattened (20 floats), for the cell forces
    (:mod:`plant.cell_forces`)."""
    x, y, th, vx, vy, w = s
    h2 = 0.5 * h
    a1, b1, c1 = acc(x, y, vx, vy, w)
    x2, y2, vx2, vy2, w2 = x + h2 * vx, y + h2 * vy, vx + h2 * a1, vy + h2 * b1, w + h2 * c1
    a2, b2, c2 = acc(x2, y2, vx2, vy2, w2)
    x3, y3, vx3, vy3, w3 = x + h2 * vx2, y + h2 * vy2, vx + h2 * a2, vy + h2 * b2, w + h2 * c2
    a3, b3, c3 = acc(x3, y3, vx3, vy3, w3)
    x4, y4, vx4, vy4, w4 = x + h * vx3, y + h * vy3, vx + h * a3, vy + h * b3, w + h * c3
    a4, b4, c4 = acc(x4, y4, vx4, vy4, w4)
    h6 = h / 6.0
    new = (
        x + h6 * (vx + 2 * vx2 + 2 * vx3 + vx4),
        y + h6 * (vy + 2 * vy2 + 2 * vy3 + vy4),
        th + h6 * (w + 2 * w2 + 2 * w3 + w4),
        vx + h6 * (a1 + 2 * a2 + 2 * a3 + a4),
        vy + h6 * (b1 + 2 * b2 + 2 * b3 + b4),
        w + h6 * (c1 + 2 * c2 + 2 * c3 + c4),
    )
    stages = (x, y, vx, vy, w, x2, y2, vx2, vy2, w2, x3, y3, vx3, vy3, w3, x4, y4, vx4, vy4, w4)
    return new, stages
