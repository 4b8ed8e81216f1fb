"""Constants of motion of a set of supports (paper eq. 18 and 23; 25/26; 28).

Rules
-----
- Everything that turns a support set and its wheel speeds into the coefficients of the
  lifted dynamics lives here: the V-independent geometry of a support set
  (:class:`SupportGeometry`, cached per set), the public :class:`ConstantsOfMotion`
  (array-frame attributes exactly as eq. 18 and 23 define them), and the packing of the
  named coefficients :class:`plant.dynamics.LiftedConstants` the integrator runs on
  (:class:`ViscousMap` for the viscous hot path, :attr:`ConstantsOfMotion.lifted` for
  every model).
- The paper's efficiency idea (§3.5): these are recomputed only when the supports or the
  wheel speeds change, never per integration stage.
- The per-cell sum of :mod:`plant.traction` is the reference these constants are tested
  against (tests/test_plant_traction.py).

Theory of operation
-------------------
While the set of supports is fixed, N is linear in X_cm (eq. 13,
``N^T = W M [1; X_cm]`` with ``M = B^T (B B^T)^-1``), so the net wrench is a low-order
polynomial in X_cm with coefficients that depend only on the support set and V:

- eq. 17/18 (viscous): ``f = k_s X_cm + f_o - mu W Xdot_cm`` with
  ``[f_o, k_s] = mu W V M`` (2 x 3); f does not depend on omega (eq. 16 -> 17);
- eq. 22/23: ``tau = tau_o + k_stau . X_cm - X_cm x (k_s X_cm + f_o)
  - mu omega (calX N^T - W |X_cm|^2)`` with ``[tau_o, k_stau] = mu W R M``,
  ``R_i = X_i x V_i`` and ``calX_i = |X_i|^2``. The damping ``calX N^T`` is itself
  linear in X_cm (``= W calX M [1; X_cm]``), so it is lifted as well;
  tau does not depend on Xdot_cm. (The sign of the ``X_cm x`` term follows eq. 19/22,
  see :mod:`plant.traction`.)

Coulomb (eq. 25/26): the same with V replaced by the sign matrix S of the slips and
no damping; the constants are valid while every wheel slides with the signs S (the
integrator steps Coulomb friction with stiction, :mod:`plant.stick_slip`, and reports
these constants for ``S = sign(V)``). No-slip (eq. 28):
``f = f_o^N - n b^N Xdot_cm + omega b^N J (sum X_i - n X_cm)`` with
``f_o^N = (K_m G/R_m) sum V_i``; the torque (not given in the paper) follows from the
same sums: ``tau = (K_m G/R_m) sum r_i x V_i - b^N (sum r_i) x Xdot_cm
- omega b^N sum |r_i|^2``.

The constants are computed in coordinates relative to an origin ``o`` near the supports
(the mean of their positions: conditioning on large arrays); :class:`ConstantsOfMotion`
also gives them in array coordinates (``k_s``, ``f_o``, ``k_stau``, ``tau_o``, the
damping terms), exactly as defined in eq. 18 and 23.
"""

from __future__ import annotations

import math

import numpy as np

from ._checks import cell_positions, number, vec2, velocities
from ._checks import weight as as_weight
from .dynamics import LiftedConstants, lifted_dynamics
from .normal_forces import support_matrix
from .traction import friction_coefficient, friction_model, motor_law

__all__ = ["ConstantsOfMotion", "SupportGeometry", "ViscousMap"]

_tuple_new = tuple.__new__


class SupportGeometry:
    """Everything about one set of carrying supports that does not depend on V.

    ``P`` (n, 2) the positions, ``origin`` the reference point ``o`` (default: their
    mean), ``Pc = P - o``, ``sum_P`` / ``sum_calX`` the sums of ``Pc`` and ``|Pc|^2``;
    for n >= 3, ``M = B^T (B B^T)^-1`` in those coordinates (eq. 13: ``N = W M [1; X - o]``)
    and ``calX_M = calX M`` (the lifted damping of eq. 23). Raises ``LinAlgError`` for
    colinear supports."""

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
            self.M = support_matrix(Pc)  # N = W M [1; X - o]   (eq. 13)
            self.calX_M = calX @ self.M  # calX N^T = W calX_M . [1; X - o]
        else:
            self.M = None
            self.calX_M = None

    def normal_forces(self, W: float, x, y) -> np.ndarray:
        """Eq. 13 on this support set (no lift-off check): ``W M [1; X - o]`` at CM (x, y)."""
        o = self.origin
        return W * (self.M @ np.array([1.0, x - o[0], y - o[1]]))


class ViscousMap:
    """The viscous constants of eq. 18 / 23 of one support set as one matrix product.

    ``ViscousMap(geom, c)`` with ``c = mu W``: ``A`` (2 n, 9) is such that
    ``V.reshape(-1) @ A = c [V^T M (2 rows of 3), R M (3)]`` with ``R_i = Pc_i x V_i``
    (positions relative to the origin), i.e. ``f_o, k_s`` (eq. 18) and ``tau_o, k_stau``
    (eq. 23) for the wheel speeds ``V`` (n, 2) of the carrying cells. Cached per support
    set, so new wheel speeds cost one (2 n) @ (2 n, 9) product (a closed-loop field
    changes them at every step). The sum runs over the rows in order (module
    :mod:`plant.drive`: every small product on the step path has one defined order)."""

    __slots__ = ("A", "c", "o_x", "o_y", "rot_0", "rot_x", "rot_y")

    def __init__(self, geom: SupportGeometry, c: float) -> None:
        M = geom.M
        Pc = geom.Pc
        n = len(M)
        A = np.zeros((2 * n, 9))
        A[0::2, 0:3] = M
        A[1::2, 3:6] = M
        A[0::2, 6:9] = -Pc[:, 1:2] * M  # R_i = Pc_x V_y - Pc_y V_x
        A[1::2, 6:9] = Pc[:, 0:1] * M
        A *= c
        self.A = A
        self.c = c
        self.rot_0, self.rot_x, self.rot_y = (c * geom.calX_M).tolist()
        self.o_x, self.o_y = geom.origin.tolist()

    def constants(self, V: np.ndarray) -> LiftedConstants:
        """The lifted constants for the wheel speeds ``V`` (n, 2) of the carrying cells
        (``ValueError`` if they are not finite)."""
        # the sum over the 2 n rows in row order (np.add.accumulate: a defined order, the
        # one the compiled kernel of plant.drive repeats; a BLAS product may fuse or block)
        g = np.add.accumulate(V.reshape(-1)[:, None] * self.A, axis=0)[-1].tolist()
        if not math.isfinite(math.fsum(g)):
            raise ValueError("V: wheel velocities must be finite")
        return self.lifted(g)

    def lifted(self, g: list) -> LiftedConstants:
        """The lifted constants from the nine sums ``g = V.reshape(-1) @ A`` (Python floats;
        :meth:`constants`, and :mod:`plant.drive` with the sums its kernel computed)."""
        c = self.c
        # LiftedConstants(...) without the NamedTuple's Python-level __new__ (closed-loop
        # fields call this at every step)
        return _tuple_new(LiftedConstants, (
            g[1], g[2], g[4], g[5], g[0], g[3], g[7], g[8], g[6],
            c, self.rot_0, self.rot_x, self.rot_y, -c,
            0.0, 0.0, 0.0, self.o_x, self.o_y,
        ))  # fmt: skip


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
    (``b^N (sum X_i - n X)``, eq. 28). ``lifted``: the same constants relative to the
    support origin (:class:`plant.dynamics.LiftedConstants`), which :meth:`wrench`
    evaluates. Valid as long as the set of supports (and for Coulomb the sign pattern)
    does not change.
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
        P = cell_positions(cells)
        fr = friction_model(friction)
        W = as_weight(weight)
        m = friction_coefficient(mu) if fr != "no-slip" else 0.0
        Vv = velocities(V, len(P))
        law = motor_law(motor) if fr == "no-slip" else None
        if fr != "no-slip" and len(P) < 3:
            raise ValueError("cells: at least 3 non-colinear supports are needed (eq. 12)")
        if signs is not None:
            signs = velocities(signs, len(P), "signs")
        if origin is not None:
            origin = vec2(origin, "origin")
        try:
            geom = SupportGeometry(P, origin)
        except np.linalg.LinAlgError:
            raise ValueError("cells: supports are colinear (B has rank < 3, eq. 12)") from None
        self._init(geom, Vv, W, m, fr, law, signs)

    @classmethod
    def from_geometry(cls, geom: SupportGeometry, V, W, mu, friction, law, signs=None):
        """The constants for a support set whose geometry is already built, without
        argument validation (the integrator's entry point): ``friction`` a name of
        ``FRICTION_MODELS``, ``law`` :func:`plant.traction.motor_law`'s pair (no-slip)."""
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
        e = np.asarray(e, float)
        L0 = np.asarray(L0, float)
        # the lifted (origin-relative) constants, evaluated by wrench() and the integrator
        self.lifted = LiftedConstants(
            *ks[0].tolist(),
            *ks[1].tolist(),
            *fo.tolist(),
            *kst.tolist(),
            float(tauo),
            float(bt),
            float(e0),
            *e.tolist(),
            float(e2),
            *L0.tolist(),
            float(L1),
            *o.tolist(),
        )
        # array-frame constants, as defined in eq. 18 and 23
        self.k_s = ks
        self.f_o = fo - ks @ o
        # tau_V(X) = tauo + kst.(X-o) - (X-o) x F(X) = tau_o + k_stau.X - X x F(X)
        F_o = self.f_o
        self.tau_o = tauo - float(kst @ o) + float(o[0] * F_o[1] - o[1] * F_o[0])
        self.k_stau = kst + o[0] * ks[1, :] - o[1] * ks[0, :]
        self.b_trans = float(bt)
        self.rot_damping = (
            float(e0 - e @ o + e2 * (o @ o)),
            e - 2.0 * e2 * o,
            float(e2),
        )
        self.lever = (L0 + L1 * o, float(L1))

    def __repr__(self) -> str:
        return (
            f"ConstantsOfMotion({self.friction}, n_supports={self.n_supports}, "
            f"k_s={self.k_s.tolist()}, f_o={self.f_o.tolist()}, "
            f"k_stau={self.k_stau.tolist()}, tau_o={self.tau_o:g})"
        )

    def normal_forces(self, cm) -> np.ndarray:
        """Eq. 13 on this support set (no lift-off check): ``W M [1; X_cm]``."""
        c = vec2(cm, "cm")
        return self.geometry.normal_forces(self.weight, c[0], c[1])

    def wrench(self, cm, vel, omega):
        """Net force (2,) and torque about the CM from the constants (eq. 18, 23, 28):
        :func:`plant.dynamics.lifted_dynamics` of :attr:`lifted`."""
        c = vec2(cm, "cm")
        v = vec2(vel, "vel")
        w = number(omega, "omega")
        fx, fy, tau = lifted_dynamics(self.lifted)(
            float(c[0]), float(c[1]), float(v[0]), float(v[1]), w
        )
        return np.array([fx, fy]), float(tau)
