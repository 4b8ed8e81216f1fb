"""The traction limit: no wheel pushes harder than mu_s N_i along its axis (dry roller contact).

Rules
-----
- Everything that decides whether a step reached the traction limit, and the dynamics it
  takes when it did, lives here: :func:`saturates` (the test on the four RK4 stages of a
  step), :func:`limited_dynamics` (the per-cell right-hand side with every wheel's force
  clipped to ``[-mu_s N_i, mu_s N_i]``), and :func:`limited_step`, the one-step map of a
  model with a limit (:func:`plant.dynamics.step_map`'s RK4, checked).
- Off by default (``traction_limit = None``): the paper's models have no limit. With a
  limit, a step whose four RK4 stages stay below it is the ordinary step, bit for bit
  (the fast path of the lifted constants); only a step that reaches it is integrated again
  with the clipped per-cell law. The per-cell reference (:func:`plant.traction.traction`
  with ``limit``) is what the clipped law evaluates.
- The limit applies per wheel and per support share: a cell's x wheel and its y wheel are
  each limited by ``mu_s N_i`` (the normal force of eq. 13 on that cell), as Coulomb's law
  of eq. 24 limits each axis by ``mu N_i``. Coulomb friction has its own limit (mu) and
  takes none.

Theory of operation
-------------------
The paper explains the viscous behaviour by the rollers' bumpiness (§2.5.1), but the
contact is dry: a wheel cannot push harder than its friction limit. The viscous force
``mu N_i (V - u)`` reaches ``mu_s N_i`` when the slip reaches ``mu_s / mu`` (whatever
N_i); the no-slip force ``(K_m G / R_m) V - b^N u`` (eq. 27) when it exceeds ``mu_s N_i``,
and then the wheel slips: with an inertia-free motor (the algebraic eq. 27) the wheel runs
at the speed where its force balances the friction, ``f = mu_s N_i sign(...)``. Both are
the same clip of a law that is linear in the state, so the limited dynamics are
continuous (Lipschitz) and RK4 integrates them; their stiffness is at most that of the
unlimited law. A stalled object (at rest under wheels that would push harder) feels
exactly ``mu_s W`` along a saturated axis.
"""

from __future__ import annotations

import math

import numpy as np

from .dynamics import Dynamics, rk4

__all__ = ["LimitedStep", "TractionLimit", "limited_dynamics", "limited_step", "saturates"]


class TractionLimit:
    """The limit ``mu_s`` and the law it clips: ``friction`` (``"viscous"`` or
    ``"no-slip"``), ``mu`` (viscous, s/m) and ``law`` (no-slip: ``(K_m G / R_m, b^N)``)."""

    __slots__ = ("friction", "law", "mu", "mu_s")

    def __init__(self, mu_s: float, friction: str, mu: float, law) -> None:
        self.mu_s = mu_s
        self.friction = friction
        self.mu = mu
        self.law = law


class LimitedStep:
    """The right-hand-side slot of a model with a traction limit on one support set:
    ``fast`` (the lifted dynamics, :func:`plant.dynamics.lifted_dynamics`), the support
    geometry ``geom``, the wheel speeds ``V_A``, the weight ``W``, ``inv_m``, ``inv_J`` and
    the :class:`TractionLimit`. ``exact`` builds the clipped dynamics on first use."""

    __slots__ = ("V_A", "W", "_exact", "fast", "geom", "inv_J", "inv_m", "limit", "vmax")

    def __init__(self, fast: Dynamics, geom, V_A, W, inv_m, inv_J, limit: TractionLimit):
        self.fast = fast
        self.geom = geom
        self.V_A = V_A
        self.W = W
        self.inv_m = inv_m
        self.inv_J = inv_J
        self.limit = limit
        self.vmax = float(np.abs(V_A).max()) if V_A.size else 0.0
        self._exact = None

    def exact(self) -> Dynamics:
        """The clipped per-cell right-hand side (:func:`limited_dynamics`)."""
        if self._exact is None:
            self._exact = limited_dynamics(
                self.geom, self.V_A, self.W, self.inv_m, self.inv_J, self.limit
            )
        return self._exact


def limited_step(s: tuple, h: float, ls: LimitedStep) -> tuple[tuple, tuple]:
    """One RK4 step of length h: the ordinary one if none of its four stages reaches the
    limit (then bit for bit the unlimited step), else RK4 on the clipped dynamics."""
    new, st = rk4(s, h, ls.fast)
    if not saturates(ls.geom, ls.V_A, ls.W, ls.limit, st, ls.vmax):
        return new, st
    return rk4(s, h, ls.exact())


def saturates(geom, V_A: np.ndarray, W: float, limit: TractionLimit, stages, vmax=None) -> bool:
    """Does any wheel of the support set ``geom`` reach the limit at any of the four RK4
    stages ``stages`` (:func:`plant.dynamics.rk4`'s 20 values)? Decided in plain floats
    when a bound on the slips settles it (viscous), else per cell."""
    o = geom.origin
    if limit.friction == "viscous":
        if vmax is None:
            vmax = float(np.abs(V_A).max())
        r0 = math.sqrt(float((geom.Pc * geom.Pc).sum(axis=1).max()))
        worst = 0.0
        for j in range(0, 20, 5):
            x, y, vx, vy, w = stages[j : j + 5]
            reach = r0 + math.hypot(x - o[0], y - o[1])
            worst = max(worst, max(abs(vx), abs(vy)) + abs(w) * reach)
        if limit.mu * (vmax + worst) < limit.mu_s * (1.0 - 1e-12):
            return False
    S = np.asarray(stages, dtype=float).reshape(4, 5)
    x, y, vx, vy, w = S.T
    P = geom.P
    rx = P[:, 0:1] - x  # (n, 4)
    ry = P[:, 1:2] - y
    ux = vx - w * ry
    uy = vy + w * rx
    Vx = V_A[:, 0:1]
    Vy = V_A[:, 1:2]
    if limit.friction == "viscous":
        cap = limit.mu_s / limit.mu
        return bool((np.abs(Vx - ux) > cap).any() or (np.abs(Vy - uy) > cap).any())
    kf, b = limit.law
    Z = np.stack([np.ones(4), x - o[0], y - o[1]])
    cap = limit.mu_s * W * np.maximum(geom.M @ Z, 0.0)  # mu_s N_i at each stage
    return bool((np.abs(kf * Vx - b * ux) > cap).any() or (np.abs(kf * Vy - b * uy) > cap).any())


def limited_dynamics(geom, V_A, W, inv_m, inv_J, limit: TractionLimit) -> Dynamics:
    """The right-hand side on the fixed support set ``geom`` with every wheel's force of
    the law (viscous eq. 14, no-slip eq. 27) clipped to ``[-mu_s N_i, mu_s N_i]``
    (:func:`plant.traction.traction` with ``limit``, per cell)."""
    P, M, o = geom.P, geom.M, geom.origin
    mu, mu_s = limit.mu, limit.mu_s
    viscous = limit.friction == "viscous"
    kf, b = limit.law if not viscous else (0.0, 0.0)
    Vx = V_A[:, 0]
    Vy = V_A[:, 1]

    def acc(x, y, vx, vy, w):
        N = W * np.maximum(M @ np.array([1.0, x - o[0], y - o[1]]), 0.0)
        rx = P[:, 0] - x
        ry = P[:, 1] - y
        ux = vx - w * ry
        uy = vy + w * rx
        if viscous:
            fx = mu * N * (Vx - ux)
            fy = mu * N * (Vy - uy)
        else:
            fx = kf * Vx - b * ux
            fy = kf * Vy - b * uy
        cap = mu_s * N
        np.clip(fx, -cap, cap, out=fx)
        np.clip(fy, -cap, cap, out=fy)
        return (
            float(fx.sum()) * inv_m,
            float(fy.sum()) * inv_m,
            float(rx @ fy - ry @ fx) * inv_J,
        )

    return acc
