"""Traction between the wheels and the object; net force and torque (paper §2.3-2.5).

Theory of operation
-------------------
Notation as in the paper: cell positions X_i, wheel (surface) velocities V_i, normal
forces N_i (eq. 13), object CM X_cm, velocity Xdot_cm and rotation speed omega
(counter-clockwise). With ``r_i = X_i - X_cm`` the velocity of the object's bottom at
cell i is ``u_i = Xdot_cm + omega k x r_i = Xdot_cm - omega J r_i`` with
``J = [[0, 1], [-1, 0]]``, so the slip of eq. 14 is
``V_i - Xdot_cm + omega J r_i = V_i - u_i``.

Per-cell traction on the object (the reference model, :func:`cell_forces`):

- viscous, eq. 14: ``f_i = mu (V_i - u_i) N_i``;
- Coulomb, eq. 24: each roller wheel pushes only along its own axis, with the sign of
  the slip along that axis: ``f_i = mu sign(V_i - u_i) N_i`` componentwise while it
  slides. (Eq. 24 writes ``sign(V_i)``, which is the same under its full-sliding
  assumption.) At zero slip the law is set valued (stiction: any force up to ``mu N_i``);
  this reference returns 0 there, and the integrator decides the static forces by the
  stick-slip kick of :mod:`plant.stick_slip`;
- no-slip, eq. 27: the wheels roll on the object and are back-driven; with reference
  speeds ``V_i`` (the commanded wheel speeds) each wheel pushes
  ``f_i = (K_m G / R_m) V_i - b^N u_i``, ``b^N = B_m + K_m^2/R_m + K_m G/R_m``, for every
  cell in contact (N_i > 0).

Traction limit (off by default): with ``traction_limit = mu_s`` no wheel pushes harder
than ``mu_s N_i`` along its axis; the viscous and no-slip forces are clipped to that
(:mod:`plant.traction_limit`).

Net force ``f = sum f_i`` and torque about the CM ``tau = sum r_i x f_i``
(``a x b = a_x b_y - a_y b_x``): :func:`wrench`.

Rules
-----
- This module is the per-cell reference model: every traction law is written here once,
  per cell, exactly as the paper states it. The integrator's fast paths (the lifted
  constants of motion of :mod:`plant.constants_of_motion`, the cell forces of
  :mod:`plant.cell_forces`) are tested against it (tests/test_plant_traction.py,
  tests/test_run_hardware.py).
- The sign corrections of eq. 23 and eq. 28 (below) are decided here, by the per-cell
  sum, and the lifted constants follow them.

Sign notes. Eq. 23 as printed has ``+ X_cm x (f_o + k_s X_cm)`` in its first line and
``- (f_o + k_s X_cm) x X_cm`` in its second; both equal ``+ X_cm x (...)``, which
contradicts eq. 22 (``- mu X_cm x V N^T``) and eq. 19 (torque ``(X_i - X_cm) x f_i``).
The per-cell sum here gives eq. 19/22: ``- X_cm x (f_o + k_s X_cm)``. Likewise eq. 28
prints the rotation term of the no-slip force as ``-omega b^N J (sum X_i - n X_cm)``;
summing eq. 27 with the surface velocity of eq. 14 gives ``+omega b^N J (sum X_i - n
X_cm)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import cell_positions, number, positive, vec2, velocities

__all__ = [
    "FRICTION_MODELS",
    "NoSlipMotor",
    "cell_forces",
    "friction_coefficient",
    "friction_model",
    "motor_law",
    "traction",
    "traction_limit_coefficient",
    "wrench",
]

FRICTION_MODELS = ("viscous", "coulomb", "no-slip")
_ALIASES = {"noslip": "no-slip", "no_slip": "no-slip"}


def friction_model(friction) -> str:
    """The friction model's name (one of ``FRICTION_MODELS``; aliases ``noslip``,
    ``no_slip``), or ``ValueError`` naming ``friction``."""
    f = _ALIASES.get(friction, friction)
    if f not in FRICTION_MODELS:
        raise ValueError(f"friction: must be one of {FRICTION_MODELS}, got {friction!r}")
    return f


@dataclass(frozen=True)
class NoSlipMotor:
    """Motor constants of eq. 27 (wheel radius and gearing lumped in).

    R_m: coil resistance (ohm); B_m: damping (N s/m at the wheel surface);
    K_m: torque / back-emf constant (N/A, V s/m at the wheel surface);
    G: proportional speed-feedback gain (V s/m).
    """

    R_m: float = 2.0
    B_m: float = 0.05
    K_m: float = 0.5
    G: float = 4.0

    def __post_init__(self):
        for name in ("R_m", "K_m", "G"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: must be positive and finite, got {v!r}")
        if not np.isfinite(self.B_m) or self.B_m < 0:
            raise ValueError(f"B_m: must be non-negative and finite, got {self.B_m!r}")

    @property
    def force_gain(self) -> float:
        """``K_m G / R_m``: force per unit reference speed (eq. 27, N s/m)."""
        return self.K_m * self.G / self.R_m

    @property
    def damping(self) -> float:
        """``b^N = B_m + K_m^2/R_m + K_m G/R_m`` (eq. 27, N s/m)."""
        return self.B_m + self.K_m**2 / self.R_m + self.K_m * self.G / self.R_m


def motor_law(motor) -> tuple[float, float]:
    """``(K_m G / R_m, b^N)`` of eq. 27 from motor constants (any object with ``R_m``,
    ``B_m``, ``K_m``, ``G``, e.g. :class:`NoSlipMotor`), or ``ValueError`` naming ``motor``."""
    if motor is None:
        raise ValueError("motor: the no-slip model needs motor constants (plant.NoSlipMotor)")
    try:
        R, B, K, G = (float(motor.R_m), float(motor.B_m), float(motor.K_m), float(motor.G))
    except AttributeError:
        raise ValueError(
            "motor: must have attributes R_m, B_m, K_m, G (e.g. plant.NoSlipMotor)"
        ) from None
    if not (R > 0 and K > 0 and G > 0 and B >= 0) or not np.isfinite([R, B, K, G]).all():
        raise ValueError("motor: R_m, K_m, G must be positive and B_m non-negative")
    return K * G / R, B + K * K / R + K * G / R


def friction_coefficient(mu) -> float:
    """The friction coefficient mu (viscous s/m, Coulomb dimensionless) as a float > 0, or
    ``ValueError`` naming ``mu``."""
    return positive(mu, "mu")


def traction(P, N, V, cm, vel, omega, mu, friction, law, limit=None):
    """:func:`cell_forces` without argument validation: the traction law of ``friction``
    (a name of ``FRICTION_MODELS``) per cell, (n, 2). ``law`` is :func:`motor_law`'s pair
    for no-slip (else unused); ``N`` may be None for no-slip (all cells in contact) unless
    a traction ``limit`` mu_s is given: then every wheel's force is clipped to
    ``[-mu_s N_i, mu_s N_i]`` (viscous, no-slip; :mod:`plant.traction_limit`)."""
    r = P - cm
    u = np.empty_like(r)
    u[:, 0] = vel[0] - omega * r[:, 1]
    u[:, 1] = vel[1] + omega * r[:, 0]
    if friction == "viscous":
        f = mu * (V - u) * N[:, None]
    elif friction == "coulomb":
        return mu * np.sign(V - u) * N[:, None]
    else:
        kf, b = law
        f = kf * V - b * u
        if N is not None:
            f[~(N > 0)] = 0.0
    if limit is not None:
        cap = limit * N[:, None]
        np.clip(f, -cap, cap, out=f)
    return f


def traction_limit_coefficient(traction_limit, friction: str) -> float | None:
    """The traction limit mu_s (dimensionless, > 0) or None (no limit), or ``ValueError``
    naming ``traction_limit``: Coulomb friction takes none (mu is its limit)."""
    if traction_limit is None:
        return None
    mu_s = positive(traction_limit, "traction_limit")
    if friction == "coulomb":
        raise ValueError(
            "traction_limit: Coulomb friction is already limited by mu N_i on every wheel "
            "(eq. 24); the limit applies to the viscous and no-slip models"
        )
    return mu_s


def _validate(cells, N, V, cm, vel, omega, mu, friction, motor, limit=None):
    P = cell_positions(cells)
    n = len(P)
    fr = friction_model(friction)
    lim = traction_limit_coefficient(limit, fr)
    if N is None:
        if fr != "no-slip" or lim is not None:
            raise ValueError(
                "N: normal forces are required for the sliding friction models and the "
                "traction limit"
            )
        Nn = None
    else:
        try:
            Nn = np.asarray(N, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("N: must be an (n,) array of normal forces") from None
        if Nn.shape != (n,):
            raise ValueError(f"N: must have shape ({n},), got {Nn.shape}")
        if not np.all(np.isfinite(Nn)) or np.any(Nn < 0):
            raise ValueError("N: normal forces must be finite and non-negative")
    Vv = velocities(V, n)
    c = vec2(cm, "cm")
    v = vec2(vel, "vel")
    w = number(omega, "omega")
    m = friction_coefficient(mu) if fr != "no-slip" else 0.0
    law = motor_law(motor) if fr == "no-slip" else None
    return P, Nn, Vv, c, v, w, m, fr, law, lim


def cell_forces(
    cells, N, V, cm, vel, omega, mu, friction="viscous", motor=None, traction_limit=None
) -> np.ndarray:
    """Traction each cell applies to the object, (n, 2) newtons (eq. 14 / 24 / 27).

    Parameters
    ----------
    cells : (n, 2) support positions; N : (n,) normal forces (eq. 13; may be None for
        no-slip, meaning all cells in contact); V : (n, 2) wheel surface velocities
        (no-slip: reference speeds r_i of eq. 27); cm : (2,) CM position;
        vel : (2,) CM velocity; omega : rotation speed (rad/s, CCW); mu : friction
        coefficient (s/m for viscous, dimensionless for Coulomb; unused for no-slip);
        friction : "viscous" | "coulomb" | "no-slip"; motor : motor constants
        (:class:`NoSlipMotor`) for no-slip; traction_limit : mu_s, the largest force per
        wheel in units of its normal force (viscous, no-slip; None: no limit).

    The reaction on the wheels is the negative of this.
    """
    args = _validate(cells, N, V, cm, vel, omega, mu, friction, motor, traction_limit)
    return traction(*args)


def wrench(cells, N, V, cm, vel, omega, mu, friction="viscous", motor=None, traction_limit=None):
    """Net force (2,) and torque about the CM of all cells: the per-cell reference sum.

    ``f = sum_i f_i``, ``tau = sum_i (X_i - X_cm) x f_i`` with ``f_i`` of
    :func:`cell_forces` (eq. 14 / 24 / 27; eq. 16 and 21 before simplification).
    """
    P, Nn, Vv, c, v, w, m, fr, law, lim = _validate(
        cells, N, V, cm, vel, omega, mu, friction, motor, traction_limit
    )
    f = traction(P, Nn, Vv, c, v, w, m, fr, law, lim)
    r = P - c
    tau = float((r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]).sum())
    return f.sum(axis=0), tau
