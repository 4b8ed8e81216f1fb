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
  the slip along that axis: ``f_i = mu sign(V_i - u_i) N_i`` componentwise. (Eq. 24
  writes ``sign(V_i)``, which is the same under its full-sliding assumption.) Stiction
  is not modelled: ``sign(0) = 0``;
- no-slip, eq. 27: the wheels roll on the object and are back-driven; with reference
  speeds ``V_i`` (the commanded wheel speeds) each wheel pushes
  ``f_i = (K_m G / R_m) V_i - b^N u_i``, ``b^N = B_m + K_m^2/R_m + K_m G/R_m``, for every
  cell in contact (N_i > 0).

Net force ``f = sum f_i`` and torque about the CM ``tau = sum r_i x f_i``
(``a x b = a_x b_y - a_y b_x``): :func:`wrench`.

Constants of motion (the lifted path, :class:`ConstantsOfMotion`)
---------------------------------------------------------------
While the set of supports is fixed, N is linear in X_cm (eq. 13,
``N^T = W M [1; X_cm]`` with ``M = B^T (B B^T)^-1``), so the net wrench is a low-order
polynomial in X_cm with coefficients that depend only on the support set and V:

- eq. 17/18 (viscous): ``f = k_s X_cm + f_o - mu W Xdot_cm`` with
  ``[f_o, k_s] = mu W V M`` (2 x 3); f does not depend on omega (eq. 16 -> 17);
- eq. 22/23: ``tau = tau_o + k_stau . X_cm - X_cm x (k_s X_cm + f_o)
  - mu omega (calX N^T - W |X_cm|^2)`` with ``[tau_o, k_stau] = mu W R M``,
  ``R_i = X_i x V_i`` and ``calX_i = |X_i|^2``. The damping ``calX N^T`` is itself
  linear in X_cm (``= W calX M [1; X_cm]``), so it is lifted as well;
  tau does not depend on Xdot_cm.

Sign note: eq. 23 as printed has ``+ X_cm x (f_o + k_s X_cm)`` in its first line and
``- (f_o + k_s X_cm) x X_cm`` in its second; both equal ``+ X_cm x (...)``, which
contradicts eq. 22 (``- mu X_cm x V N^T``) and eq. 19 (torque ``(X_i - X_cm) x f_i``).
We implement eq. 19/22: ``- X_cm x (f_o + k_s X_cm)``; the per-cell reference sum
confirms it. Likewise eq. 28 prints the rotation term of the no-slip force as
``-omega b^N J (sum X_i - n X_cm)``; summing eq. 27 with the surface velocity of eq. 14
gives ``+omega b^N J (sum X_i - n X_cm)``, which is what we use.

Coulomb (eq. 25/26): the same with V replaced by the sign matrix S of the slips and
no damping; the constants are valid while S does not change. No-slip (eq. 28):
``f = f_o^N - n b^N Xdot_cm + omega b^N J (sum X_i - n X_cm)`` with
``f_o^N = (K_m G/R_m) sum V_i``; the torque (not given in the paper) follows from the
same sums: ``tau = (K_m G/R_m) sum r_i x V_i - b^N (sum r_i) x Xdot_cm
- omega b^N sum |r_i|^2``.

Internally the constants are computed in coordinates relative to an origin ``o`` near
the supports (conditioning on large arrays); the attributes ``k_s``, ``f_o``,
``k_stau``, ``tau_o`` and the damping terms are given in array coordinates, exactly as
defined in eq. 18 and 23.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import number, positive
from .normal_forces import _as_cells, _as_vec2, _as_weight, _support_matrix

__all__ = ["FRICTION_MODELS", "ConstantsOfMotion", "NoSlipMotor", "cell_forces", "wrench"]

FRICTION_MODELS = ("viscous", "coulomb", "no-slip")
_ALIASES = {"noslip": "no-slip", "no_slip": "no-slip"}


def _friction(friction) -> str:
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


def _motor_law(motor) -> tuple[float, float]:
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


def _mu(mu) -> float:
    return positive(mu, "mu")


def _check_vel(V, n: int, name: str = "V") -> np.ndarray:
    try:
        a = np.asarray(V, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be an (n, 2) array of velocities") from None
    if a.shape != (n, 2):
        raise ValueError(f"{name}: must have shape ({n}, 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite")
    return a


def _cell_forces_raw(P, N, V, cm, vel, omega, mu, friction, motor_law):
    r = P - cm
    u = np.empty_like(r)
    u[:, 0] = vel[0] - omega * r[:, 1]
    u[:, 1] = vel[1] + omega * r[:, 0]
    if friction == "viscous":
        return mu * (V - u) * N[:, None]
    if friction == "coulomb":
        return mu * np.sign(V - u) * N[:, None]
    kf, b = motor_law
    f = kf * V - b * u
    if N is not None:
        f[~(N > 0)] = 0.0
    return f


def _validate(cells, N, V, cm, vel, omega, mu, friction, motor):
    P = _as_cells(cells)
    n = len(P)
    fr = _friction(friction)
    if N is None:
        if fr != "no-slip":
            raise ValueError("N: normal forces are required for the sliding friction models")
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
    Vv = _check_vel(V, n)
    c = _as_vec2(cm, "cm")
    v = _as_vec2(vel, "vel")
    w = number(omega, "omega")
    m = _mu(mu) if fr != "no-slip" else 0.0
    law = _motor_law(motor) if fr == "no-slip" else None
    return P, Nn, Vv, c, v, w, m, fr, law


def cell_forces(cells, N, V, cm, vel, omega, mu, friction="viscous", motor=None) -> np.ndarray:
    """Traction each cell applies to the object, (n, 2) newtons (eq. 14 / 24 / 27).

    Parameters
    ----------
    cells : (n, 2) support positions; N : (n,) normal forces (eq. 13; may be None for
        no-slip, meaning all cells in contact); V : (n, 2) wheel surface velocities
        (no-slip: reference speeds r_i of eq. 27); cm : (2,) CM position;
        vel : (2,) CM velocity; omega : rotation speed (rad/s, CCW); mu : friction
        coefficient (s/m for viscous, dimensionless for Coulomb; unused for no-slip);
        friction : "viscous" | "coulomb" | "no-slip"; motor : motor constants
        (:class:`NoSlipMotor`) for no-slip.

    The reaction on the wheels is the negative of this.
    """
    args = _validate(cells, N, V, cm, vel, omega, mu, friction, motor)
    return _cell_forces_raw(*args)


def wrench(cells, N, V, cm, vel, omega, mu, friction="viscous", motor=None):
    """Net force (2,) and torque about the CM of all cells: the per-cell reference sum.

    ``f = sum_i f_i``, ``tau = sum_i (X_i - X_cm) x f_i`` with ``f_i`` of
    :func:`cell_forces` (eq. 14 / 24 / 27; eq. 16 and 21 before simplification).
    """
    P, Nn, Vv, c, v, w, m, fr, law = _validate(cells, N, V, cm, vel, omega, mu, friction, motor)
    f = _cell_forces_raw(P, Nn, Vv, c, v, w, m, fr, law)
    r = P - c
    tau = float((r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]).sum())
    return f.sum(axis=0), tau


class _SupportGeometry:
    """Everything about one support set that does not depend on V (cached per set)."""

    __slots__ = ("M", "P", "Pc", "calX_M", "n", "origin", "sum_P", "sum_calX")

    def __init__(self, cells: np.ndarray, origin=None) -> None:
        P = np.asarray(cells, dtype=float)
        self.P = P
        self.n = len(P)
        o = P.mean(axis=0) if origin is None else np.asarray(origin, dtype=float)
        self.origin = o
        Pc = P - o
        self.Pc = Pc
        calX = (Pc**2).sum(axis=1)
        self.sum_P = Pc.sum(axis=0)
        self.sum_calX = float(calX.sum())
        if self.n >= 3:
            self.M = _support_matrix(Pc)  # N = W M [1; X - o]   (eq. 13)
            self.calX_M = calX @ self.M  # calX N^T = W calX_M . [1; X - o]
        else:
            self.M = None
            self.calX_M = None


class ConstantsOfMotion:
    """Constants of motion for one set of supports (eq. 18 and 23; 25/26; 28).

    ``ConstantsOfMotion(cells, V, weight, mu, friction="viscous", motor=None,
    signs=None, origin=None)``: ``cells`` (n, 2) are the supports that carry the object
    (after lift-off), ``V`` (n, 2) their wheel velocities (no-slip: reference speeds).
    For Coulomb friction ``signs`` (n, 2) is the sign matrix S of the slips, default
    ``sign(V)`` (the full-sliding assumption of eq. 24).

    Attributes (array coordinates, paper's definitions): ``k_s`` (2, 2), ``f_o`` (2,),
    ``k_stau`` (2,), ``tau_o``; translational damping ``b_trans`` (``mu W`` for viscous,
    eq. 18; ``n b^N`` no-slip; 0 Coulomb); rotational damping
    ``c_rot(X) = rot_damping[0] + rot_damping[1] . X + rot_damping[2] |X|^2``
    (viscous: ``mu (calX N^T - W |X|^2)`` of eq. 23 with ``calX N^T`` lifted to
    ``W calX M [1; X]``); the no-slip lever ``L(X) = lever[0] - lever[1] X``
    (``b^N (sum X_i - n X)``, eq. 28). Valid as long as the set of supports (and for
    Coulomb the sign pattern) does not change.
    """

    def __init__(
        self,
        cells,
        V,
        weight,
        mu,
        friction="viscous",
        motor=None,
        signs=None,
        origin=None,
    ) -> None:
        P = _as_cells(cells)
        fr = _friction(friction)
        W = _as_weight(weight)
        m = _mu(mu) if fr != "no-slip" else 0.0
        Vv = _check_vel(V, len(P))
        law = _motor_law(motor) if fr == "no-slip" else None
        if fr != "no-slip" and len(P) < 3:
            raise ValueError("cells: at least 3 non-colinear supports are needed (eq. 12)")
        if signs is not None:
            signs = _check_vel(signs, len(P), "signs")
        if origin is not None:
            origin = _as_vec2(origin, "origin")
        try:
            geom = _SupportGeometry(P, origin)
        except np.linalg.LinAlgError:
            raise ValueError("cells: supports are colinear (B has rank < 3, eq. 12)") from None
        self._init(geom, Vv, W, m, fr, law, signs)

    @classmethod
    def _from_geometry(cls, geom, V, W, mu, friction, law, signs=None):
        self = cls.__new__(cls)
        self._init(geom, V, W, mu, friction, law, signs)
        return self

    def _init(self, geom, V, W, mu, friction, law, signs):
        self.friction = friction
        self.weight = W
        self.mu = mu
        self.geometry = geom
        self.n_supports = geom.n
        o = geom.origin
        Pc = geom.Pc
        if friction == "no-slip":
            kf, b = law
            ks = np.zeros((2, 2))
            fo = kf * V.sum(axis=0)
            R = Pc[:, 0] * V[:, 1] - Pc[:, 1] * V[:, 0]
            kst = np.zeros(2)
            tauo = kf * float(R.sum())
            bt = geom.n * b
            e0, e, e2 = b * geom.sum_calX, -2.0 * b * geom.sum_P, b * geom.n
            L0, L1 = b * geom.sum_P, b * geom.n
            self.signs = None
        else:
            if friction == "coulomb":
                S = np.sign(V) if signs is None else np.asarray(signs, dtype=float)
                self.signs = S
                Veff, damped = S, False
            else:
                self.signs = None
                Veff, damped = V, True
            c = mu * W
            G = Veff.T @ geom.M  # (2, 3)
            fo = c * G[:, 0]
            ks = c * G[:, 1:]
            R = Pc[:, 0] * Veff[:, 1] - Pc[:, 1] * Veff[:, 0]
            h = R @ geom.M
            tauo = c * float(h[0])
            kst = c * h[1:]
            if damped:
                bt = c
                e0, e, e2 = c * float(geom.calX_M[0]), c * geom.calX_M[1:], -c
            else:
                bt, e0, e, e2 = 0.0, 0.0, np.zeros(2), 0.0
            L0, L1 = np.zeros(2), 0.0
        # local (origin-relative) coefficients, used by wrench()
        self._local = (ks, fo, kst, tauo, bt, e0, np.asarray(e, float), e2, L0, L1)
        self._o = o
        # array-frame constants, as defined in eq. 18 and 23
        self.k_s = ks
        self.f_o = fo - ks @ o
        # tau_V(X) = tauo + kst.(X-o) - (X-o) x F(X) = tau_o + k_stau.X - X x F(X)
        F_o = self.f_o
        self.tau_o = tauo - float(kst @ o) + float(o[0] * F_o[1] - o[1] * F_o[0])
        self.k_stau = kst + o[0] * ks[1, :] - o[1] * ks[0, :]
        self.b_trans = float(bt)
        e = np.asarray(e, float)
        self.rot_damping = (
            float(e0 - e @ o + e2 * (o @ o)),
            e - 2.0 * e2 * o,
            float(e2),
        )
        self.lever = (np.asarray(L0, float) + L1 * o, float(L1))

    def __repr__(self) -> str:
        return (
            f"ConstantsOfMotion({self.friction}, n_supports={self.n_supports}, "
            f"k_s={self.k_s.tolist()}, f_o={self.f_o.tolist()}, "
            f"k_stau={self.k_stau.tolist()}, tau_o={self.tau_o:g})"
        )

    def normal_forces(self, cm) -> np.ndarray:
        """Eq. 13 on this support set (no lift-off check): ``W M [1; X_cm]``."""
        c = _as_vec2(cm, "cm") - self._o
        return self.weight * (self.geometry.M @ np.array([1.0, c[0], c[1]]))

    def wrench(self, cm, vel, omega):
        """Net force (2,) and torque about the CM from the constants (eq. 18, 23)."""
        c = _as_vec2(cm, "cm")
        v = _as_vec2(vel, "vel")
        w = number(omega, "omega")
        ks, fo, kst, tauo, bt, e0, e, e2, L0, L1 = self._local
        X = c - self._o
        F = ks @ X + fo
        Lx, Ly = L0 - L1 * X
        f = F - bt * v + w * np.array([Ly, -Lx])
        tau = (
            tauo
            + float(kst @ X)
            - float(X[0] * F[1] - X[1] * F[0])
            - (Lx * v[1] - Ly * v[0])
            - w * (e0 + float(e @ X) + e2 * float(X @ X))
        )
        return f, float(tau)

    def wrench_paper(self, cm, vel, omega):
        """The same wrench from the array-frame attributes, literally eq. 18 and 23."""
        X = _as_vec2(cm, "cm")
        v = _as_vec2(vel, "vel")
        w = number(omega, "omega")
        F = self.k_s @ X + self.f_o
        L = self.lever[0] - self.lever[1] * X
        f = F - self.b_trans * v + w * np.array([L[1], -L[0]])
        e0, e, e2 = self.rot_damping
        tau = (
            self.tau_o
            + float(self.k_stau @ X)
            - float(X[0] * F[1] - X[1] * F[0])
            - float(L[0] * v[1] - L[1] * v[0])
            - w * (e0 + float(e @ X) + e2 * float(X @ X))
        )
        return f, float(tau)
