"""Step-end certificates: has the support set changed at a state, and over a run of states?

Rules
-----
- Everything that decides, at the end of a step, whether the object is still on its
  support set lives here: :func:`changed` for one state (:meth:`plant.Plant.step`),
  :func:`first_unsafe` for a whole run of states (:meth:`plant.Plant.advance`). Both
  apply the same rule -- the cells under the outline are those of the set
  (:mod:`plant.outline`'s boundary rule) and the lift-off slack of the set is >= 0
  (:meth:`plant.support_sets.SupportSet.slack`) -- and both are exact: a certificate
  only ever skips an evaluation whose outcome it has proved.
- A certificate never changes a result, only the work: the rule is evaluated in full
  wherever a certificate cannot decide.

Theory of operation
-------------------
An :class:`Anchor` is a full evaluation of the boundary rule at one pose: every cell in
the outline's bounding box grown by ``margin`` (half a spacing), its status, and its
distance ``kappa`` to where its status flips (the crossing function of
:meth:`plant.outline.Outline.crossing`). A point of the object at distance r from the
CM moves, relative to the object frame, by at most ``|dX| + r |dtheta|`` when the pose
changes by ``(dX, dtheta)``; so

- cell c cannot flip while ``|dX| + r_c |dtheta| < kappa_c``;
- no cell outside the anchor's box can get under the object while
  ``|dX| + (rho + margin) |dtheta| < 0.99 margin`` (rho: the largest CM-to-vertex
  distance);
- the step path uses one clearance for all cells:
  ``|dx| + |dy| + reach |dtheta| < clear`` (``reach`` bounds the distance of every
  candidate cell from the CM, ``clear`` = min(min kappa, 0.99 margin)).

Lift-off: the slack of cell i is linear in X_cm with slope ``|Q_i[1:]|``, so it cannot
change sign while ``slope_i |X - X_0| < slack_i(X_0)``; for one state the set's
``qnorm (|dx| + |dy|) < slack(X_0)`` certifies all cells at once (:class:`LiftCertificate`).

Over a run of states (the bulk path), only the cells these bounds leave open are
evaluated, at the poses where they are open (convex outlines: only the edges that can
decide, with the edge normals turned to the world frame once per pose,
:func:`convex_flips`); when the outer certificate runs out, the anchor moves to the last
certified pose.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .frames import rotate, to_object
from .layout import ArrayLayout
from .outline import SUPPORT_TOL, Outline
from .support_sets import CHECK_TOL, SupportSet

if TYPE_CHECKING:
    from .body import Body

__all__ = [
    "Anchor",
    "LiftCertificate",
    "changed",
    "convex_flips",
    "first_unsafe",
    "same_cells",
]


class Anchor:
    """A full evaluation of the boundary rule at one pose, with clearance certificates.

    ``x, y, th``: the pose; ``P``: the cells in the outline's bounding box grown by
    ``margin``; ``status``: the rule for each; ``under``: those under the object;
    ``kappa``: the distance each can move relative to the object without flipping
    (``|v| - SUPPORT_TOL`` of :meth:`Outline.crossing`); ``r``: its distance from the CM,
    ``rmax`` the largest; ``sd``: the signed edge distances (convex outlines); ``clear``:
    one clearance for all cells (:func:`changed`); ``far_r``, ``far_lim``: the
    certificate for the cells outside the box (:func:`first_unsafe`). ``same``: the
    support set whose ``under`` was found equal to ours (a memo of :func:`changed`)."""

    __slots__ = ("P", "clear", "far_lim", "far_r", "kappa", "r", "rmax", "sd", "status", "th")
    __slots__ += ("same", "under", "x", "y")

    def __init__(
        self, layout: ArrayLayout, ol: Outline, x: float, y: float, th: float, margin: float
    ) -> None:
        ct, st = math.cos(th), math.sin(th)
        x0, y0, x1, y1 = ol.world_box(x, y, ct, st)
        cand = layout.cells_in_box(x0 - margin, y0 - margin, x1 + margin, y1 + margin)
        self.x, self.y, self.th = x, y, th
        P = layout.positions[cand]
        self.P = P
        q = to_object(P, x, y, ct, st, ol.cm)
        if cand.size:
            status, v = ol.crossing(q)
        else:
            status, v = np.zeros(0, dtype=bool), np.zeros(0)
        # signed edge distances (convex outlines: the rule is min_e sd + tol >= 0)
        self.sd = q @ ol.normals.T - ol.offsets if ol.convex else None
        self.status = status
        self.under = cand[status]
        self.kappa = np.abs(v) - SUPPORT_TOL
        self.r = np.hypot(P[:, 0] - x, P[:, 1] - y)
        self.rmax = float(self.r.max()) if cand.size else 0.0
        self.far_lim = 0.99 * margin
        self.clear = min(float(self.kappa.min()) if cand.size else np.inf, self.far_lim)
        self.far_r = ol.radius + margin
        self.same: SupportSet | None = None


class LiftCertificate(NamedTuple):
    """The last full lift-off check of an object: the slack ``slack`` of the set ``sset``
    at the CM position ``(x, y)``."""

    x: float
    y: float
    slack: float
    sset: SupportSet


def new_anchor(b: Body, layout: ArrayLayout, s, margin: float) -> Anchor:
    """A full boundary-rule evaluation at the pose ``s[:3]``, kept as the body's anchor."""
    a = Anchor(layout, b.outline, float(s[0]), float(s[1]), float(s[2]), margin)
    b.anchor = a
    return a


def same_cells(a: Anchor, ss) -> bool:
    """Whether the cells under the object at anchor ``a`` are those of support set ``ss``
    (remembered on ``a`` once found equal, so the comparison is made once per pair)."""
    if a.same is not ss and a.under is not ss.under:
        if not np.array_equal(a.under, ss.under):
            return False
        a.same = ss
    return True


def changed(b: Body, s, layout: ArrayLayout, margin: float) -> bool:
    """Has the support set of body ``b`` (the cells under the object, or lift-off)
    changed at the state ``s``? Decided against the body's anchor and lift certificate
    where they can (module docstring), else in full."""
    x, y, th = s[0], s[1], s[2]
    a = b.anchor
    if a is not None:
        d = abs(x - a.x) + abs(y - a.y) + b.reach * abs(th - a.th)
        if d >= a.clear:
            a = None
    if a is None:
        a = new_anchor(b, layout, s, margin)
    ss = b.sset
    if not same_cells(a, ss):
        return True
    la = b.lift
    if la is not None and la.sset is ss and (abs(x - la.x) + abs(y - la.y)) * ss.qnorm < la.slack:
        return False
    slack = ss.slack(x, y)
    b.lift = LiftCertificate(x, y, slack, ss)
    return slack < 0.0


def convex_flips(
    ol: Outline, S: np.ndarray, P: np.ndarray, sd0: np.ndarray, ref, bmax: float
) -> int:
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
    nwx, nwy = rotate(ol.normals[:, 0][:, None], ol.normals[:, 1][:, None], ct, st)  # (E, L)
    T = (ol.normals @ ol.cm - ol.offsets)[:, None] - nwx * S[0] - nwy * S[1]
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


def first_unsafe(b: Body, Z: np.ndarray, m: int, layout: ArrayLayout, margin: float) -> int:
    """Smallest j in 1..m at whose end the supports change (m + 1 if none), for the
    states ``Z[:, 1..m]`` (rows x, y, theta, vx, vy, omega) after m steps from the body's
    state ``Z[:, 0]``: the rule of :func:`changed` at every step end, evaluated only for
    the (step, cell) pairs the certificates of the module docstring leave open."""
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
    sig0 = ss.sgn * (Q[:, 0] + Q[:, 1] * (x0 - o0) + Q[:, 2] * (y0 - o1)) + CHECK_TOL
    Dmax = float(np.hypot(X[:first] - x0, Y[:first] - y0).max()) if first else 0.0
    risky = np.flatnonzero(sig0 - ss.slope * Dmax < 1e-13)
    if risky.size:
        Qr = Q[risky]
        sig = ss.sgn[risky] * (
            Qr[:, 0] + np.outer(X[:first] - o0, Qr[:, 1]) + np.outer(Y[:first] - o1, Qr[:, 2])
        )
        bad = (sig + CHECK_TOL < 0.0).any(axis=1)
        if bad.any():
            first = int(np.argmax(bad))
    # --- geometric supports against the anchor
    a = b.anchor
    if a is None or not (a.under is ss.under or np.array_equal(a.under, ss.under)):
        a = new_anchor(b, layout, b.s, margin)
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
                f = convex_flips(ol, S[:, k0:kf], a.P[near], a.sd[near], a.status[near], bm)
                if f >= 0:
                    flip = k0 + f
            elif near.size:
                kk, cc = np.nonzero(dX[:, None] + dT[:, None] * a.r[near] >= a.kappa[near])
                if kk.size:
                    cells = near[cc]
                    Sk = S[:, kk]
                    q = to_object(a.P[cells], Sk[0], Sk[1], np.cos(Sk[2]), np.sin(Sk[2]), ol.cm)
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
        a = new_anchor(b, layout, Z[:3, start + kf], margin)
        at = start + kf
        if not np.array_equal(a.under, ss.under):  # pragma: no cover - rounding
            first = max(start + kf - 1, 0)
            break
        start += kf
    return first + 1
