"""Normal forces on spring supports, eq. 8-13, with lift-off.

Theory of operation
-------------------
Each supporting cell is a linear spring under a rigid, flat-bottomed object (paper
§2.2). Vertical and tipping equilibrium (eq. 3-5) plus the compatibility of the
spring compressions with the plane of the bottom (eq. 6-7) give the linear system
eq. 8, ``A [N; c; b; a] = [0; W; W x_cm; W y_cm]``, whose solution is eq. 13:

    N^T = B^T (B B^T)^-1 W [1; x_cm; y_cm],     B = [1 ... 1; x_1 ... x_n; y_1 ... y_n]

(eq. 10). We evaluate it in coordinates centred on the CM (``X_i - X_cm``), where the
right-hand side is ``W [1; 0; 0]``: the result is the same (eq. 13 is translation
invariant) and much better conditioned on large arrays.

Lift-off (remark after eq. 13): a spring cannot pull, so cells with N_i < 0 are removed
and the rest re-solved until all forces are non-negative. A removed cell is re-engaged
if the plane of the bottom of the object (eq. 7: ``N_i = -(c + b x_i + a y_i)`` is the
would-be compression) comes down on it again. The consistent support set is exactly
the minimiser of the convex function
``F(p) = 1/2 sum_i max(0, -B_i p)^2 + [W, 0, 0] p`` over the plane parameters
``p = (c, b, a)`` (its gradient is eq. 3-5 with N_i = max(0, -B_i p)); we minimise it
by Newton's method on the active set (the "remove negatives, re-solve, re-engage"
loop) with an exact line search on the derivative of F, which terminates in a few
iterations. The stopping rule is the optimality test itself: the exact eq. 12 plane of
a trial set leaves no carrying cell below ``-LIFTOFF_TOL W`` and compresses no lifted
cell by more than that. (Comparing objective values, as an Armijo test does, cannot
work near a lift-off boundary: the decrease of F there is far below the rounding of F,
so a cell sitting exactly at N_i = 0 -- which is where the integrator's switch search
stops -- used to make the loop run out and report a spurious tip-off.)

A solution with N >= 0 exists iff the CM lies in the convex hull of the supports
(Farkas); this is checked first. :class:`TipOffError` (a ``ValueError``) is raised,
with a ``.reason``, for fewer than 3 supports, colinear supports (B of rank < 3,
eq. 12) or a CM outside (or on the edge of) the convex hull of the supports: in all
of these the object is not carried and tips off. A ``LinAlgError`` never escapes.
"""

from __future__ import annotations

import numpy as np

from ._checks import cell_positions, vec2
from ._checks import weight as as_weight

__all__ = ["LIFTOFF_TOL", "TipOffError", "normal_forces", "solve_normal_forces", "support_matrix"]

_COLINEAR_RTOL = 1e-9  # smallest/largest principal extent below which supports are colinear
_HULL_ATOL = 1e-12  # m; CM must be at least this far inside the hull (angular test)
LIFTOFF_TOL = 1e-13
"""Per unit weight: a cell with ``|N_i| <= LIFTOFF_TOL * W`` is at the lift-off boundary
and may be reported either carrying (N_i = 0) or lifted (the KKT test of the solver)."""


class TipOffError(ValueError):
    """The supports cannot carry the object; ``.reason`` says why, ``.kind`` is one of
    ``"too_few"``, ``"colinear"``, ``"outside_hull"``."""

    def __init__(self, reason: str, kind: str = "outside_hull") -> None:
        super().__init__(reason)
        self.reason = reason
        self.kind = kind


def _check_carriable(Pc: np.ndarray) -> None:
    """Raise TipOffError unless the origin (the CM) is strictly inside the hull of ``Pc``."""
    n = len(Pc)
    if n < 3:
        raise TipOffError(f"fewer than 3 supports (n={n}): the object tips off", "too_few")
    d = Pc - Pc.mean(axis=0)
    sxx, syy, sxy = (d[:, 0] ** 2).sum(), (d[:, 1] ** 2).sum(), (d[:, 0] * d[:, 1]).sum()
    tr = sxx + syy
    disc = np.sqrt(max(0.25 * (sxx - syy) ** 2 + sxy * sxy, 0.0))
    lmax = 0.5 * tr + disc
    lmin = 0.5 * tr - disc
    if lmax <= 0.0 or lmin <= (_COLINEAR_RTOL**2) * lmax:
        raise TipOffError(
            f"the {n} supports are colinear (B has rank < 3, eq. 12): the object tips off",
            "colinear",
        )
    r = np.hypot(Pc[:, 0], Pc[:, 1])
    # A support directly below the CM does not decide by itself: the CM is strictly
    # inside the hull iff it is strictly inside the hull of the other supports, or that
    # cell is interior; the gap test on the other supports covers both.
    far = r > _HULL_ATOL
    if far.sum() < 2:
        raise TipOffError(
            "centre of mass is at a corner of the convex hull of the supports: the object tips off",
            "outside_hull",
        )
    Pc, r = Pc[far], r[far]
    ang = np.sort(np.arctan2(Pc[:, 1], Pc[:, 0]))
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
    # The CM is strictly inside the hull iff every closed half-plane through it holds a
    # support, i.e. the largest angular gap between supports seen from it is < pi.
    # The margin keeps the final support set well conditioned (distance ~ r * margin).
    margin = _HULL_ATOL / float(r.max())
    if gaps.max() >= np.pi - margin:
        raise TipOffError(
            "centre of mass is outside (or on the edge of) the convex hull of the "
            "supports: the object tips off",
            "outside_hull",
        )


def _plane_solve(Bt: np.ndarray, mask: np.ndarray, W: float) -> np.ndarray:
    """Plane parameters p = -(B_A B_A^T)^-1 W e1 for the active rows (eq. 12, lower part)."""
    BA = Bt[mask]
    H = BA.T @ BA
    rhs = np.array([W, 0.0, 0.0])
    if BA.shape[0] >= 3:
        try:
            lam = np.linalg.eigvalsh(H)  # H is symmetric: cond = largest / smallest
            cond = lam[2] / lam[0] if lam[0] > 0.0 else np.inf
            if np.isfinite(cond) and cond < 1e14:
                return -np.linalg.solve(H, rhs)
        except np.linalg.LinAlgError:
            pass
    return -np.linalg.lstsq(H + 1e-300 * np.eye(3), rhs, rcond=None)[0]


def _line_search(Bt: np.ndarray, p: np.ndarray, d: np.ndarray, W: float) -> float:
    """Exact line search on the convex hinge objective along ``p + t d``, ``t in (0, 1]``.

    ``phi(t) = F(p + t d)`` is a convex piecewise quadratic; its derivative
    ``phi'(t) = W d_0 - sum_i max(0, pen_i - t s_i) s_i`` (``pen = -B p``, ``s = B d``)
    is non-decreasing and piecewise linear with breakpoints ``pen_i / s_i``. We return
    1 if ``phi'(1) <= 0``, else the root of ``phi'`` (exact: linear between
    breakpoints). Working on the derivative instead of comparing objective values
    (an Armijo test) keeps the search exact when the steps are tiny: near a lift-off
    boundary the decrease of F is far below the rounding error of F itself.
    """
    pen = -(Bt @ p)
    s = Bt @ d

    def dphi(t):
        return W * d[0] - float(np.maximum(pen - t * s, 0.0) @ s)

    g0 = dphi(0.0)
    g1 = dphi(1.0)
    # rounding level of phi' (its terms cancel at the minimiser)
    eps = 1e-12 * (W * abs(float(d[0])) + float(np.abs(pen * s).sum()))
    if g1 <= eps or g0 >= -eps:
        return 1.0  # the whole Newton step (or no descent left at rounding level)
    with np.errstate(divide="ignore", invalid="ignore"):
        bp = pen / s
    bp = np.unique(bp[np.isfinite(bp) & (bp > 0.0) & (bp < 1.0)])
    ts = np.concatenate([[0.0], bp, [1.0]])
    gs = np.array([dphi(t) for t in ts])
    j = int(np.argmax(gs >= 0.0))  # first point with phi' >= 0 (j >= 1 as g0 < 0)
    ta, tb, ga, gb = ts[j - 1], ts[j], gs[j - 1], gs[j]
    t = tb if gb == ga else ta + (tb - ta) * (-ga) / (gb - ga)
    return float(min(max(t, 1e-300), 1.0))


def _kkt_violation(pen: np.ndarray, mask: np.ndarray) -> float:
    """How far the exact plane of ``mask`` is from a consistent support set (N units):
    the largest negative load on a carrying cell or compression of a lifted one."""
    v = max(-float(pen[mask].min()), 0.0) if mask.any() else np.inf
    if not mask.all():
        v = max(v, float(pen[~mask].max()))
    return v


def _active_set(Pc: np.ndarray, W: float) -> np.ndarray:
    """Boolean mask of the supports that carry load (positions relative to the CM).

    Assumes :func:`_check_carriable` has passed. Newton on the active set with an exact
    line search (module docstring). Termination is the optimality (KKT) test of the
    consistent support set, applied to the exact plane of eq. 12 on every trial mask:
    every carrying cell has ``N_i >= -tol`` and no lifted cell is compressed by more
    than ``tol`` (``tol = LIFTOFF_TOL * W``). Cells within ``tol`` of lift-off (a cell
    exactly on the lift-off boundary, or a whole lattice row reaching it at the same
    instant) may be on either side: their load is zero to within ``tol``. Should
    rounding keep the iteration from meeting ``tol`` (never seen), the best mask is
    accepted if it is consistent to ``1e-9 W``.
    """
    n = len(Pc)
    Bt = np.empty((n, 3))
    Bt[:, 0] = 1.0
    Bt[:, 1:] = Pc
    tol = LIFTOFF_TOL * W
    mask = np.ones(n, dtype=bool)
    p = _plane_solve(Bt, mask, W)  # the paper's eq. 13 solution on all supports
    pen = -(Bt @ p)  # N_i on carrying cells, would-be compressions (eq. 7) elsewhere
    best, best_v = mask, _kkt_violation(pen, mask)
    if best_v <= tol:
        return mask
    for _ in range(100):
        new_mask = pen > 0.0
        if new_mask.sum() < 1:  # pragma: no cover - excluded by the hull test
            break
        p_new = _plane_solve(Bt, new_mask, W)
        pen_new = -(Bt @ p_new)
        v = _kkt_violation(pen_new, new_mask) if new_mask.sum() >= 3 else np.inf
        if v < best_v:
            best, best_v = new_mask, v
        if v <= tol:
            return new_mask
        t = _line_search(Bt, p, p_new - p, W)
        p = p_new if t == 1.0 else p + t * (p_new - p)
        pen = -(Bt @ p)
    if best_v <= 1e-9 * W:  # pragma: no cover - safety net against rounding
        return best
    raise TipOffError(  # pragma: no cover - not reached for carriable configurations
        "normal forces did not settle on a consistent set of supports", "outside_hull"
    )


def support_matrix(Pc: np.ndarray) -> np.ndarray:
    """M = B^T (B B^T)^-1 for positions relative to a reference point (n x 3).

    ``N = W M [1; X_cm - X_ref]`` is eq. 13 in those coordinates (no lift-off: every
    row is taken as carrying). Raises ``LinAlgError`` for colinear positions.
    """
    n = len(Pc)
    Bt = np.empty((n, 3))
    Bt[:, 0] = 1.0
    Bt[:, 1:] = Pc
    H = Bt.T @ Bt
    return np.linalg.solve(H, Bt.T).T


def solve_normal_forces(P: np.ndarray, cm: np.ndarray, W: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`normal_forces` without argument validation (the integrator's entry point):
    ``(N, carrying)`` with ``carrying`` the boolean mask of the cells that carry load
    (the rest are lifted off). Raises :class:`TipOffError`."""
    Pc = P - cm
    _check_carriable(Pc)
    mask = _active_set(Pc, W)
    PA = Pc[mask]
    if mask.sum() < 3:  # pragma: no cover - excluded by the hull test
        raise TipOffError("fewer than 3 supports carry the object", "too_few")
    M = support_matrix(PA)
    N = np.zeros(len(P))
    N[mask] = W * M[:, 0]
    np.maximum(N, 0.0, out=N)
    return N, mask


def normal_forces(cells, cm, weight) -> np.ndarray:
    """Normal force on each support, eq. 8-13, with lift-off.

    Parameters
    ----------
    cells : (n, 2) positions of the cells under the object, metres (array frame)
    cm : (2,) position of the object's centre of mass
    weight : the object's weight W, newtons (> 0)

    Returns
    -------
    N : (n,) non-negative normal forces in newtons, ``sum(N) == W`` and
        ``sum(N_i X_i) == W X_cm`` (eq. 3-5). Cells the object lifts off get 0.

    Raises
    ------
    TipOffError
        fewer than 3 supports, colinear supports, or CM not strictly inside their
        convex hull.
    ValueError
        bad arguments.
    """
    P = cell_positions(cells)
    c = vec2(cm, "cm")
    W = as_weight(weight)
    return solve_normal_forces(P, c, W)[0]
