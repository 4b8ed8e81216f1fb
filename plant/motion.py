"""The integrator: objects moving on the array (paper §2 dynamics, §3.5 simulator).

Theory of operation
-------------------
Each object has the state ``(x, y, theta, vx, vy, omega)`` of its CM and obeys

    m Xddot_cm = f(X_cm, Xdot_cm, omega),    J omegadot = tau(X_cm, Xdot_cm, omega)

with the net force and torque of :mod:`plant.traction`. While the set of supports does
not change, f and tau are the low-order polynomials of eq. 18 and 23 whose coefficients
are the constants of motion; they do not depend on theta. As in the paper's simulator
(§3.5 pseudocode, "Check for Change of Supports and Recalculation", Fig. 14) the
constants are recomputed only when the supports change; each step does only the
integration and the support check.

One step of length dt for one object:

1. integrate with fixed-step classical RK4 on the lifted right-hand side (pure float
   arithmetic: a few hundred flops, no per-cell work);
2. find the cells under the object at the new pose (:func:`plant.supports`: a
   bucket-grid lookup, independent of array size) and check, with the cached
   ``B_G (B_A B_A^T)^-1`` (one (n, 3) @ (3,) product), that the supports that carry
   load still have N_i >= 0 and that no lifted cell is pressed by the plane of the
   object's bottom again (eq. 7);
3. if anything changed, the switching time inside the step is located (to
   ``dt * 2^-30``, see "Switch location"), the object is advanced to it, the normal
   forces are re-solved with lift-off (:func:`plant.normal_forces`), the constants
   recomputed and the rest of the step integrated (several switches per step are
   handled in turn).

Switch location (:meth:`Plant._locate_switch`). The state at time t inside the step is
the RK4 step of length t from the step start (the same map a whole step uses). The
items that flip over the step -- cells that enter or leave the outline, cells whose
lift-off slack goes negative -- each have a smooth crossing function: the signed
distance-like value of the cell to the (tolerance-grown) outline,
:meth:`plant.supports._Outline.crossing`, and the linear lift-off slack
``sgn_i Q_i.[1, X - o] + 1e-12``. The first root of their minimum is found by a
safeguarded Illinois iteration (regula falsi with halving of a stuck end; a bisection
step whenever two iterations fail to halve the bracket; trial points kept
``dt 2^-31`` inside the bracket so it closes): typically 5-7 RK4 evaluations per
switch instead of 30 bisection steps, each evaluating only those few items in plain
floats. The result is then checked with the full rule (every candidate cell and the
slack of every support); if the check fails -- an item that flips and flips back
inside the step, a start state that is not consistent -- the step is bisected on the
full rule as before. tests/test_plant_switch.py compares the located times with an
independent 60-halving bisection (public API: plant.supports, eq. 13, RK4 on
ConstantsOfMotion.wrench): they agree to within ``dt 2^-30``.

Supports switch discontinuously (a cell entering under the edge takes load at once),
so locating the switch keeps the scheme's accuracy at the switches instead of
degrading it to first order. Everything that depends only on the support set
(``B``, ``(B B^T)^-1``, ``calX M``) is cached per set, so a closed-loop field that
changes V at every step only costs two (2 x n) @ (n x 3) products per step.

Integration error. Between switches the scheme is classical RK4 (global error
O(dt^4)); switches are located to dt * 2^-30. Measured at dt = 1e-3 s, mu = 5 s/m
(tests/test_plant_motion.py): against ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-13,
atol 1e-15) on the per-cell right-hand side (supports + normal forces with lift-off +
per-cell traction at every evaluation), over 1.5 s with support changes and lift-off,
the largest deviation is 1e-11 m in position, 1.4e-11 rad in angle, 5e-10 m/s and
3e-10 rad/s (the test asserts < 1e-9 m, < 1e-8 rad, < 1e-8 m/s, < 1e-7 rad/s; the
reference itself is limited by its stepping across the switches). Against the closed
form of the uniform field (time constant m / (mu W) = 20 ms, i.e. dt / tau = 0.05)
the velocity error is below 2e-8 of the wheel speed and the position error below
1e-10 m; on the elliptic field (mass-spring-damper) below 5e-9 m.

When a cell sits on the edge of the object and the dynamics push it alternately on
and off (a sliding mode along a support boundary), locating every switch would be
Zeno. On such a ping-pong (A -> B -> A within a step) the object is integrated for
the next 50 steps the paper's way (§3.5: a whole step, then the support check), which
is first order at those switches.

Lift-off at the boundary. The switch location stops with a cell within ``_CHECK_TOL``
(1e-12 W) of lift-off; the normal-force solver (:mod:`plant.normal_forces`) accepts a
cell within ``LIFTOFF_TOL`` (1e-13 W) of the boundary on either side, so the set it
returns is always consistent for the check here, also when a whole lattice row reaches
the boundary at the same instant (a lattice-aligned box).

Fast multi-step (:meth:`Plant.advance`, used by :func:`simulate` for constant fields).
With V constant and the supports fixed, the viscous translation (eq. 18) is linear and
autonomous, so one RK4 step is an affine map ``z -> Phi z`` of
``z = (X - o, Xdot, 1)``; its powers are kept per support set and the stage states
are fixed linear maps of z. The rotation (eq. 23) is linear in omega with
coefficients that depend on the stage positions only, so the RK4 step of omega is
``omega' = alpha_k omega + beta_k`` and of theta ``theta' = theta + gamma_k omega +
delta_k``; the stage torques and dampings that make up alpha..delta are quadratic
forms in z, all eight evaluated by one (8 x 15) @ (15 x m) product with the
monomials of z, and the recurrence is solved by cumulative products and sums. This
is the same RK4 map as :meth:`Plant.step`, evaluated in bulk: the two agree to
rounding (measured < 1e-13 m, < 1e-11 rad/s over 8-20 s runs with switches;
tests/test_plant_advance.py asserts 1e-12 and 1e-10). The support checks at the step
ends use per-cell certificates (:meth:`Plant._first_unsafe`): a cell's lift-off
slack is linear in X_cm, so only the cells whose slack could reach zero over the run
are evaluated; a cell's boundary status cannot change while its object-frame
displacement bound ``|dX| + r_c |dtheta|`` stays below its distance to the flip at
the anchor pose, and cells outside the anchor's box grown by half a spacing stay out
while ``|dX| + (rho + margin) |dtheta| < 0.99 margin`` (then the anchor moves). The
boundary rule is evaluated, in bulk, only for the few cells and poses these leave
open (convex outlines: only the edges that can decide, with the edge normals turned
to the world frame once per pose). The first step at which anything changes is done
by the single-step path (switch location, lift-off, sliding mode, stop), exactly as
:meth:`Plant.step` does it. Coulomb and no-slip friction are stepped one step at a
time. Call :meth:`Plant.advance` with long runs of steps: every call starts a new
vectorised run (the first one 512 steps, doubling up to 8192).

Cell forces (:attr:`Plant.cell_forces`, the load on the wheels of a full emulation, read
after every step). They are computed lazily from the substeps of the last step. For the
viscous model the RK4-weighted mean of each carrying cell's traction ``mu N_i (V_i - u_i)``
(eq. 13-14) over a substep needs only twelve stage moments of the object's state, so it is
one (n_A, 3) @ (3, 4) product instead of four per-cell evaluations
(:func:`_rk4_moments`); it agrees with the per-cell evaluation at the RK4 stages to
rounding (4e-16 N measured; tests/test_run_hardware.py checks it against an RK4 built from
the public ``plant.cell_forces`` / ``plant.normal_forces`` to 1e-12, and
``sum_i F_i == m dv/dt`` across support switches). Coulomb and no-slip use the stages.
The viscous coefficients of eq. 18 / 23 for new wheel speeds are one (2 n_A) @ (2 n_A, 9)
product with a matrix cached per support set.

Stability: RK4 needs ``lambda dt < 2.78`` on the damping rate
``lambda = max(mu g, mu W rho^2 / J)`` (rho: largest CM-to-vertex distance); Plant
raises ``ValueError`` naming ``dt`` if ``lambda dt > 2.5``. For no-slip friction the rate
is ``n b^N / m``; keep ``n b^N dt / m`` well below 2.78.

Objects do not interact (no collisions). An object stops (``status`` becomes
``"left_array"`` or ``"tipped_off"``, ``stop_reason`` says why, ``stop_time`` when) when
its supports cannot carry it: ``"left_array"`` if no cell is under it or its CM is
outside (or at the edge of) the convex hull of the array, ``"tipped_off"`` otherwise (fewer than 3
supports, colinear supports, CM outside their convex hull). Its state then stays frozen
at the switching instant.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .layout import ArrayLayout
from .normal_forces import TipOffError, _solve_normal_forces
from .shapes import GRAVITY, RigidObject
from .supports import SUPPORT_TOL, _outline, _supports_xyt
from .traction import (
    ConstantsOfMotion,
    NoSlipMotor,
    _friction,
    _motor_law,
    _mu,
    _SupportGeometry,
)

__all__ = ["Plant", "Trajectory", "simulate"]

_CHECK_TOL = 1e-12  # per unit weight: slack of the lift-off / re-engagement check
_BISECT_ITERS = 30  # fallback switch bisection: to h 2^-30
_SWITCH_TOL = 2.0**-30  # switch times are located to dt * 2^-30
_LOCATE_MAX_ITERS = 64
_MAX_SWITCHES_PER_STEP = 16
_CHATTER_STEPS = 50  # steps of §3.5-style stepping after a ping-pong between two sets
_CACHE_MAX = 4096
_ADV_CHUNK_MIN = 512  # advance(): first vectorised run of steps after a possible switch
_ADV_CHUNK_MAX = 8192  # advance(): longest vectorised run
_MAP_BLOCK = 512  # advance(): powers of the one-step map kept per support set
_SCAN_BLOCK = 256  # block of the omega recurrence scan (0.27^256 ~ 1e-146: no underflow)


class _SupportSet:
    """One support configuration: cells under the object and those carrying load."""

    __slots__ = ("Q", "active", "active_mask", "geom", "perp", "qnorm", "sgn", "slope", "under")
    __slots__ += ("vmap",)

    def __init__(self, P_under: np.ndarray, under: np.ndarray, mask: np.ndarray) -> None:
        self.under = under
        self.active_mask = mask
        self.active = under[mask]
        P_A = P_under[mask]
        self.geom = _SupportGeometry(P_A)
        o = self.geom.origin
        Pc = self.geom.Pc
        # (P_y - o_y, -(P_x - o_x)) of each carrying cell: the lever of omega in its traction
        self.perp = np.stack([Pc[:, 1], -Pc[:, 0]], axis=1) if Pc is not None else None
        self.vmap = None  # (c, matrix, calX terms): viscous coefficients, see _set_velocities
        Bt = np.empty((len(under), 3))
        Bt[:, 0] = 1.0
        Bt[:, 1:] = P_under - o
        BA = Bt[mask]
        H = BA.T @ BA
        # Q @ [1, X - o] = N_i / W on carrying cells, would-be compression on lifted ones
        self.Q = np.linalg.solve(H, Bt.T).T

        self.qnorm = float(np.hypot(self.Q[:, 1], self.Q[:, 2]).max())
        # per-cell lift-off slack sgn_i * (Q_i . [1, X - o]) + tol is linear in X, with
        # slope |Q_i[1:]| (advance(): per-cell certificates; switch location)
        self.sgn = np.where(mask, 1.0, -1.0)
        self.slope = np.hypot(self.Q[:, 1], self.Q[:, 2])

    def slack(self, x: float, y: float) -> float:
        """How far the lift-off / re-engagement conditions are from switching (>= 0 iff
        consistent): min over cells of N_i/W + tol (carrying) and tol - compression/W
        (lifted). Changes by at most ``qnorm * |dX|`` when the CM moves by dX."""
        o = self.geom.origin
        vals = self.Q @ np.array([1.0, x - o[0], y - o[1]])
        m = self.active_mask
        s = float(vals[m].min()) + _CHECK_TOL
        if not m.all():
            s = min(s, _CHECK_TOL - float(vals[~m].max()))
        return s


class _Anchor:
    """A full evaluation of the boundary rule at one pose, with clearance certificates.

    ``cand``: cells in the outline's bounding box grown by ``margin``; ``status``: the
    rule for each; ``kappa``: distance each can move relative to the object without
    flipping (``|v| - SUPPORT_TOL`` of :meth:`_Outline.crossing`); ``r``: its distance
    from the CM. ``clear``: one clearance for all cells (the step path's certificate,
    used with ``|dx| + |dy| + reach |dtheta|``); ``far_r``, ``far_lim``: the certificate
    for the cells outside the box (see :meth:`Plant._first_unsafe`)."""

    __slots__ = ("P", "clear", "far_lim", "far_r", "kappa", "r", "rmax", "sd", "status", "th")
    __slots__ += ("same", "under", "x", "y")

    def __init__(self, layout, b, x: float, y: float, th: float, margin: float) -> None:
        ol = b.outline
        ct, st = math.cos(th), math.sin(th)
        d = ol.a - ol.cm
        wx = ct * d[:, 0] - st * d[:, 1] + x
        wy = st * d[:, 0] + ct * d[:, 1] + y
        cand = layout.cells_in_box(
            wx.min() - margin, wy.min() - margin, wx.max() + margin, wy.max() + margin
        )
        self.x, self.y, self.th = x, y, th
        P = layout.positions[cand]
        self.P = P
        px = P[:, 0] - x
        py = P[:, 1] - y
        q = np.empty((cand.size, 2))
        q[:, 0] = ct * px + st * py + ol.cm[0]
        q[:, 1] = -st * px + ct * py + ol.cm[1]
        if cand.size:
            status, v = ol.crossing(q)
        else:
            status, v = np.zeros(0, dtype=bool), np.zeros(0)
        # signed edge distances (convex outlines: the rule is min_e sd + tol >= 0)
        self.sd = q @ ol.nrm.T - ol.offsets if ol.convex else None
        self.status = status
        self.under = cand[status]
        self.kappa = np.abs(v) - SUPPORT_TOL
        self.r = np.hypot(px, py)
        self.rmax = float(self.r.max()) if cand.size else 0.0
        self.far_lim = 0.99 * margin
        self.clear = min(float(self.kappa.min()) if cand.size else np.inf, self.far_lim)
        self.far_r = b.rho + margin
        self.same = None  # the support set whose `under` was found equal to ours


class _SwitchFrame:
    """The support rule restricted to the states inside one step (switch location).

    The candidate cells are found once, in the box swept by the outline between s0
    and s1 grown by twice the step's displacement bound; :meth:`changed` then tests
    only those (same boundary rule, same lift-off slack as :meth:`Plant._changed`)."""

    __slots__ = ("P", "b", "cand", "ol", "sset")

    def __init__(self, plant, b, s0, s1) -> None:
        ol = b.outline
        dx = abs(s1[0] - s0[0]) + abs(s1[1] - s0[1]) + b.reach * abs(s1[2] - s0[2])
        grow = 2.0 * dx + SUPPORT_TOL + 1e-9 * plant.layout.spacing
        d = ol.a - ol.cm
        xs, ys = [], []
        for s in (s0, s1):
            ct, st = math.cos(s[2]), math.sin(s[2])
            xs.append(ct * d[:, 0] - st * d[:, 1] + s[0])
            ys.append(st * d[:, 0] + ct * d[:, 1] + s[1])
        wx = np.concatenate(xs)
        wy = np.concatenate(ys)
        self.cand = plant.layout.cells_in_box(
            wx.min() - grow, wy.min() - grow, wx.max() + grow, wy.max() + grow
        )
        self.P = plant.layout.positions[self.cand]
        self.ol = ol
        self.b = b
        self.sset = b.sset

    def _q(self, s, P) -> np.ndarray:
        ct, st = np.cos(s[2]), np.sin(s[2])  # as plant.supports computes it
        px = P[:, 0] - s[0]
        py = P[:, 1] - s[1]
        q = np.empty((len(P), 2))
        q[:, 0] = ct * px + st * py + self.ol.cm[0]
        q[:, 1] = -st * px + ct * py + self.ol.cm[1]
        return q

    def status(self, s) -> np.ndarray:
        return self.ol.inside(self._q(s, self.P))

    def changed(self, s) -> bool:
        under = self.cand[self.status(s)]
        if not np.array_equal(under, self.sset.under):
            return True
        return self.sset.slack(s[0], s[1]) < 0.0

    def _sigma(self, s, rows=slice(None)) -> np.ndarray:
        ss = self.sset
        o = ss.geom.origin
        Q = ss.Q[rows]
        return ss.sgn[rows] * (Q[:, 0] + Q[:, 1] * (s[0] - o[0]) + Q[:, 2] * (s[1] - o[1])) + (
            _CHECK_TOL
        )

    def items(self, s0, s1):
        """The crossing function ``G(s) = min_i g_i(s)`` of the items that flip between
        s0 and s1 (``g_i < 0`` iff item i has flipped), or None if there are none or
        the start is not consistent (then the caller bisects on the full rule)."""
        n = len(self.P)
        st = self.ol.inside(np.concatenate([self._q(s0, self.P), self._q(s1, self.P)]))
        st0 = st[:n]
        if not np.array_equal(self.cand[st0], self.sset.under):
            return None
        ss = self.sset
        o = ss.geom.origin
        d = np.array([[1.0, 1.0], [s0[0] - o[0], s1[0] - o[0]], [s0[1] - o[1], s1[1] - o[1]]])
        sig = ss.sgn[:, None] * (ss.Q @ d) + _CHECK_TOL  # (n_under, 2): at s0, s1
        if (sig[:, 0] < 0.0).any():
            return None
        geo = np.flatnonzero(st0 != st[n:])
        lift = np.flatnonzero(sig[:, 1] < 0.0)
        if geo.size == 0 and lift.size == 0:
            return None
        Pg = self.P[geo]
        ref = st0[geo]
        ol = self.ol
        if ol.convex:
            return self._items_float(Pg, ref, lift)

        def G(s) -> float:
            g = np.inf
            if geo.size:
                under, v = ol.crossing(self._q(s, Pg))
                av = np.abs(v)
                flipped = under != ref
                g = -max(float(av[flipped].max()), 1e-300) if flipped.any() else float(av.min())
            if lift.size:
                g = min(g, float(self._sigma(s, lift).min()))
            return g

        return G

    def _items_float(self, Pg, ref, lift):
        """:meth:`items` for a convex outline in plain floats (a handful of items)."""
        tol = SUPPORT_TOL
        edges = [
            (float(n[0]), float(n[1]), float(o))
            for n, o in zip(self.ol.nrm, self.ol.offsets, strict=True)
        ]
        cm0, cm1 = self.ol.cm.tolist()
        geo = [(float(p[0]), float(p[1]), bool(r)) for p, r in zip(Pg, ref, strict=True)]
        ss = self.sset
        o0, o1 = ss.geom.origin.tolist()
        lif = [
            (float(sg * q[0]), float(sg * q[1]), float(sg * q[2]))
            for q, sg in zip(ss.Q[lift], ss.sgn[lift], strict=True)
        ]
        ctol = _CHECK_TOL
        cos, sin = math.cos, math.sin

        def G(s) -> float:
            x, y, th = s[0], s[1], s[2]
            ct, st = cos(th), sin(th)
            g = math.inf
            for px, py, r in geo:
                dx = px - x
                dy = py - y
                qx = ct * dx + st * dy + cm0
                qy = -st * dx + ct * dy + cm1
                v = min([nx * qx + ny * qy - off for nx, ny, off in edges]) + tol
                g = min(g, -max(abs(v), 1e-300) if (v >= 0.0) != r else abs(v))
            for a0, a1, a2 in lif:
                g = min(g, a0 + a1 * (x - o0) + a2 * (y - o1) + ctol)
            return g

        return G


def _convex_flips(ol, S: np.ndarray, P: np.ndarray, sd0: np.ndarray, ref, bmax: float) -> int:
    """First column of the poses S (3, L) at which the boundary rule of the convex
    outline ``ol`` differs from ``ref`` for any of the cells P (n, 2); -1 if none.

    ``sd0`` (n, E): the cells' signed edge distances at the anchor, ``bmax``: a bound
    on their object-frame displacement over S. Only edges with ``sd0 - bmax <
    -SUPPORT_TOL`` can decide the rule (the others stay on the inner side), so only
    those (cell, edge) pairs are evaluated:
    ``sd_e = n_e . (R(-theta)(p - X) + cm) - off_e = (R(theta) n_e) . (p - X) + c_e``
    with the edge normals turned once per pose."""
    ci, ei = np.nonzero(sd0 - bmax < -SUPPORT_TOL)  # ci sorted: cells in order
    if ci.size == 0:
        return -1
    ct = np.cos(S[2])
    st = np.sin(S[2])
    nx = ol.nrm[:, 0][:, None]
    ny = ol.nrm[:, 1][:, None]
    nwx = nx * ct - ny * st  # (E, L)
    nwy = nx * st + ny * ct
    T = (ol.nrm @ ol.cm - ol.offsets)[:, None] - nwx * S[0] - nwy * S[1]
    sd = nwx[ei] * P[ci, 0][:, None]
    sd += nwy[ei] * P[ci, 1][:, None]
    sd += T[ei]
    viol = sd < -SUPPORT_TOL  # (R, L): the pair's edge puts the cell outside
    first_of = np.ones(len(ci), dtype=bool)
    first_of[1:] = ci[1:] != ci[:-1]
    starts = np.flatnonzero(first_of)
    if len(starts) != len(ci):
        viol = np.logical_or.reduceat(viol, starts, axis=0)
    bad = (viol == ref[ci[starts]][:, None]).any(axis=0)  # under == ~viol differs from ref
    return int(np.argmax(bad)) if bad.any() else -1


def _hull_halfplanes(points: np.ndarray):
    """Inward unit normals and offsets of the convex hull edges (None if degenerate)."""
    pts = sorted({(float(p[0]), float(p[1])) for p in points})
    if len(pts) < 3:
        return None

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    hull = np.array(lower[:-1] + upper[:-1])  # counter-clockwise
    if len(hull) < 3:
        return None
    e = np.roll(hull, -1, axis=0) - hull
    nrm = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.hypot(e[:, 0], e[:, 1])[:, None]
    return nrm, (nrm * hull).sum(axis=1)


def _rk4(s, h, c):
    """One classical RK4 step on the lifted right-hand side (pure floats)."""
    return _rk4_keep(s, h, c)[0]


def _rk4_keep(s, h, c):
    """One classical RK4 step on the lifted right-hand side (pure floats), with its stage
    values ``(x, y, vx, vy, omega)`` x 4, flattened (for :func:`_stage_moments`).

    ``c`` holds the constants of motion of the current support set (eq. 18 and 23, with
    the damping lifted) relative to the origin ``(ox, oy)``, and ``im``/``iJ`` = 1/m, 1/J."""
    (k00, k01, k10, k11, f0, f1, q0, q1, t0, bt, e0, ex, ey, e2, l0, l1, l2, ox, oy, im, iJ) = c

    def acc(x, y, vx, vy, w):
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


def _rk4_stages(s, h, acc):
    """RK4 with a generic acceleration function; returns (new state, 4 stage states)."""
    x, y, th, vx, vy, w = s
    h2 = 0.5 * h
    st1 = s
    a1 = acc(st1)
    st2 = (x + h2 * vx, y + h2 * vy, th + h2 * w, vx + h2 * a1[0], vy + h2 * a1[1], w + h2 * a1[2])
    a2 = acc(st2)
    st3 = (
        x + h2 * st2[3],
        y + h2 * st2[4],
        th + h2 * st2[5],
        vx + h2 * a2[0],
        vy + h2 * a2[1],
        w + h2 * a2[2],
    )
    a3 = acc(st3)
    st4 = (
        x + h * st3[3],
        y + h * st3[4],
        th + h * st3[5],
        vx + h * a3[0],
        vy + h * a3[1],
        w + h * a3[2],
    )
    a4 = acc(st4)
    h6 = h / 6.0
    new = (
        x + h6 * (vx + 2 * st2[3] + 2 * st3[3] + st4[3]),
        y + h6 * (vy + 2 * st2[4] + 2 * st3[4] + st4[4]),
        th + h6 * (w + 2 * st2[5] + 2 * st3[5] + st4[5]),
        vx + h6 * (a1[0] + 2 * a2[0] + 2 * a3[0] + a4[0]),
        vy + h6 * (a1[1] + 2 * a2[1] + 2 * a3[1] + a4[1]),
        w + h6 * (a1[2] + 2 * a2[2] + 2 * a3[2] + a4[2]),
    )
    return new, (st1, st2, st3, st4)


class _Body:
    """Integrator state of one object (private)."""

    def __init__(self, obj: RigidObject, state) -> None:
        self.obj = obj
        self.outline = _outline(obj)
        self.m = obj.mass
        self.J = obj.J
        self.W = obj.weight
        self.s = tuple(float(v) for v in state)
        self.status = "moving"
        self.stop_reason: str | None = None
        self.stop_time: float | None = None
        self.sset: _SupportSet | None = None
        self.cache: dict = {}
        self.consts: ConstantsOfMotion | None = None
        self.coeffs = None
        self.V_A: np.ndarray | None = None
        self.V_key: bytes | None = None
        self.n_changes = 0
        self.switches: list = []  # last switches (step, old set, new set)
        self.anchor: _Anchor | None = None  # the last full geometric support check
        self.lift_anchor = None  # (x, y, slack, support set) of the last lift-off check
        rho = float(np.sqrt(((obj.shape.vertices - obj.cm) ** 2).sum(axis=1).max()))
        self.reach = rho
        self.rho = rho  # largest distance from the CM to the outline
        self.chatter_until = 0
        self.n_chatter_steps = 0
        self.substeps: list = []  # (sset, coeffs, V_A, start state, h) of the last step
        self.stages = None  # (substep index, RK4 stage values) kept by step() for cell forces
        self.adv_cache = None  # (coeffs, step-map powers, stage maps, torque coeffs)
        self.rec_n = None


class Plant:
    """Step-wise integrator of objects on an array (used by simulate() and the orchestrator).

    Parameters
    ----------
    layout : ArrayLayout
    objects : list of RigidObject
    poses : (k, 3) initial CM poses ``(x, y, theta)``
    mu : friction coefficient (viscous: s/m, eq. 14; Coulomb: dimensionless, eq. 24;
        unused for no-slip)
    friction : "viscous" | "coulomb" | "no-slip"
    dt : time step, s
    motor : motor constants for no-slip (eq. 27), :class:`plant.NoSlipMotor` (its
        defaults if None)
    velocities : (k, 3) initial ``(vx, vy, omega)``, default 0

    ``step(V)`` advances all objects by ``dt`` with wheel surface velocities ``V``
    ((n_cells, 2), world axes; no-slip: reference speeds), held constant over the step.
    """

    def __init__(
        self,
        layout: ArrayLayout,
        objects: Sequence[RigidObject],
        poses,
        mu: float,
        friction: str = "viscous",
        dt: float = 1e-3,
        motor=None,
        velocities=None,
    ) -> None:
        if not isinstance(layout, ArrayLayout):
            raise ValueError(f"layout: must be a plant.ArrayLayout, got {type(layout).__name__}")
        if isinstance(objects, RigidObject):
            objects = [objects]
        objects = list(objects)
        if not objects or not all(isinstance(o, RigidObject) for o in objects):
            raise ValueError("objects: must be a non-empty list of plant.RigidObject")
        k = len(objects)
        try:
            P = np.array(poses, dtype=float).reshape(k, 3) if k else None
        except (TypeError, ValueError):
            raise ValueError(f"poses: must be a ({k}, 3) array of (x, y, theta)") from None
        if np.asarray(poses, dtype=float).size != 3 * k or not np.all(np.isfinite(P)):
            raise ValueError(f"poses: must be a ({k}, 3) array of finite (x, y, theta)")
        if velocities is None:
            Vel = np.zeros((k, 3))
        else:
            try:
                Vel = np.asarray(velocities, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"velocities: must be a ({k}, 3) array") from None
            if Vel.size != 3 * k or not np.all(np.isfinite(Vel)):
                raise ValueError(f"velocities: must be a ({k}, 3) array of finite numbers")
            Vel = Vel.reshape(k, 3)
        self.friction = _friction(friction)
        self.mu = _mu(mu) if self.friction != "no-slip" else float(mu or 0.0)
        if self.friction == "no-slip" and motor is None:
            motor = NoSlipMotor()  # documented defaults (plant.NoSlipMotor)
        self.motor = motor
        self._law = _motor_law(motor) if self.friction == "no-slip" else None
        try:
            self.dt = float(dt)
        except (TypeError, ValueError):
            raise ValueError(f"dt: must be a number, got {dt!r}") from None
        if not np.isfinite(self.dt) or self.dt <= 0:
            raise ValueError(f"dt: must be positive and finite, got {dt!r}")
        if self.friction == "viscous":
            for o in objects:
                rho2 = float(((o.shape.vertices - o.cm) ** 2).sum(axis=1).max())
                lam = max(self.mu * GRAVITY, self.mu * o.weight * rho2 / o.J)
                if lam * self.dt > 2.5:
                    raise ValueError(
                        f"dt: {self.dt:g} s is too large for RK4 stability with mu={self.mu:g} "
                        f"(damping rate {lam:.3g} 1/s for {o.name!r}; need dt < {2.5 / lam:.3g})"
                    )
        self.layout = layout
        self.objects = objects
        self._hull_cache = None  # the array's convex hull, built on first use (_off_array)
        self._margin = 0.5 * layout.spacing
        self._n_steps = 0
        self._t0 = 0.0
        self._bodies = [_Body(o, (*P[i], *Vel[i])) for i, o in enumerate(objects)]
        for b in self._bodies:
            # candidate cells lie within (rho + margin) * sqrt(2) of the CM
            b.reach = 1.5 * (b.reach + self._margin)
        self._cf_w = np.zeros((layout.n_cells, 2))  # written here; users get a read-only view
        self._cf = self._cf_w.view()
        self._cf.setflags(write=False)
        self._cf_idx: tuple = ()
        self._cf_valid = True
        self._last_V = None
        self._ws = None  # advance() workspace
        for b in self._bodies:
            self._resolve(b)

    # ------------------------------------------------------------------ public state
    @property
    def t(self) -> float:
        """Current time, s."""
        return self._t0 + self._n_steps * self.dt

    @property
    def state(self) -> np.ndarray:
        """(k, 6) array ``x, y, theta, vx, vy, omega`` of each object's CM (a copy)."""
        return np.array([b.s for b in self._bodies], dtype=float)

    @property
    def state_rows(self) -> list[tuple[float, ...]]:
        """:attr:`state` as a list of per-object 6-tuples of floats (no array built: for
        loops that look at the state after every step)."""
        return [b.s for b in self._bodies]

    @property
    def moving(self) -> bool:
        """True while every object is still moving (no stop status)."""
        return all(b.status == "moving" for b in self._bodies)

    @property
    def supports(self) -> list[np.ndarray]:
        """Per object, sorted indices of the cells carrying it (after lift-off)."""
        return [
            b.sset.active.copy() if b.sset is not None else np.empty(0, dtype=np.int64)
            for b in self._bodies
        ]

    @property
    def under(self) -> list[np.ndarray]:
        """Per object, all cells under its outline (:func:`plant.supports`)."""
        return [
            b.sset.under.copy() if b.sset is not None else np.empty(0, dtype=np.int64)
            for b in self._bodies
        ]

    @property
    def n_supports(self) -> np.ndarray:
        """(k,) number of cells carrying each object (0 once it has stopped)."""
        return np.array(
            [len(b.sset.active) if b.sset is not None else 0 for b in self._bodies], dtype=int
        )

    @property
    def status(self) -> list[str]:
        """Per object: "moving" | "left_array" | "tipped_off"."""
        return [b.status for b in self._bodies]

    @property
    def stop_reason(self) -> list[str | None]:
        return [b.stop_reason for b in self._bodies]

    @property
    def stop_time(self) -> list[float | None]:
        return [b.stop_time for b in self._bodies]

    @property
    def n_support_changes(self) -> np.ndarray:
        """(k,) number of support-set changes (constants recomputed) so far."""
        return np.array([b.n_changes for b in self._bodies], dtype=int)

    def normal_forces(self, k: int) -> np.ndarray:
        """Normal forces on ``supports[k]`` at the current state (eq. 13)."""
        b = self._bodies[k]
        if b.sset is None:
            return np.empty(0)
        o = b.sset.geom.origin
        return b.W * (b.sset.geom.M @ np.array([1.0, b.s[0] - o[0], b.s[1] - o[1]]))

    def constants(self, k: int) -> ConstantsOfMotion | None:
        """Constants of motion of object k used in the last step (None before a step or
        once the object has stopped)."""
        b = self._bodies[k]
        if b.consts is None and b.sset is not None and b.V_A is not None:
            b.consts = ConstantsOfMotion._from_geometry(
                b.sset.geom, b.V_A, b.W, self.mu, self.friction, self._law
            )
        return b.consts

    @property
    def cell_forces(self) -> np.ndarray:
        """(n_cells, 2) traction each cell applied to the objects, averaged over the last
        step (RK4 weights, so ``sum == m * dv / dt``); the wheels feel minus this."""
        if not self._cf_valid:
            self._compute_cell_forces()
        return self._cf

    # ------------------------------------------------------------------ stepping
    def step(self, V) -> None:
        """Advance every moving object by dt with wheel velocities V (n_cells, 2)."""
        V = np.asarray(V, dtype=float)
        if V.shape != (self.layout.n_cells, 2):
            raise ValueError(f"V: must have shape ({self.layout.n_cells}, 2), got {V.shape}")
        t_start = self.t
        self._last_V = V
        for b in self._bodies:
            b.substeps = []
            b.stages = None
            if b.status == "moving":
                self._advance(b, V, t_start)
        self._n_steps += 1
        self._cf_valid = False

    # ------------------------------------------------------------------ multi-step
    def advance(self, V, n_steps: int, record_every: int = 0):
        """Advance every moving object by ``n_steps * dt`` with constant wheel velocities V.

        The same trajectory as ``n_steps`` calls of :meth:`step` (to rounding: see the
        module docstring, "Fast multi-step"), at a small fraction of the cost for the
        viscous model: while the supports provably cannot change, whole runs of steps
        are evaluated at once (the RK4 map of the constants-of-motion ODE, vectorised);
        every step at which a support change could happen is handed to the ordinary
        single-step path, so switches are located exactly as :meth:`step` locates them.
        Coulomb and no-slip friction, and objects in a sliding mode along a support
        boundary, are stepped one step at a time.

        Parameters
        ----------
        V : (n_cells, 2) wheel surface velocities, held for all steps
        n_steps : number of steps (>= 0)
        record_every : if > 0, return the states and support counts after every
            ``record_every``-th step: ``(states (R, k, 6), n_supports (R, k))`` with
            ``R = n_steps // record_every``; else return None.
        """
        V = np.asarray(V, dtype=float)
        if V.shape != (self.layout.n_cells, 2):
            raise ValueError(f"V: must have shape ({self.layout.n_cells}, 2), got {V.shape}")
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
            raise ValueError(f"n_steps: must be a non-negative integer, got {n_steps!r}")
        if (
            isinstance(record_every, bool)
            or not isinstance(record_every, (int, np.integer))
            or record_every < 0
        ):
            raise ValueError(f"record_every: must be a non-negative integer, got {record_every!r}")
        n = int(n_steps)
        r = int(record_every)
        k = len(self._bodies)
        R = n // r if r else 0
        rec_s = np.empty((R, k, 6)) if r else None
        rec_n = np.empty((R, k), dtype=int) if r else None
        if n == 0:
            return (rec_s, rec_n) if r else None
        if not np.all(np.isfinite(V)):
            raise ValueError("V: wheel velocities must be finite")
        self._last_V = V
        base = self._n_steps
        for i, b in enumerate(self._bodies):
            self._advance_body(b, V, base, n, r, None if rec_s is None else rec_s[:, i])
            if rec_n is not None:
                rec_n[:, i] = b.rec_n
            b.rec_n = None
        self._n_steps = base + n
        self._cf_valid = False
        return (rec_s, rec_n) if r else None

    def _advance_body(self, b: _Body, V, base: int, n: int, r: int, rec) -> None:
        """Advance one body by n steps starting at step index ``base`` (see advance)."""
        nsup = np.zeros(n // r if r else 0, dtype=int)
        b.rec_n = nsup
        done = 0
        chunk = _ADV_CHUNK_MIN
        while done < n:
            if b.status != "moving":
                # frozen: the remaining records repeat the final state
                if r:
                    j0 = done // r  # first record after step `done`
                    if j0 < len(nsup):
                        rec[j0:] = b.s
                        nsup[j0:] = 0
                return
            fast = self.friction == "viscous" and base + done >= b.chatter_until
            m = min(chunk, n - done) if fast else 0
            j = 0
            if m >= 2:
                self._set_velocities(b, V)
                Z = self._chunk(b, m)
                j = self._first_unsafe(b, Z, m)  # Z[1..j-1] certified; j == m + 1: all
                j = min(j - 1, m)
                if j > 0:
                    self._commit(b, Z, done, j, r, rec, nsup)
                    b.substeps = [(b.sset, b.coeffs, b.V_A, tuple(Z[:, j - 1].tolist()), self.dt)]
                    b.stages = None
                    done += j
                chunk = min(2 * chunk, _ADV_CHUNK_MAX) if j == m else _ADV_CHUNK_MIN
                if j == m:
                    continue
            if done >= n:
                break
            # one ordinary step (a support change is possible in it)
            self._n_steps = base + done
            b.substeps = []
            b.stages = None
            self._advance(b, V, self._t0 + (base + done) * self.dt)
            done += 1
            if r and done % r == 0:
                rec[done // r - 1] = b.s
                nsup[done // r - 1] = len(b.sset.active) if b.sset is not None else 0
        self._n_steps = base

    def _commit(self, b, Z, done, j, r, rec, nsup) -> None:
        """Take states Z[1..j] (steps done+1 .. done+j) as integrated."""
        b.s = tuple(Z[:, j].tolist())
        if r:
            first = -(-(done + 1) // r) * r  # first multiple of r in (done, done + j]
            if first <= done + j:
                idx = np.arange(first, done + j + 1, r)
                rec[idx // r - 1] = Z[:, idx - done].T
                nsup[idx // r - 1] = len(b.sset.active)

    def _chunk(self, b: _Body, m: int):
        """States after 0..m RK4 steps on the current support set (viscous), as the
        columns of a (6, m + 1) array (rows x, y, theta, vx, vy, omega). The array is
        a workspace reused by the next call (callers copy what they keep)."""
        h = self.dt
        hit = b.adv_cache
        if hit is None or hit[0] is not b.coeffs:
            hit = (b.coeffs, *_chunk_operators(b.coeffs, h, _MAP_BLOCK))
            b.adv_cache = hit
        _, Pk, Cq = hit
        ws = self._workspace(m)
        c = b.coeffs
        ox, oy = c[17], c[18]
        x, y, th, vx, vy, w = b.s
        # translational states z = (X - o, vx, vy, 1) after 0..m steps (the exact RK4
        # map Phi^k, in blocks: one (5 B x 5) @ (5,) product per block), transposed
        Zt = ws["zt"]
        Zt[:, 0] = (x - ox, y - oy, vx, vy, 1.0)
        B = _MAP_BLOCK
        for i in range(0, m, B):
            Zt[:, i + 1 : i + 1 + B] = (Pk @ Zt[:, i]).reshape(5, B)
        At = Zt[:, :m]  # stage-1 states of steps 1..m
        # torque a_s and damping c_s of the four RK4 stages of every step: quadratic
        # forms in the step's start state z (the stage states are linear maps of z),
        # all eight evaluated by one product with the 15 monomials of z
        mono = ws["mono"][:, :m]
        for k, (i, j) in enumerate(_MONO_PAIRS):
            np.multiply(At[i], At[j], out=mono[k])
        a1, a2, a3, a4, c1, c2, c3, c4 = np.matmul(Cq, mono, out=ws["ac"][:, :m])
        h2 = 0.5 * h
        h6 = h / 6.0
        # every RK4 stage of omega is affine in omega_k: (coefficient, constant)
        w2c = 1.0 - h2 * c1
        w2k = h2 * a1
        k2c = -c2 * w2c
        k2k = a2 - c2 * w2k
        w3c = 1.0 + h2 * k2c
        w3k = h2 * k2k
        k3c = -c3 * w3c
        k3k = a3 - c3 * w3k
        w4c = 1.0 + h * k3c
        w4k = h * k3k
        alpha = 1.0 + h6 * (2.0 * (k2c + k3c) - c1 - c4 * w4c)
        beta = h6 * (a1 + 2.0 * (k2k + k3k) + a4 - c4 * w4k)
        gamma = h6 * (1.0 + 2.0 * (w2c + w3c) + w4c)
        delta = h6 * (2.0 * (w2k + w3k) + w4k)
        Z = ws["z"][:, : m + 1]
        W = Z[5]
        _linear_recurrence(alpha, beta, w, out=W)  # omega_0 .. omega_m
        np.add(Zt[0, : m + 1], ox, out=Z[0])
        np.add(Zt[1, : m + 1], oy, out=Z[1])
        Z[3:5] = Zt[2:4, : m + 1]
        Z[2, 0] = 0.0
        np.cumsum(gamma * W[:-1] + delta, out=Z[2, 1:])
        Z[2] += th
        return Z

    def _workspace(self, m: int) -> dict:
        """Preallocated arrays of the bulk path (large numpy temporaries are slow)."""
        ws = self._ws
        if ws is None or ws["mono"].shape[1] < m:
            n = max(m, _ADV_CHUNK_MAX)
            nz = -(-n // _MAP_BLOCK) * _MAP_BLOCK + 1
            ws = {
                "zt": np.empty((5, nz)),
                "mono": np.empty((15, n)),
                "ac": np.empty((8, n)),
                "z": np.empty((6, n + 1)),
            }
            self._ws = ws
        return ws

    def _first_unsafe(self, b: _Body, Z: np.ndarray, m: int) -> int:
        """Smallest j in 1..m at whose end the supports change (m + 1 if none), decided
        by the rules :meth:`_changed` applies at every step end, with per-cell
        certificates so that only the few cells that could switch are evaluated.

        Lift-off: the slack of cell i is linear in X_cm with slope ``|Q_i[1:]|``, so it
        cannot change sign while ``slope_i |X_k - X_0| < slack_i(X_0)``; only the cells
        for which that fails over the run are evaluated (exactly, at every step).
        Geometry: against the anchor (a full boundary-rule evaluation at one pose), cell
        c cannot flip while ``|dX| + r_c |dtheta| < kappa_c`` (its object-frame
        displacement bound; ``kappa_c`` its distance to the flip, ``r_c`` its distance
        from the CM), and no cell outside the anchor's box (grown by ``margin``) can get
        under the object while ``|dX| + (rho + margin) |dtheta| < 0.99 margin``. The
        boundary rule is evaluated only at the (step, cell) pairs these leave open; when
        the outer certificate runs out the anchor moves to the last certified pose."""
        ss = b.sset
        o0, o1 = ss.geom.origin.tolist()
        X = Z[0, 1:]
        Y = Z[1, 1:]
        first = m
        if not np.isfinite(Z[:, m]).all():  # pragma: no cover - overflow guard
            bad = ~np.isfinite(Z[:, 1:]).all(axis=0)
            first = int(np.argmax(bad))
        # --- lift-off / re-engagement slack (linear in X_cm)
        x0, y0 = b.s[0], b.s[1]
        Q = ss.Q
        sig0 = ss.sgn * (Q[:, 0] + Q[:, 1] * (x0 - o0) + Q[:, 2] * (y0 - o1)) + _CHECK_TOL
        Dmax = float(np.hypot(X[:first] - x0, Y[:first] - y0).max()) if first else 0.0
        risky = np.flatnonzero(sig0 - ss.slope * Dmax < 1e-13)
        if risky.size:
            Qr = Q[risky]
            sig = ss.sgn[risky] * (
                Qr[:, 0] + np.outer(X[:first] - o0, Qr[:, 1]) + np.outer(Y[:first] - o1, Qr[:, 2])
            )
            bad = (sig + _CHECK_TOL < 0.0).any(axis=1)
            if bad.any():
                first = int(np.argmax(bad))
        # --- geometric supports against the anchor
        a = b.anchor
        if a is None or not (a.under is ss.under or np.array_equal(a.under, ss.under)):
            a = self._anchor(b, b.s)
            if not np.array_equal(a.under, ss.under):
                return 1
        ol = b.outline
        start = 0  # poses Z[1 .. start] are certified
        at = 0  # Z index of the anchor's pose, if it is one of Z (else -1)
        if not (a.x == b.s[0] and a.y == b.s[1] and a.th == b.s[2]):
            at = -1
        while start < first:
            S = Z[:3, 1 + start : 1 + first]
            dX = np.hypot(S[0] - a.x, S[1] - a.y)
            dT = np.abs(S[2] - a.th)
            far = dX + a.far_r * dT >= a.far_lim
            kf = int(np.argmax(far)) if far.any() else S.shape[1]
            flip = kf
            if kf and a.kappa.size:
                dX = dX[:kf]
                dT = dT[:kf]
                bound = dX + a.rmax * dT
                near = np.flatnonzero(a.kappa <= float(bound.max()))
                if near.size and ol.convex:
                    # the rule for all near cells at every pose from the first at which
                    # any of them may flip: signed edge distances with the edge
                    # normals turned to the world frame, one small product
                    k0 = int(np.argmax(bound >= float(a.kappa[near].min())))
                    bm = float(bound.max())
                    f = _convex_flips(ol, S[:, k0:kf], a.P[near], a.sd[near], a.status[near], bm)
                    if f >= 0:
                        flip = k0 + f
                elif near.size:
                    kk, cc = np.nonzero(dX[:, None] + dT[:, None] * a.r[near] >= a.kappa[near])
                    if kk.size:
                        cells = near[cc]
                        Sk = S[:, kk]
                        ct = np.cos(Sk[2])
                        st = np.sin(Sk[2])
                        px = a.P[cells, 0] - Sk[0]
                        py = a.P[cells, 1] - Sk[1]
                        q = np.empty((kk.size, 2))
                        q[:, 0] = ct * px + st * py + ol.cm[0]
                        q[:, 1] = -st * px + ct * py + ol.cm[1]
                        flips = ol.inside(q) != a.status[cells]
                        if flips.any():
                            flip = int(kk[flips].min())
            if flip < kf:
                first = start + flip
                break
            if kf == S.shape[1]:
                break
            # the outer certificate ran out at pose start + kf + 1: move the anchor to
            # the last certified pose (Z[start + kf]) and go on from there
            if start + kf == at:
                first = start + kf  # a single step moves too far to certify: step it
                break
            a = self._anchor(b, Z[:3, start + kf])
            at = start + kf
            if not np.array_equal(a.under, ss.under):  # pragma: no cover - rounding
                first = max(start + kf - 1, 0)
                break
            start += kf
        return first + 1

    def _anchor(self, b: _Body, s) -> _Anchor:
        a = _Anchor(self.layout, b, float(s[0]), float(s[1]), float(s[2]), self._margin)
        b.anchor = a
        return a

    def _advance(self, b: _Body, V: np.ndarray, t_start: float) -> None:
        h_left = self.dt
        s0 = b.s
        if self._n_steps < b.chatter_until:
            # Sliding along a support boundary (a cell at the edge of the object that
            # is alternately taken on and lifted): locating every switch would be Zeno.
            # Fall back to the paper's scheme (§3.5): integrate the whole step, then
            # check the supports and recompute the constants if they changed.
            self._set_velocities(b, V)
            s1 = self._integrate(b, s0, h_left)
            b.substeps.append((b.sset, b.coeffs, b.V_A, s0, h_left))
            b.s = s1
            if self._changed(b, s1):
                old = b.sset
                if not self._resolve(b):
                    b.stop_time = t_start + h_left
                    return
                self._note_switch(b, old)
            return
        elapsed = 0.0
        viscous = self.friction == "viscous"
        for _ in range(_MAX_SWITCHES_PER_STEP):
            self._set_velocities(b, V)
            if viscous:  # the same RK4 step, keeping its stages for the cell forces
                s1, st = _rk4_keep(s0, h_left, b.coeffs)
            else:
                s1, st = self._integrate(b, s0, h_left), None
            if not self._changed(b, s1):
                if st is not None:
                    b.stages = (len(b.substeps), st)
                b.substeps.append((b.sset, b.coeffs, b.V_A, s0, h_left))
                b.s = s1
                return
            hi, s_hi = self._locate_switch(b, s0, s1, h_left)
            b.substeps.append((b.sset, b.coeffs, b.V_A, s0, hi))
            s0 = s_hi
            elapsed += hi
            h_left -= hi
            old = b.sset
            b.s = s0
            if not self._resolve(b):
                b.stop_time = t_start + elapsed
                return
            if b.sset is old or h_left <= 0.0 or self._note_switch(b, old):
                break
        # finish the step on the current supports without further switching
        if h_left > 0.0 and b.status == "moving":
            self._set_velocities(b, V)
            s1 = self._integrate(b, s0, h_left)
            b.substeps.append((b.sset, b.coeffs, b.V_A, s0, h_left))
            b.s = s1

    def _note_switch(self, b: _Body, old: _SupportSet) -> bool:
        """Record a switch old -> b.sset; True (and chatter mode) on a ping-pong A->B->A
        within one or two steps."""
        if b.sset is old:
            return False
        step = self._n_steps
        hist = b.switches
        pingpong = bool(hist) and hist[-1][2] is old and hist[-1][1] is b.sset
        pingpong = pingpong and step - hist[-1][0] <= 1
        hist.append((step, old, b.sset))
        if len(hist) > 2:
            del hist[0]
        if pingpong:
            b.chatter_until = step + _CHATTER_STEPS
            b.n_chatter_steps += 1
        return pingpong

    def _integrate(self, b: _Body, s, h: float):
        if self.friction == "coulomb":
            return _rk4_stages(s, h, self._coulomb_acc(b))[0]
        return _rk4(s, h, b.coeffs)

    def _changed(self, b: _Body, s) -> bool:
        """Has the support set (cells under the object, or lift-off) changed at state s?

        Cheap certificates avoid most of the work: the geometric supports cannot change
        while every point of the object moved less than the clearance found at the last
        full check (``|dX| + R |dtheta|``), and the lift-off conditions are linear in
        X_cm with a known Lipschitz bound.
        """
        x, y, th = s[0], s[1], s[2]
        a = b.anchor
        if a is not None:
            d = abs(x - a.x) + abs(y - a.y) + b.reach * abs(th - a.th)
            if d >= a.clear:
                a = None
        if a is None:
            a = self._anchor(b, s)
        ss = b.sset
        if a.same is not ss and a.under is not ss.under:
            if not np.array_equal(a.under, ss.under):
                return True
            a.same = ss
        la = b.lift_anchor
        if (
            la is not None
            and la[3] is b.sset
            and (abs(x - la[0]) + abs(y - la[1])) * (b.sset.qnorm) < la[2]
        ):
            return False
        slack = b.sset.slack(x, y)
        b.lift_anchor = (x, y, slack, b.sset)
        return slack < 0.0

    def _local_predicate(self, b: _Body, s0, s1) -> Callable:
        """:meth:`_changed` restricted to the states inside one step (see _SwitchFrame)."""
        return _SwitchFrame(self, b, s0, s1).changed

    def _locate_switch(self, b: _Body, s0, s1, h: float):
        """First support switch inside a step of length h from s0 (s1: its end, where
        the supports have changed): ``(t, state at t)`` with the switch within
        ``dt * 2^-30`` before t, the state at t changed and, unless t is at the
        start, the state at ``t - dt 2^-30`` not.

        The switch is the first root of the crossing functions of the items that flip
        over the step: for a cell that enters or leaves, its distance-like value
        ``v`` of :meth:`_Outline.crossing` (signed by the flip); for a lift-off or
        re-engagement, its linear slack ``sgn_i Q_i.[1, X - o] + tol``; evaluated on
        the RK4 step of length t from s0 (the very map :meth:`step` uses). Illinois
        (regula falsi with halving of a stuck end) keeps the bracket, a bisection
        step is forced whenever two iterations fail to halve it, and trial points
        stay ``dt 2^-31`` inside the bracket so that it closes; typically 5-8
        evaluations instead of the 30 of bisection. The result is then checked with
        the full rule (every candidate cell, slack of every support); if that
        fails (an item that flips and flips back inside the step, a start state
        that is not consistent) the whole step is bisected on the full rule."""
        fr = _SwitchFrame(self, b, s0, s1)
        tol = self.dt * _SWITCH_TOL
        found = fr.items(s0, s1)
        if found is not None:
            G = found
            a, ga, s_a = 0.0, G(s0), s0
            c_, gb, s_b = h, G(s1), s1
            if ga >= 0.0 > gb:
                side = 0
                widths = [h, h, h]
                for _ in range(_LOCATE_MAX_ITERS):
                    width = c_ - a
                    if width <= tol:
                        break
                    if width > 0.5 * widths[-2]:
                        t = a + 0.5 * width  # safeguard: bisect
                        side = 0
                    else:
                        t = a + ga * width / (ga - gb)
                    t = min(max(t, a + 0.5 * tol), c_ - 0.5 * tol)
                    st = self._integrate(b, s0, t)
                    gt = G(st)
                    if gt < 0.0:
                        c_, gb, s_b = t, gt, st
                        if side == -1:
                            ga *= 0.5
                        side = -1
                    else:
                        a, ga, s_a = t, gt, st
                        if side == 1:
                            gb *= 0.5
                        side = 1
                    widths.append(width)
                if c_ - a <= tol and fr.changed(s_b) and (a == 0.0 or not fr.changed(s_a)):
                    return c_, s_b
        # fallback: bisection of the whole step on the full rule
        lo, hi = 0.0, h
        s_hi = s1
        for _ in range(_BISECT_ITERS):
            mid = 0.5 * (lo + hi)
            s_mid = self._integrate(b, s0, mid)
            if fr.changed(s_mid):
                hi, s_hi = mid, s_mid
            else:
                lo = mid
        return hi, s_hi

    def _resolve(self, b: _Body) -> bool:
        """Recompute the support set at the body's state; False if the object stopped."""
        x, y, th = b.s[0], b.s[1], b.s[2]
        under = _supports_xyt(self.layout, b.outline, x, y, th)
        if under.size == 0:
            self._stop(b, "left_array", "left the array: no cell under the object")
            return False
        P = self.layout.positions[under]
        try:
            _, mask = _solve_normal_forces(P, np.array([x, y]), b.W)
        except TipOffError as e:
            if self._off_array(x, y):
                self._stop(b, "left_array", f"left the array: CM is off the array ({e.reason})")
            else:
                self._stop(b, "tipped_off", e.reason)
            return False
        key = (under.tobytes(), mask.tobytes())
        sset = b.cache.get(key)
        if sset is None:
            if len(b.cache) >= _CACHE_MAX:
                b.cache.clear()
            sset = _SupportSet(P, under, mask)
            b.cache[key] = sset
        if sset is not b.sset:
            b.n_changes += b.sset is not None
            b.sset = sset
            b.consts = None
            b.coeffs = None
            b.V_A = None
        return True

    def _off_array(self, x: float, y: float) -> bool:
        """CM outside, or within 1e-6 spacing of the edge of, the array's convex hull."""
        if self._hull_cache is None:
            self._hull_cache = (_hull_halfplanes(self.layout.positions),)
        hull = self._hull_cache[0]
        if hull is None:
            return True
        nrm, off = hull
        sd = nrm @ np.array([x, y]) - off
        return bool(sd.min() <= 1e-6 * self.layout.spacing)

    def _stop(self, b: _Body, status: str, reason: str) -> None:
        b.status = status
        b.stop_reason = reason
        if b.stop_time is None:
            b.stop_time = self.t
        b.sset = None

    def _set_velocities(self, b: _Body, V: np.ndarray) -> None:
        ss = b.sset
        V_A = V[ss.active]
        key = V_A.tobytes()
        if b.coeffs is not None and key == b.V_key:
            return
        if self.friction == "viscous":
            # eq. 18 / 23 from the cached M = B^T (B B^T)^-1 (hot path): the 9 coefficients
            # f_o, k_s (rows of c V_A^T M) and tau_o, k_stau (c R M, R_i = P_i x V_i) are one
            # product of the interleaved V_A with a per-set (2 n_A, 9) matrix
            c = self.mu * b.W
            vm = ss.vmap
            if vm is None or vm[0] != c:
                vm = ss.vmap = _viscous_map(ss, c)
            g = (V_A.reshape(-1) @ vm[1]).tolist()
            if not math.isfinite(math.fsum(g)):
                raise ValueError("V: wheel velocities must be finite")
            b.V_A = V_A
            b.V_key = key
            b.consts = None  # built on demand by constants()
            x0, x1, x2, o0, o1 = vm[2]
            b.coeffs = (
                g[1],
                g[2],
                g[4],
                g[5],
                g[0],
                g[3],
                g[7],
                g[8],
                g[6],
                c,
                x0,
                x1,
                x2,
                -c,
                0.0,
                0.0,
                0.0,
                o0,
                o1,
                1.0 / b.m,
                1.0 / b.J,
            )
            return
        if not np.all(np.isfinite(V_A)):
            raise ValueError("V: wheel velocities must be finite")
        b.V_A = V_A
        b.V_key = key
        b.consts = None  # built on demand by constants()
        geom = b.sset.geom
        o0, o1 = geom.origin.tolist()
        cm = ConstantsOfMotion._from_geometry(geom, V_A, b.W, self.mu, self.friction, self._law)
        b.consts = cm
        ks, fo, kst, tauo, bt, e0, e, e2, L0, L1 = cm._local
        b.coeffs = (
            *ks[0].tolist(),
            *ks[1].tolist(),
            *fo.tolist(),
            *kst.tolist(),
            float(tauo),
            float(bt),
            float(e0),
            *e.tolist(),
            float(e2),
            *np.asarray(L0, float).tolist(),
            float(L1),
            o0,
            o1,
            1.0 / b.m,
            1.0 / b.J,
        )

    def _coulomb_acc(self, b: _Body) -> Callable:
        return _coulomb_acc(b.sset.geom, b.V_A, self.mu * b.W, b.m, b.J)

    # ------------------------------------------------------------------ cell forces
    def _per_cell(self, b: _Body, geom, V_A: np.ndarray, s) -> np.ndarray:
        P, o = geom.P, geom.origin
        x, y, _, vx, vy, w = s
        u = np.empty_like(P)
        u[:, 0] = vx + w * (y - P[:, 1])
        u[:, 1] = vy + w * (P[:, 0] - x)
        if self.friction == "no-slip":
            kf, bn = self._law
            return kf * V_A - bn * u
        N = b.W * (geom.M @ np.array([1.0, x - o[0], y - o[1]]))
        if self.friction == "viscous":
            return self.mu * (V_A - u) * N[:, None]
        return self.mu * np.sign(V_A - u) * N[:, None]

    def _compute_cell_forces(self) -> None:
        """Step-averaged traction of every carrying cell (RK4 weights; see
        :func:`_rk4_moments` for the viscous model, stage by stage otherwise)."""
        cf = self._cf_w
        prev = self._cf_idx  # the row sets written by the last call
        written = []
        viscous = self.friction == "viscous"
        for b in self._bodies:
            kept = b.stages
            for j, (sset, coeffs, V_A, s0, h) in enumerate(b.substeps):
                if h <= 0.0:
                    continue
                geom = sset.geom
                if viscous:
                    scale = self.mu * b.W / self.dt
                    if kept is not None and kept[0] == j:
                        m = _stage_moments(kept[1], h, coeffs[17], coeffs[18], scale)
                    else:
                        m = _rk4_moments(s0, h, coeffs, scale)
                    Mm = geom.M @ m
                    f = V_A * Mm[:, :1]
                    f -= Mm[:, 1:3]
                    f += sset.perp * Mm[:, 3:]
                else:
                    if self.friction == "coulomb":
                        acc = _coulomb_acc(geom, V_A, self.mu * b.W, b.m, b.J)
                    else:
                        acc = _lifted_acc(coeffs)
                    _, st = _rk4_stages(s0, h, acc)
                    f = self._per_cell(b, geom, V_A, st[0]) + self._per_cell(b, geom, V_A, st[3])
                    f += 2.0 * (
                        self._per_cell(b, geom, V_A, st[1]) + self._per_cell(b, geom, V_A, st[2])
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
        self._cf_idx = tuple(act for act, _ in written)
        self._cf_valid = True


def _viscous_map(ss: _SupportSet, c: float):
    """Per support set: ``(c, A, (c calX_M, origin))`` with ``A`` (2 n_A, 9) such that
    ``V_A.reshape(-1) @ A`` = ``c [V_A^T M (2 rows of 3), R M (3)]``, ``R_i = P_i x V_i``
    relative to the origin (eq. 18 / 23)."""
    geom = ss.geom
    M = geom.M
    Pc = geom.Pc
    n = len(M)
    A = np.zeros((2 * n, 9))
    A[0::2, 0:3] = M
    A[1::2, 3:6] = M
    A[0::2, 6:9] = -Pc[:, 1:2] * M  # R_i = Pc_x V_y - Pc_y V_x
    A[1::2, 6:9] = Pc[:, 0:1] * M
    A *= c
    x0, x1, x2 = (c * geom.calX_M).tolist()
    o0, o1 = geom.origin.tolist()
    return (c, A, (x0, x1, x2, o0, o1))


def _rk4_moments(s, h, c, scale: float) -> np.ndarray:
    """The RK4 step of :func:`_rk4` from ``s`` (same stages, same arithmetic), reduced to
    what the step-averaged viscous traction of the carrying cells needs.

    Cell i carries ``N_i = W M_i . z`` (eq. 13, ``z = (1, X - o_x, Y - o_y)``) and is
    dragged at ``V_i - u_i`` with ``u_i = (v_x - omega (P_iy - y), v_y + omega (P_ix - x))``
    the object's velocity at the cell (eq. 14), so its RK4-weighted mean over the step,
    ``F_i = sum_s w_s mu N_i(s) (V_i - u_i(s))`` with ``w = (1, 2, 2, 1) h / (6 dt)``, is

        F_i = mu W [ V_i (M_i . m_1) - M_i . (m_x, m_y) + (P_iy - o_y, o_x - P_ix) (M_i . m_w) ]

    with the stage moments ``m_q = sum_s w_s z_s q_s`` of ``q = 1``,
    ``q_x = v_x + omega (Y - o_y)``, ``q_y = v_y - omega (X - o_x)`` and ``q = omega``.
    Returns the (3, 4) matrix ``[m_1, m_x, m_y, m_w]`` times ``scale`` (= mu W / dt), so
    that ``M @ result`` gives all four dot products at once for every cell: one small
    matrix product per step instead of four per-cell evaluations of eq. 13-14."""
    ox, oy = c[17], c[18]
    return _stage_moments(_rk4_keep(s, h, c)[1], h, ox, oy, scale)


def _stage_moments(stages, h: float, ox: float, oy: float, scale: float) -> np.ndarray:
    """The (3, 4) stage moments of :func:`_rk4_moments` from the stage values kept by
    :func:`_rk4_keep` (positions relative to the support origin ``(ox, oy)``)."""
    (x1, y1, vx, vy, w, x2, y2, vx2, vy2, w2, x3, y3, vx3, vy3, w3, x4, y4, vx4, vy4, w4) = stages
    X1, Y1, X2, Y2 = x1 - ox, y1 - oy, x2 - ox, y2 - oy
    X3, Y3, X4, Y4 = x3 - ox, y3 - oy, x4 - ox, y4 - oy
    o1 = h / 6.0 * scale
    o2 = 2.0 * o1
    Z = np.array(
        [
            [o1, o2, o2, o1],
            [o1 * X1, o2 * X2, o2 * X3, o1 * X4],
            [o1 * Y1, o2 * Y2, o2 * Y3, o1 * Y4],
        ]
    )
    Q = np.array(
        [
            [1.0, vx + w * Y1, vy - w * X1, w],
            [1.0, vx2 + w2 * Y2, vy2 - w2 * X2, w2],
            [1.0, vx3 + w3 * Y3, vy3 - w3 * X3, w3],
            [1.0, vx4 + w4 * Y4, vy4 - w4 * X4, w4],
        ]
    )
    return Z @ Q


_MONO_PAIRS = tuple((i, j) for i in range(5) for j in range(i, 5))  # z_i z_j, i <= j
_MONO_I, _MONO_J = (np.array(v) for v in zip(*_MONO_PAIRS, strict=True))
_MONO_HALF = np.where(_MONO_I == _MONO_J, 0.5, 1.0)


def _sym(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Coefficients of ``(a.z)(b.z)`` on the monomials ``z_i z_j``, i <= j (rows of a, b)."""
    return (a[:, _MONO_I] * b[:, _MONO_J] + a[:, _MONO_J] * b[:, _MONO_I]) * _MONO_HALF


def _chunk_operators(c, h: float, m: int):
    """Operators of m RK4 steps of the viscous constants-of-motion ODE (advance()).

    Translation is linear and autonomous (eq. 18: ``m Xddot = k_s X + f_o - mu W Xdot``,
    no omega or theta in it), so one RK4 step is the affine map
    ``z -> Phi z`` on ``z = (X - o, Y - o, vx, vy, 1)`` with
    ``Phi = I + h/6 A (S1 + 2 S2 + 2 S3 + S4)``, ``S1 = I``, ``S2 = I + h/2 A S1``,
    ``S3 = I + h/2 A S2``, ``S4 = I + h A S3`` (the stage states are ``S_i z``).
    The torque terms of eq. 23 at a stage, ``a = (tau_o + k_stau.X - X x (k_s X + f_o))
    / J`` and the damping ``c = (e0 + e.X + e2 |X|^2) / J``, are quadratic in the
    stage's X, hence quadratic forms ``z^T H z`` in the step's start state.
    Returns ``Phi^1 .. Phi^m`` (by doubling) stacked as a (5m, 5) matrix whose row
    ``c m + k`` is row c of ``Phi^(k+1)``, and the
    coefficients (8, 15) of a_1..a_4, c_1..c_4 on the monomials ``z_i z_j`` (i <= j).
    """
    (k00, k01, k10, k11, f0, f1, q0, q1, t0, bt, e0, ex, ey, e2, l0, l1, l2, _ox, _oy, im, iJ) = c
    if l0 or l1 or l2:  # pragma: no cover - only the viscous model is advanced in bulk
        raise ValueError("friction: bulk advance needs the viscous model")
    A = np.zeros((5, 5))
    A[0, 2] = A[1, 3] = 1.0
    A[2, :] = (k00 * im, k01 * im, -bt * im, 0.0, f0 * im)
    A[3, :] = (k10 * im, k11 * im, 0.0, -bt * im, f1 * im)
    eye = np.eye(5)
    S2 = eye + 0.5 * h * A
    S3 = eye + 0.5 * h * A @ S2
    S4 = eye + h * A @ S3
    Phi = eye + (h / 6.0) * A @ (eye + 2.0 * S2 + 2.0 * S3 + S4)
    # Pk[c, k] is row c of Phi^(k+1), so that (Pk.reshape(5 m, 5) @ z).reshape(5, m)
    # has the states after 1..m steps as columns; doubling: Phi^(s+j) = Phi^s Phi^j,
    # one (5 x 5) @ (5 x 5 j) product per doubling
    Pk = np.empty((5, m, 5))
    Pk[:, 0] = Phi
    size = 1
    while size < m:
        nxt = min(2 * size, m)
        k = nxt - size
        Pk[:, size:nxt] = (Pk[:, size - 1] @ Pk[:, :k].reshape(5, 5 * k)).reshape(5, k, 5)
        size = nxt
    # quadratic forms: p = p0 + p1 X + p2 Y + p11 X^2 + p12 X Y + p22 Y^2 with
    # X = u.z, Y = v.z (u, v: the first two rows of the stage map); on the monomial
    # z_i z_j (i <= j) the product (a.z)(b.z) has the coefficient _sym(a, b)
    U = np.stack([eye[0], S2[0], S3[0], S4[0]])
    Vv = np.stack([eye[1], S2[1], S3[1], S4[1]])
    E4 = np.tile(eye[4], (4, 1))
    one, mX, mY, mXX, mXY, mYY = _sym(
        np.concatenate([E4, U, Vv, U, U, Vv]), np.concatenate([E4, E4, E4, U, Vv, Vv])
    ).reshape(6, 4, 15)
    Cq = np.empty((8, 15))
    Cq[:4] = t0 * one + (q0 - f1) * mX + (q1 + f0) * mY - k10 * mXX + (k00 - k11) * mXY
    Cq[:4] += k01 * mYY
    Cq[4:] = e0 * one + ex * mX + ey * mY + e2 * (mXX + mYY)
    Cq *= iJ
    return Pk.reshape(5 * m, 5), Cq


def _linear_recurrence(alpha: np.ndarray, beta: np.ndarray, w0: float, out=None) -> np.ndarray:
    """``w[0] = w0, w[k+1] = alpha[k] w[k] + beta[k]`` for k < m; returns w (m + 1,).

    ``w[k] = C[k] (w0 + sum_{j<k} beta[j] / C[j+1])`` with ``C = cumprod(alpha)``
    (``C[0] = 1``): two cumulative sums over the whole run when C stays well inside
    the floating-point range, else blocked (the block start values carried in a short
    scalar loop; RK4's amplification factor of a damped mode is > 0.27, so a block of
    256 cannot underflow: 0.27^256 ~ 1e-146).
    """
    m = len(alpha)
    if out is None:
        out = np.empty(m + 1)
    out[0] = w0
    C = np.cumprod(alpha)
    if m and C.min() > 1e-200 and C.max() < 1e200:
        np.cumsum(beta / C, out=out[1:])
        out[1:] += w0
        out[1:] *= C
        return out
    B = _SCAN_BLOCK
    nb = -(-m // B)
    if m == nb * B:
        a = alpha.reshape(nb, B)
        bb = beta.reshape(nb, B)
    else:
        a = np.ones(nb * B)
        bb = np.zeros(nb * B)
        a[:m] = alpha
        bb[:m] = beta
        a = a.reshape(nb, B)
        bb = bb.reshape(nb, B)
    C = np.cumprod(a, axis=1)
    L = np.cumsum(bb / C, axis=1)
    L *= C  # block solution from a zero start
    cl = C[:, -1].tolist()
    ll = L[:, -1].tolist()
    starts = [0.0] * nb
    w = float(w0)
    for i in range(nb):
        starts[i] = w
        w = cl[i] * w + ll[i]
    C *= np.array(starts)[:, None]
    C += L
    out[1:] = C.ravel()[:m]
    return out


def _coulomb_acc(geom, V_A: np.ndarray, cW: float, m: float, J: float) -> Callable:
    """Coulomb RHS (eq. 24): cached eq. 13 matrix, slip signs evaluated at every stage."""
    P, M, o = geom.P, geom.M, geom.origin
    im, iJ = 1.0 / m, 1.0 / J

    def acc(s):
        x, y, _, vx, vy, w = s
        N = M @ np.array([1.0, x - o[0], y - o[1]])
        rx = P[:, 0] - x
        ry = P[:, 1] - y
        fx = cW * np.sign(V_A[:, 0] - (vx - w * ry)) * N
        fy = cW * np.sign(V_A[:, 1] - (vy + w * rx)) * N
        return (float(fx.sum()) * im, float(fy.sum()) * im, float(rx @ fy - ry @ fx) * iJ)

    return acc


def _lifted_acc(c) -> Callable:
    """The lifted right-hand side of :func:`_rk4` as a function of a state tuple."""
    (k00, k01, k10, k11, f0, f1, q0, q1, t0, bt, e0, ex, ey, e2, l0, l1, l2, ox, oy, im, iJ) = c

    def acc(s):
        x, y, _, vx, vy, w = s
        X = x - ox
        Y = y - oy
        Fx = k00 * X + k01 * Y + f0
        Fy = k10 * X + k11 * Y + f1
        Lx = l0 - l2 * X
        Ly = l1 - l2 * Y
        return (
            (Fx - bt * vx + w * Ly) * im,
            (Fy - bt * vy - w * Lx) * im,
            (
                t0
                + q0 * X
                + q1 * Y
                - (X * Fy - Y * Fx)
                - (Lx * vy - Ly * vx)
                - w * (e0 + ex * X + ey * Y + e2 * (X * X + Y * Y))
            )
            * iJ,
        )

    return acc


@dataclass
class Trajectory:
    """Result of :func:`simulate`.

    t : (T,) times; states : (T, k, 6) ``x, y, theta, vx, vy, omega``;
    n_supports : (T, k) cells carrying each object; status, stop_reason, stop_time :
    per object (see :class:`Plant`); n_support_changes : (k,) how often the constants
    were recomputed; names : object names; wall_time : seconds spent integrating.
    """

    t: np.ndarray
    states: np.ndarray
    n_supports: np.ndarray
    status: list[str]
    stop_reason: list[str | None]
    stop_time: list[float | None]
    n_support_changes: np.ndarray
    names: list[str] = field(default_factory=list)
    wall_time: float = 0.0

    def __len__(self) -> int:
        return len(self.t)

    @property
    def final(self) -> np.ndarray:
        """(k, 6) final states."""
        return self.states[-1]


def simulate(
    layout: ArrayLayout,
    objects: Sequence[RigidObject],
    poses,
    wheel_velocities,
    duration: float,
    mu: float,
    friction: str = "viscous",
    dt: float = 1e-3,
    motor=None,
    velocities=None,
    record_every: int = 1,
) -> Trajectory:
    """Simulate whole runs (paper §3.5).

    ``wheel_velocities`` is an (n_cells, 2) array (constant field: the constants of
    motion are computed once per support set) or ``callable(t, state) -> (n_cells, 2)``
    called at the start of every step with the (k, 6) state. ``record_every`` keeps
    every n-th step in the trajectory (the last state is always kept).
    """
    plant = Plant(layout, objects, poses, mu, friction, dt, motor, velocities)
    try:
        T = float(duration)
    except (TypeError, ValueError):
        raise ValueError(f"duration: must be a number, got {duration!r}") from None
    if not np.isfinite(T) or T < 0:
        raise ValueError(f"duration: must be non-negative and finite, got {duration!r}")
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ValueError(f"record_every: must be a positive integer, got {record_every!r}")
    n_steps = int(np.ceil(T / plant.dt - 1e-9))
    if callable(wheel_velocities):
        field_fn = wheel_velocities
        V_const = None
    else:
        V_const = np.array(wheel_velocities, dtype=float)
        if V_const.shape != (layout.n_cells, 2):
            raise ValueError(
                f"wheel_velocities: must have shape ({layout.n_cells}, 2) or be a callable, "
                f"got {V_const.shape}"
            )
        if not np.all(np.isfinite(V_const)):
            raise ValueError("wheel_velocities: must be finite")
        V_const.setflags(write=False)
    k = len(plant.objects)
    rec = list(range(0, n_steps + 1, record_every))
    if rec[-1] != n_steps:
        rec.append(n_steps)
    ts = np.empty(len(rec))
    states = np.empty((len(rec), k, 6))
    nsup = np.empty((len(rec), k), dtype=int)
    ts[0], states[0], nsup[0] = plant.t, plant.state, plant.n_supports
    j = 1
    t_wall = time.perf_counter()
    if V_const is not None:
        # constant field: Plant.advance (whole runs of steps at once between switches)
        n_main = (n_steps // record_every) * record_every
        if n_main:
            s_rec, n_rec = plant.advance(V_const, n_main, record_every=record_every)
            R = len(s_rec)
            ts[1 : R + 1] = plant._t0 + np.arange(1, R + 1) * record_every * plant.dt
            states[1 : R + 1] = s_rec
            nsup[1 : R + 1] = n_rec
            j = R + 1
        if n_steps > n_main:
            plant.advance(V_const, n_steps - n_main)
            ts[j], states[j], nsup[j] = plant.t, plant.state, plant.n_supports
    else:
        for i in range(1, n_steps + 1):
            plant.step(field_fn(plant.t, plant.state))
            if j < len(rec) and rec[j] == i:
                ts[j], states[j], nsup[j] = plant.t, plant.state, plant.n_supports
                j += 1
    wall = time.perf_counter() - t_wall
    return Trajectory(
        t=ts,
        states=states,
        n_supports=nsup,
        status=plant.status,
        stop_reason=plant.stop_reason,
        stop_time=plant.stop_time,
        n_support_changes=plant.n_support_changes,
        names=[o.name for o in plant.objects],
        wall_time=wall,
    )
