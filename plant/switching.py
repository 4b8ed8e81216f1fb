"""Support switches inside a step: where they happen, and what to do when they chatter.

Rules
-----
- Everything that decides *when* inside a step the support set changes lives here
  (:func:`locate_switch`), and the rule for a cell that the dynamics push on and off
  in turn (:func:`note_switch`, the sliding-mode / ping-pong rule).
- A located switch time ``t`` satisfies: the switch lies within ``dt * 2^-30`` before
  ``t``, the state at ``t`` has the new supports and, unless ``t`` is the step start, the
  state at ``t - dt 2^-30`` has the old ones. The state at ``t`` is the RK4 step of
  length ``t`` from the step start (:func:`plant.dynamics.rk4`: the very map a whole step
  uses).
- The support rule evaluated here is the one of :func:`plant.certificates.changed`
  (same boundary rule, same lift-off slack), restricted to the cells that can be
  reached within the step (:class:`SwitchFrame`).
- Ping-pong: when a switch A -> B is followed by B -> A within one or two steps (a
  cell on the edge of the object pushed alternately on and off: a sliding mode along a
  support boundary), locating every switch would be Zeno. The object is then stepped
  for the next ``CHATTER_STEPS`` steps the paper's way (§3.5: a whole step, then the
  support check), first order at those switches.

Theory of operation
-------------------
Supports switch discontinuously (a cell entering under the edge takes load at once),
so locating the switch keeps RK4's accuracy at the switches instead of degrading it to
first order. The items that flip over the step -- cells that enter or leave the
outline, cells whose lift-off slack goes negative -- each have a smooth crossing
function: the signed distance-like value of the cell to the (tolerance-grown) outline
(:meth:`plant.outline.Outline.crossing`) and the linear lift-off slack
``sgn_i Q_i . [1, X - o] + CHECK_TOL``. The first root of their minimum is found by a
safeguarded Illinois iteration (regula falsi with halving of a stuck end; a bisection
step whenever two iterations fail to halve the bracket; trial points kept ``dt 2^-31``
inside the bracket so that it closes), each trial evaluating only those few items in
plain floats. The result is then checked with the full rule (every candidate cell and
the slack of every support); if the check fails -- an item that flips and flips back
inside the step, a start state that is not consistent -- the step is bisected on the
full rule (``BISECT_ITERS`` halvings). tests/test_plant_switch.py compares the located
times with an independent 60-halving bisection on the public API.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .dynamics import rk4
from .frames import point_to_object, to_object
from .layout import ArrayLayout
from .outline import SUPPORT_TOL
from .support_sets import CHECK_TOL, SupportSet

if TYPE_CHECKING:
    from .body import Body

__all__ = [
    "BISECT_ITERS",
    "CHATTER_STEPS",
    "SWITCH_TOL",
    "Switch",
    "SwitchFrame",
    "locate_switch",
    "note_switch",
]

BISECT_ITERS = 30
"""Fallback switch bisection: to ``h 2^-30``."""
SWITCH_TOL = 2.0**-30
"""Switch times are located to ``dt * SWITCH_TOL``."""
LOCATE_MAX_ITERS = 64
CHATTER_STEPS = 50
"""Steps of §3.5-style stepping after a ping-pong between two sets."""


class Switch(NamedTuple):
    """One change of an object's support set: at step ``step``, from ``old`` to ``new``."""

    step: int
    old: SupportSet
    new: SupportSet


def note_switch(b: Body, old: SupportSet, step: int) -> bool:
    """Record a switch ``old -> b.sset`` at step index ``step``; True (and sliding-mode
    stepping for ``CHATTER_STEPS`` steps) on a ping-pong A -> B -> A within one or two
    steps."""
    if b.sset is old:
        return False
    hist = b.switches
    pingpong = bool(hist) and hist[-1].new is old and hist[-1].old is b.sset
    pingpong = pingpong and step - hist[-1].step <= 1
    hist.append(Switch(step, old, b.sset))
    if len(hist) > 2:
        del hist[0]
    if pingpong:
        b.chatter_until = step + CHATTER_STEPS
        b.n_chatter_steps += 1
    return pingpong


class SwitchFrame:
    """The support rule restricted to the states inside one step (switch location).

    The candidate cells are found once, in the box swept by the outline between s0
    and s1 grown by twice the step's displacement bound; :meth:`changed` then tests
    only those (same boundary rule, same lift-off slack as
    :func:`plant.certificates.changed`)."""

    __slots__ = ("P", "cand", "ol", "sset")

    def __init__(self, layout: ArrayLayout, b: Body, s0, s1) -> None:
        ol = b.outline
        dx = abs(s1[0] - s0[0]) + abs(s1[1] - s0[1]) + b.reach * abs(s1[2] - s0[2])
        grow = 2.0 * dx + SUPPORT_TOL + 1e-9 * layout.spacing
        xa, ya, xb, yb = ol.world_box(s0[0], s0[1], math.cos(s0[2]), math.sin(s0[2]))
        xc, yc, xd, yd = ol.world_box(s1[0], s1[1], math.cos(s1[2]), math.sin(s1[2]))
        self.cand = layout.cells_in_box(
            min(xa, xc) - grow, min(ya, yc) - grow, max(xb, xd) + grow, max(yb, yd) + grow
        )
        self.P = layout.positions[self.cand]
        self.ol = ol
        self.sset = b.sset

    def _q(self, s, P) -> np.ndarray:
        # cos and sin as plant.supports computes them
        return to_object(P, s[0], s[1], np.cos(s[2]), np.sin(s[2]), self.ol.cm)

    def changed(self, s) -> bool:
        """The full support rule at the state ``s`` (cells under, lift-off slack)."""
        under = self.cand[self.ol.inside(self._q(s, self.P))]
        if not np.array_equal(under, self.sset.under):
            return True
        return self.sset.slack(s[0], s[1]) < 0.0

    def _sigma(self, s, rows) -> np.ndarray:
        ss = self.sset
        o = ss.geom.origin
        Q = ss.Q[rows]
        return ss.sgn[rows] * (Q[:, 0] + Q[:, 1] * (s[0] - o[0]) + Q[:, 2] * (s[1] - o[1])) + (
            CHECK_TOL
        )

    def items(self, s0, s1) -> Callable | None:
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
        sig = ss.sgn[:, None] * (ss.Q @ d) + CHECK_TOL  # (n_under, 2): at s0, s1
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

    def _items_float(self, Pg, ref, lift) -> Callable:
        """:meth:`items` for a convex outline in plain floats (a handful of items)."""
        tol = SUPPORT_TOL
        edges = [
            (float(n[0]), float(n[1]), float(o))
            for n, o in zip(self.ol.normals, self.ol.offsets, strict=True)
        ]
        cm0, cm1 = self.ol.cm.tolist()
        geo = [(float(p[0]), float(p[1]), bool(r)) for p, r in zip(Pg, ref, strict=True)]
        ss = self.sset
        o0, o1 = ss.geom.origin.tolist()
        lif = [
            (float(sg * q[0]), float(sg * q[1]), float(sg * q[2]))
            for q, sg in zip(ss.Q[lift], ss.sgn[lift], strict=True)
        ]
        ctol = CHECK_TOL
        cos, sin = math.cos, math.sin

        def G(s) -> float:
            x, y, th = s[0], s[1], s[2]
            ct, st = cos(th), sin(th)
            g = math.inf
            for px, py, r in geo:
                qx, qy = point_to_object(px, py, x, y, ct, st, cm0, cm1)
                v = min([nx * qx + ny * qy - off for nx, ny, off in edges]) + tol
                g = min(g, -max(abs(v), 1e-300) if (v >= 0.0) != r else abs(v))
            for a0, a1, a2 in lif:
                g = min(g, a0 + a1 * (x - o0) + a2 * (y - o1) + ctol)
            return g

        return G


def locate_switch(
    b: Body, s0, s1, h: float, dt: float, layout: ArrayLayout, step=None
) -> tuple[float, tuple]:
    """First support switch inside a step of length h from s0 (s1: its end, where the
    supports have changed): ``(t, state at t)`` with the guarantees of the module
    docstring; the trial states are steps of length t from s0 on the body's current
    dynamics ``b.acc`` by the model's one-step map ``step`` (None: RK4; the stick-slip step
    of Coulomb friction: :func:`plant.dynamics.step_map`).

    The switch is the first root of the crossing functions of the items that flip
    over the step (:meth:`SwitchFrame.items`), found by the safeguarded Illinois
    iteration of the module docstring and checked with the full rule; if that fails,
    the whole step is bisected on the full rule."""
    fr = SwitchFrame(layout, b, s0, s1)
    acc = b.acc
    if step is None:
        step = rk4
    tol = dt * SWITCH_TOL
    found = fr.items(s0, s1)
    if found is not None:
        G = found
        a, ga, s_a = 0.0, G(s0), s0
        c_, gb, s_b = h, G(s1), s1
        if ga >= 0.0 > gb:
            side = 0
            widths = [h, h, h]
            for _ in range(LOCATE_MAX_ITERS):
                width = c_ - a
                if width <= tol:
                    break
                if width > 0.5 * widths[-2]:
                    t = a + 0.5 * width  # safeguard: bisect
                    side = 0
                else:
                    t = a + ga * width / (ga - gb)
                t = min(max(t, a + 0.5 * tol), c_ - 0.5 * tol)
                st = step(s0, t, acc)[0]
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
    for _ in range(BISECT_ITERS):
        mid = 0.5 * (lo + hi)
        s_mid = step(s0, mid, acc)[0]
        if fr.changed(s_mid):
            hi, s_hi = mid, s_mid
        else:
            lo = mid
    return hi, s_hi
