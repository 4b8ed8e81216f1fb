"""Support-switch location and the per-cell certificates of Plant.advance.

The integrator locates every change of the support set inside a step (a cell entering
or leaving the outline, a cell lifting off or re-engaging) to dt * 2^-30 by a
safeguarded Illinois iteration on the crossing functions. Here the located times are
checked against an independent brute-force bisection (60 halvings, full rule from the
public API: plant.supports + eq. 13 on the old carrying set, RK4 on the old constants
of motion via ConstantsOfMotion.wrench), and the bulk path (per-cell certificates,
quadratic-form torque evaluation, whole-run omega recurrence) against step() on
rotation-dominated and non-convex cases.
"""

import numpy as np
import pytest

import plant.switching
from plant import SUPPORT_TOL, ArrayLayout, Plant, RigidObject, Shape, supports
from plant.bulk import linear_recurrence

MU = 5.0
DT = 1e-3
TOL = DT * 2.0**-30
MDMS = ArrayLayout.mdms18()
BOX = RigidObject("box", Shape.rectangle(0.37, 0.25), 1.0)


def _rk4(consts, obj, s0, h):
    """RK4 of the constants-of-motion ODE (eq. 18, 23) from s0 over h (independent)."""

    def f(s):
        force, tau = consts.wrench(s[:2], s[3:5], s[5])
        return np.array([s[3], s[4], s[5], force[0] / obj.mass, force[1] / obj.mass, tau / obj.J])

    k1 = f(s0)
    k2 = f(s0 + 0.5 * h * k1)
    k3 = f(s0 + 0.5 * h * k2)
    k4 = f(s0 + h * k3)
    return s0 + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def _changed(layout, obj, under, active, s):
    """The support rule from the public API: cells under the outline differ, or the eq. 13
    plane of the carrying set loads a carrying cell below -1e-12 W / presses a lifted one."""
    if supports(layout, obj, s[:3]).tolist() != under.tolist():
        return True
    P = layout.positions
    B = np.vstack([np.ones(len(active)), P[active].T])  # eq. 10
    lam = np.linalg.solve(B @ B.T, obj.weight * np.array([1.0, s[0], s[1]]))
    vals = np.column_stack([np.ones(len(under)), P[under]]) @ lam  # N_i (eq. 13) / compression
    carrying = np.isin(under, active)
    W = obj.weight
    return bool((vals[carrying] < -1e-12 * W).any() or (vals[~carrying] > 1e-12 * W).any())


def _located_switches(monkeypatch, layout, obj, pose, V, n_steps, max_switches=6):
    """Step a plant; for each step with a switch return (located t, brute-force root,
    geometric?, RK4 evaluations of the switch location)."""
    p = Plant(layout, [obj], [pose], MU, dt=DT)
    evals = [0]
    rk4 = plant.switching.rk4

    def counting(s, h, acc):
        evals[0] += 1
        return rk4(s, h, acc)

    monkeypatch.setattr(plant.switching, "rk4", counting)
    out = []
    for _ in range(n_steps):
        if p.status[0] != "moving" or len(out) >= max_switches:
            break
        consts = p.constants(0)
        under, active = p.under[0], p.supports[0]
        s0 = p.state[0]
        n0 = p.n_support_changes[0]
        chatter = round(p.t / DT) < p.bodies[0].chatter_until
        evals[0] = 0
        p.step(V)
        if p.n_support_changes[0] == n0 or consts is None or chatter:
            continue
        t_loc = p.bodies[0].substeps[0].h
        lo, hi = 0.0, DT
        assert _changed(layout, obj, under, active, _rk4(consts, obj, s0, DT))
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if _changed(layout, obj, under, active, _rk4(consts, obj, s0, mid)):
                hi = mid
            else:
                lo = mid
        geometric = supports(layout, obj, _rk4(consts, obj, s0, hi)[:3]).tolist() != under.tolist()
        out.append((t_loc, hi, geometric, evals[0]))
    return out


@pytest.mark.parametrize(
    "case",
    ["elliptic", "liftoff_offset_cm", "spin"],
)
def test_switch_time_matches_brute_force_bisection(case, monkeypatch):
    P = MDMS.positions
    c = np.array([0.3, 0.12])
    if case == "elliptic":
        obj, pose = BOX, (0.22, 0.10, 0.3)
        V = (P - c) @ np.diag([-0.5, -1.0]).T
    elif case == "liftoff_offset_cm":
        obj = RigidObject("off", Shape.rectangle(0.4, 0.25), 1.0, cm=(0.08, 0.0))
        pose = (0.3, 0.1, 0.2)
        V = np.stack([0.04 - 0.3 * (P[:, 1] - c[1]), 0.01 + 0.3 * (P[:, 0] - c[0])], 1)
    else:  # a box turned about its centre by a rotational field
        obj, pose = BOX, (0.3, 0.12, 0.05)
        V = 0.6 * np.stack([-(P[:, 1] - c[1]), P[:, 0] - c[0]], 1)
    found = _located_switches(monkeypatch, MDMS, obj, pose, V, 3000)
    assert len(found) >= 2, found
    for t_loc, t_ref, _, _ in found:
        # the brute-force root is within [t - dt 2^-30, t] (+ rounding of the two RK4s)
        assert t_ref - 1e-15 <= t_loc <= t_ref + TOL + 1e-15, (t_loc, t_ref)
    # far fewer evaluations than the 30 of the full-rule bisection
    assert 0 < np.mean([e for *_, e in found]) < 20
    if case == "liftoff_offset_cm":
        assert any(not g for _, _, g, _ in found)  # at least one pure lift-off switch
    else:
        assert any(g for _, _, g, _ in found)


def _agree(layout, obj, pose, V, n, record_every=1):
    a = Plant(layout, [obj], [pose], MU, dt=DT)
    ref = []
    for i in range(1, n + 1):
        a.step(V)
        if i % record_every == 0:
            ref.append(a.state[0])
    b = Plant(layout, [obj], [pose], MU, dt=DT)
    rec, _ = b.advance(V, n, record_every=record_every)
    err = np.abs(rec[:, 0] - np.array(ref)).max(axis=0)
    assert err[:5].max() < 1e-12 and err[5] < 1e-10, err
    assert np.array_equal(a.n_support_changes, b.n_support_changes)
    assert a.status == b.status
    return a


def test_advance_agrees_with_step_rotation_dominated():
    """Spinning box (per-cell certificate |dX| + r_c |dtheta|, cells entering and
    leaving through rotation)."""
    L = ArrayLayout.grid(9, 9, 0.12)
    P = L.positions
    c = np.array([0.48, 0.48])
    V = 0.8 * np.stack([-(P[:, 1] - c[1]), P[:, 0] - c[0]], 1) + [0.01, 0.0]
    a = _agree(L, BOX, (0.48, 0.47, 0.0), V, 4000, record_every=3)
    assert a.n_support_changes[0] >= 10
    assert abs(a.state[0, 2]) > 2.0  # it really turned


def test_advance_agrees_with_step_non_convex_outline():
    """An L-shaped object (non-convex: even-odd rule, pairwise exact checks)."""
    L = ArrayLayout.grid(9, 9, 0.12)
    shape = Shape.polygon([[0, 0], [0.4, 0], [0.4, 0.14], [0.16, 0.14], [0.16, 0.36], [0, 0.36]])
    obj = RigidObject("L", shape, 1.0)
    assert not shape.convex
    P = L.positions
    V = (P - [0.48, 0.48]) @ np.diag([-0.3, -0.45]).T + 0.05 * np.stack(
        [-(P[:, 1] - 0.48), P[:, 0] - 0.48], 1
    )
    a = _agree(L, obj, (0.75, 0.7, 0.4), V, 5000, record_every=5)
    assert a.n_support_changes[0] >= 5


def test_crossing_function_is_the_rule_and_a_distance():
    rng = np.random.default_rng(3)
    q = rng.uniform(-0.3, 0.3, size=(4000, 2))
    for shape in (
        Shape.rectangle(0.37, 0.25),
        Shape.polygon([[0, 0], [0.3, 0], [0, 0.2]]),
        Shape.polygon([[0, 0], [0.4, 0], [0.4, 0.14], [0.16, 0.14], [0.16, 0.36], [0, 0.36]]),
    ):
        ol = RigidObject("o", shape, 1.0).outline
        qq = q + ol.cm
        under, v = ol.crossing(qq)
        assert np.array_equal(under, ol.inside(qq))
        assert np.array_equal(v >= 0, under)
        dist = ol.boundary_distance(qq)
        # |v| is the distance to where the rule flips: boundary distance -/+ the tolerance
        # (convex: the mitred offset, so outside points near a corner may differ by less)
        if shape.convex:
            ins = under & (dist > 1e-6)
            assert np.allclose(v[ins], dist[ins] + SUPPORT_TOL, atol=1e-15)
            assert (np.abs(v[~under]) <= dist[~under] + 1e-15).all()
        else:
            assert np.allclose(np.abs(v), np.abs(dist - np.where(under, -1, 1) * SUPPORT_TOL))


@pytest.mark.parametrize("m", [1, 255, 256, 1000, 4096])
@pytest.mark.parametrize("damping", [0.995, 0.3])
def test_linear_recurrence(m, damping):
    rng = np.random.default_rng(m)
    alpha = damping + 0.004 * rng.random(m)
    beta = rng.normal(size=m)
    w = np.empty(m + 1)
    w[0] = 0.7
    for k in range(m):
        w[k + 1] = alpha[k] * w[k] + beta[k]
    got = linear_recurrence(alpha, beta, 0.7)
    assert np.allclose(got, w, rtol=1e-12, atol=1e-12)
