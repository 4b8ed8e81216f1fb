"""Coulomb friction with stick-slip per wheel axis: the friction kick and the step built on it.

Rules
-----
- Everything that decides the Coulomb traction of a step lives here: which wheel axes slide
  (eq. 24's direction rule: ``mu N_i`` against the slip) and which stick (a static force of
  at most ``mu N_i``, whatever keeps the slip at zero), the impulse every axis gives, and
  the step the integrator takes with them (:func:`stick_slip_step`).
- A kick is the unique minimiser of a strictly convex function (below), found exactly: the
  sticking axes have exactly zero slip at its end (no ``sign(0) = 0``, no chatter), the
  sliding ones the full ``mu N_i`` with the sign of their slip.
- Dissipation is structural, not numerical: on stopped wheels no kick can raise the kinetic
  energy, at any step size (the proof is below); the per-cell law of
  :mod:`plant.traction` (``mu N_i sign(slip)``) is what every sliding axis applies, and
  tests/test_plant_stick_slip.py checks the optimality conditions of every kick.

Theory of operation
-------------------
Per wheel axis k (cell i, axis x or y) the object's surface moves at ``a_k . w`` with
``w = (vx, vy, omega)``, ``a_k = (1, 0, -r_iy)`` or ``(0, 1, r_ix)`` and ``r_i = X_i - X_cm``
(eq. 14's surface velocity); the slip is ``s_k = V_k - a_k . w``. Coulomb's law per axis is
set valued: ``f_k = mu N_i sign(s_k)`` while ``s_k != 0`` (eq. 24) and any
``f_k in [-mu N_i, mu N_i]`` while ``s_k = 0`` (stiction).

*Kick.* Over a time h with the normal forces N (eq. 13) and the lever arms r held, the
implicit (Moreau) step ``M (w+ - w) = sum_k lambda_k a_k``, ``lambda_k in c_k Sign(s_k(w+))``,
``c_k = h mu N_i``, ``M = diag(m, m, J)``, is the stick-slip linear complementarity problem of
the support set, and its solution is the unique minimiser of

    F(w+) = 1/2 (w+ - w)^T M (w+ - w) + sum_k c_k |V_k - a_k . w+|

(maximal dissipation). On stopped wheels (V = 0) the optimality condition gives
``w+^T M (w+ - w) = sum_k lambda_k a_k . w+ = -sum_k c_k |a_k . w+| <= 0``, hence
``|w+|_M^2 <= |w|_M^2 - |w+ - w|_M^2``: the kinetic energy never increases.

*Step.* Velocity-Verlet splitting: a kick of h/2 with N and r at X_k, a drift of
``(X, theta)`` by ``h w_(k+1/2)``, a kick of h/2 at X_(k+1). While every axis slides with a
fixed sign the force depends on the position only (eq. 25/26) and this is the Stormer-Verlet
step: second order and symplectic, so eq. 25's undamped oscillation neither decays nor
grows; a constant acceleration (a box sliding on stopped wheels, a uniform field from rest)
is integrated exactly. A stick or slip event inside a step is reached by the kick that
crosses it, with its exact outcome (zero slip, the static force the constraint needs,
checked against ``mu N_i``) and a position error of order ``mu g h^2``. Locating those
events inside the step is not needed for that, and would turn every stick phase into a
differential-algebraic problem whose active constraints change with the wheel speeds.

*Solver.* In the coordinates ``M^(1/2) w`` the problem is ``min 1/2 |w - v|^2 + sum_k c_k
|A_k w - b_k|`` in three dimensions, a convex piecewise quadratic. From ``w = v`` a primal
active-set iteration alternates (1) the Newton step on the current face (the sticking set
S: ``A_S w = b_S``, the other axes with their slip signs fixed) with an exact line search
along it (the derivative along a ray is piecewise linear and increasing: its breakpoints are
the axes whose slip crosses zero, where the search may stop, i.e. stick), and (2) at a face
minimiser, the test that the static impulse it needs, ``y = A_S^T rho``, is within the
friction limits: ``y`` must lie in the zonotope ``{A_S^T rho : |rho_k| <= c_k}``, decided
exactly by its facets (parallel axes -- a lattice row -- grouped first); a violated facet
normal is a descent direction that releases the axes which cannot stick. Every iteration
decreases F; the iteration ends at the minimiser in a few steps.

The static impulses of the sticking axes (the wheels' load while they stick) are the ones of
least ``sum rho_k^2 / c_k`` that the constraint needs: each axis carries a share
proportional to its normal force, within its limit.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["StickSlip", "kick", "stick_slip_step"]

MAX_ITERS = 64
"""Active-set iterations of one kick (a handful are used)."""
_REL = 1e-12  # relative tolerance of "on a hyperplane" (slip zero) and of the limits


class StickSlip:
    """The data of the Coulomb step on one support set and one set of wheel speeds:
    ``StickSlip(geom, V_A, cW, m, J)`` (``geom``: the
    :class:`plant.constants_of_motion.SupportGeometry` of the carrying cells; ``V_A``
    their wheel speeds (n, 2); ``cW = mu W``). Used as the integrator's right-hand side
    slot for the Coulomb model: :func:`stick_slip_step` reads it."""

    __slots__ = ("M", "P", "b", "isJ", "ism", "mu", "o", "sJ", "sm")

    def __init__(self, geom, V_A: np.ndarray, cW: float, m: float, J: float) -> None:
        self.P = geom.P
        self.M = geom.M
        self.o = geom.origin
        self.b = np.concatenate([V_A[:, 0], V_A[:, 1]])  # x axes, then y axes
        self.mu = cW  # the normal forces are W M [1; X - o]: mu N = mu W (M z)
        self.sm = math.sqrt(m)
        self.sJ = math.sqrt(J)
        self.ism = 1.0 / self.sm
        self.isJ = 1.0 / self.sJ

    def axes(self, x: float, y: float, h: float) -> tuple[np.ndarray, np.ndarray]:
        """The scaled axis rows A (2 n, 3) and the kick bounds c (2 n,) = h mu N at the CM
        position (x, y)."""
        n = len(self.P)
        rx = self.P[:, 0] - x
        ry = self.P[:, 1] - y
        A = np.zeros((2 * n, 3))
        A[:n, 0] = self.ism
        A[:n, 2] = -ry * self.isJ
        A[n:, 1] = self.ism
        A[n:, 2] = rx * self.isJ
        N = self.M @ np.array([1.0, x - self.o[0], y - self.o[1]])
        np.maximum(N, 0.0, out=N)
        c = (h * self.mu) * N
        return A, np.concatenate([c, c])

    def kick(self, x: float, y: float, vx: float, vy: float, w: float, h: float):
        """One kick of length h at the CM position (x, y) from the velocity (vx, vy, w):
        ``(vx+, vy+, w+, impulses (n, 2))`` (impulse of every wheel axis, N s)."""
        A, c = self.axes(x, y, h)
        v = np.array([vx * self.sm, vy * self.sm, w * self.sJ])
        z, lam = kick(v, A, self.b, c)
        n = len(self.P)
        imp = np.empty((n, 2))
        imp[:, 0] = lam[:n]
        imp[:, 1] = lam[n:]
        return float(z[0]) * self.ism, float(z[1]) * self.ism, float(z[2]) * self.isJ, imp


def stick_slip_step(s: tuple, h: float, ss: StickSlip) -> tuple[tuple, tuple]:
    """One Coulomb step of length h from the state s (module docstring: kick h/2, drift h,
    kick h/2). Returns ``(new state, (impulses of the first kick, of the second))`` -- the
    second item takes the place of RK4's stage values (:func:`plant.dynamics.rk4`) for the
    cell forces."""
    x, y, th, vx, vy, w = s
    h2 = 0.5 * h
    vx, vy, w, i1 = ss.kick(x, y, vx, vy, w, h2)
    x += h * vx
    y += h * vy
    th += h * w
    vx, vy, w, i2 = ss.kick(x, y, vx, vy, w, h2)
    return (x, y, th, vx, vy, w), (i1, i2)


# --------------------------------------------------------------------------- the kick


def kick(v: np.ndarray, A: np.ndarray, b: np.ndarray, c: np.ndarray):
    """``argmin_w 1/2 |w - v|^2 + sum_k c_k |A_k . w - b_k|`` (3-D, ``c >= 0``) and the
    impulses ``lam`` (K,) with ``w - v = A^T lam``, ``|lam_k| <= c_k``,
    ``lam_k = c_k sign(b_k - A_k w)`` where that slip is not zero (module docstring)."""
    live = c > 0.0
    if not live.all():
        lam = np.zeros(len(b))
        idx = np.flatnonzero(live)
        if idx.size == 0:
            return v.copy(), lam
        w, lam[idx] = kick(v, A[idx], b[idx], c[idx])
        return w, lam
    norms = np.sqrt(np.einsum("ij,ij->i", A, A))
    babs = np.abs(b)
    nmax = float(norms.max())
    scale_v = float(np.abs(v).max()) + float(babs.max()) * nmax
    w = v.copy()
    for _ in range(MAX_ITERS):
        g = A @ w - b
        S = np.abs(g) <= _REL * (babs + norms * float(np.abs(w).max())) + 1e-300
        sig = np.sign(g)
        anyS = bool(S.any())
        if anyS:
            sig[S] = 0.0
        z = v - A.T @ (c * sig)  # minimiser of the smooth part on the current signs
        wf = _face_point(A[S], b[S], z) if anyS else z
        d = wf - w
        if float(np.abs(d).max()) > 1e-13 * scale_v:
            t = _line_search(w, d, v, A, b, c)
            if t > 0.0:
                w = wf if t == 1.0 else w + t * d
                continue
        w = wf  # the face's minimiser, to rounding: snap (exact stick)
        if not anyS:
            break
        y = w - z  # the static impulse the sticking axes must give: y = A_S^T rho
        if float(np.abs(y).max()) <= 1e-14 * scale_v:
            break
        dd = _zonotope_descent(A[S], c[S], y)
        if dd is None:
            break
        t = _line_search(w, dd, v, A, b, c)
        if t <= 0.0:  # pragma: no cover - rounding at the limit: accept
            break
        w = w + t * dd
    g = A @ w - b
    S = np.abs(g) <= _REL * (babs + norms * float(np.abs(w).max())) + 1e-300
    lam = -c * np.sign(g)
    if S.any():
        lam[S] = 0.0
        y = (w - v) - A.T @ lam
        if float(np.abs(y).max()) > 1e-14 * scale_v:
            lam[S] = _static_impulses(A[S], c[S], y)
    return w, lam


def _face_point(AS: np.ndarray, bS: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The point of the face ``AS w = bS`` closest to z (the face is consistent)."""
    ev, E = np.linalg.eigh(AS.T @ AS)
    keep = ev > 1e-12 * ev[2]
    Er = E[:, keep]
    wp = Er @ ((Er.T @ (AS.T @ bS)) / ev[keep])  # least-norm solution
    if keep.all():
        return wp
    En = E[:, ~keep]  # the face's free directions
    return wp + En @ (En.T @ (z - wp))


def _line_search(w, d, v, A, b, c) -> float:
    """Exact minimiser t >= 0 of ``phi(t) = 1/2 |w + t d - v|^2 + sum c |A (w + t d) - b|``.

    ``phi'`` is piecewise linear and increasing (slope ``|d|^2`` between breakpoints, a jump
    of ``2 c_k |q_k|`` at the breakpoint ``-g_k / q_k`` of axis k): the first point where it
    reaches zero, inside a piece or at a breakpoint (an axis sticks there)."""
    g = A @ w - b
    q = A @ d
    dd = float(d @ d)
    if not dd > 0.0:  # a step below the floating-point range: nowhere to go
        return 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        tb = -g / q
    # sign of each term just after t = 0
    sg = np.sign(g)
    zero = sg == 0.0
    sg[zero] = np.sign(q[zero])
    slope0 = float((w - v) @ d) + float((c * q * sg).sum())
    if slope0 >= 0.0:
        return 0.0
    ahead = np.flatnonzero((tb > 0.0) & np.isfinite(tb) & ~zero & (q != 0.0))
    if ahead.size:
        order = ahead[np.argsort(tb[ahead], kind="stable")]
        ts = tb[order]
        jumps = 2.0 * c[order] * np.abs(q[order])
    else:
        ts = np.zeros(0)
        jumps = np.zeros(0)
    base = slope0  # phi'(t) = base + t dd on the current piece
    for tk, jk in zip(ts.tolist(), jumps.tolist(), strict=True):
        t_root = -base / dd
        if t_root <= tk:
            return t_root
        base += jk  # phi' just after the breakpoint: base + tk dd
        if base + tk * dd >= 0.0:
            return tk
    return -base / dd


def _groups(AS: np.ndarray, cS: np.ndarray):
    """Unit directions (g, 3) of the rows of AS with parallel rows merged, each with its
    weight ``sum c_k |A_k|``; ``member`` (|S|,) the group of each row and ``sgn`` its
    orientation in it."""
    norms = np.sqrt((AS * AS).sum(axis=1))
    Un = AS / norms[:, None]
    dirs: list[np.ndarray] = []
    weights: list[float] = []
    member = np.empty(len(AS), dtype=np.int64)
    sgn = np.empty(len(AS))
    for k in range(len(AS)):
        u = Un[k]
        for j, e in enumerate(dirs):
            dot = float(u @ e)
            if abs(dot) > 1.0 - 1e-12:
                member[k] = j
                sgn[k] = 1.0 if dot > 0 else -1.0
                weights[j] += float(cS[k] * norms[k])
                break
        else:
            member[k] = len(dirs)
            sgn[k] = 1.0
            dirs.append(u)
            weights.append(float(cS[k] * norms[k]))
    return np.array(dirs), np.array(weights), member, sgn


def _zonotope_descent(AS: np.ndarray, cS: np.ndarray, y: np.ndarray):
    """None if ``y`` is in ``{AS^T rho : |rho_k| <= c_k}`` (the sticking axes can give it),
    else a direction along which F decreases (a violated facet's normal, signed)."""
    D, C, _, _ = _groups(AS, cS)
    normals = _facet_normals(D)
    h = np.abs(normals @ D.T) @ C  # support function of the zonotope at each normal
    p = normals @ y
    viol = np.abs(p) - h
    k = int(np.argmax(viol))
    if viol[k] <= 10.0 * _REL * (float(C.sum()) + float(np.abs(y).max())):
        return None
    return -math.copysign(1.0, p[k]) * normals[k]


def _facet_normals(D: np.ndarray) -> np.ndarray:
    """Unit normals of the facets of the zonotope generated by the unit directions D (g, 3)
    within their span (rank 3: cross products of pairs; rank 2: in-plane normals of each
    generator, plus the plane's normal; rank 1: the direction and its complement)."""
    g = len(D)
    s = np.linalg.svd(D, compute_uv=False)
    r = int((s > 1e-10 * s[0]).sum())
    if r == 3:
        i, j = np.triu_indices(g, 1)
        n = np.cross(D[i], D[j])
        ln = np.sqrt((n * n).sum(axis=1))
        keep = ln > 1e-12
        return n[keep] / ln[keep, None]
    _, _, Vt = np.linalg.svd(D)
    off = Vt[r:]  # directions out of the span: y must have no component there
    if r == 2:
        p = off[0]
        n = np.cross(p[None, :], D)
        n /= np.sqrt((n * n).sum(axis=1))[:, None]
        return np.vstack([n, off])
    return np.vstack([D[:1], off])


def _static_impulses(AS: np.ndarray, cS: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Impulses rho (|S|,) of the sticking axes with ``AS^T rho = y`` and ``|rho_k| <= c_k``:
    per group of parallel axes the least ``sum rho_j^2 / C_j`` that gives y (clamping the
    groups at their limits in turn), shared within a group in proportion to ``c_k``."""
    D, C, member, sgn = _groups(AS, cS)
    g = len(D)
    rho = np.zeros(g)
    free = np.ones(g, dtype=bool)
    rest = y.astype(float).copy()
    for _ in range(g + 1):
        F = np.flatnonzero(free)
        if F.size == 0:
            break
        Df = D[F]
        Cw = C[F]
        G = (Df.T * Cw) @ Df  # (3, 3)
        sol = Cw * (Df @ (np.linalg.pinv(G, rcond=1e-12) @ rest))
        over = np.abs(sol) - C[F]
        k = int(np.argmax(over))
        if over[k] <= _REL * max(float(C.max()), 1e-300):
            rho[F] = sol
            break
        j = F[k]
        rho[j] = math.copysign(C[j], sol[k])
        free[j] = False
        rest = rest - rho[j] * D[j]
    if float(np.abs(D.T @ rho - y).max()) > 1e-9 * (float(np.abs(y).max()) + 1e-300):
        from scipy.optimize import lsq_linear  # rare: the clamping order was not right

        rho = lsq_linear(D.T, y, bounds=(-C, C), method="bvls").x
    frac = np.divide(rho, C, out=np.zeros(g), where=C > 0)
    # row k of AS = sgn_k norms_k D_member: its impulse is sgn_k c_k frac_member
    return sgn * cS * frac[member]
