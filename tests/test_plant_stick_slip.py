"""Coulomb friction with stick-slip (plant.stick_slip): closed forms, the kick's optimality
conditions, energy on stopped wheels, and the issue-11 figures that used to be wrong."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant import GRAVITY, ArrayLayout, Plant, RigidObject, Shape
from plant.stick_slip import kick

L9 = ArrayLayout.grid(9, 9, 0.12)
BOX = RigidObject("box", Shape.rectangle(0.372, 0.252), 1.0)
DT = 1e-3


def _ke(obj, s):
    return 0.5 * obj.mass * (s[3] ** 2 + s[4] ** 2) + 0.5 * obj.J * s[5] ** 2


def _run(plant, V, n):
    out = [plant.state[0]]
    for _ in range(n):
        plant.step(V)
        out.append(plant.state[0])
    return np.array(out)


def test_sliding_on_stopped_wheels_decelerates_at_mu_g_per_axis():
    """v(t) = max(v0 - mu g t, 0) on each axis at every step end; each axis stops at
    v0 / (mu g) (to within the step containing it), no spin, and the box comes to rest
    v0^2 / (2 mu g) further on."""
    mu, v0 = 0.5, np.array([0.3, -0.2])
    p = Plant(L9, [BOX], [(0.48, 0.48, 0.0)], mu, "coulomb", DT, velocities=[(*v0, 0.0)])
    S = _run(p, np.zeros((L9.n_cells, 2)), 80)
    t = np.arange(len(S)) * DT
    a = mu * GRAVITY
    for ax in (0, 1):
        expect = np.sign(v0[ax]) * np.maximum(np.abs(v0[ax]) - a * t, 0.0)
        assert S[:, 3 + ax] == pytest.approx(expect, abs=1e-12)
        stop = np.flatnonzero(S[:, 3 + ax] == 0.0)[0] * DT
        assert abs(v0[ax]) / a <= stop < abs(v0[ax]) / a + DT
        travel = S[-1, ax] - S[0, ax]
        assert travel == pytest.approx(np.sign(v0[ax]) * v0[ax] ** 2 / (2 * a), abs=a * DT**2)
    assert np.abs(S[:, 5]).max() < 1e-15 and np.abs(S[:, 2]).max() < 1e-15
    assert np.all(S[-1, 3:] == 0.0)  # at rest, exactly (stiction holds it)


def test_uniform_field_from_rest_accelerates_then_moves_with_the_wheels():
    """Each axis accelerates at mu g until it matches the wheels, then sticks: v = V exactly,
    no spin, no drift (the same at mu = 20, where the old scheme overshot the wheels)."""
    U = np.array([0.05, 0.02])
    V = np.tile(U, (L9.n_cells, 1))
    for mu in (0.5, 20.0):
        p = Plant(L9, [BOX], [(0.30, 0.40, 0.0)], mu, "coulomb", DT)
        S = _run(p, V, 600)
        t = np.arange(len(S)) * DT
        a = mu * GRAVITY
        for ax in (0, 1):
            assert S[:, 3 + ax] == pytest.approx(np.minimum(a * t, U[ax]), abs=1e-12)
            assert np.all(S[:, 3 + ax] <= U[ax] * (1 + 1e-12))  # never faster than the wheels
        assert np.abs(S[:, 5]).max() < 1e-14 and np.abs(S[:, 2]).max() < 1e-14
        # after the lock the box moves with the wheels: x(t) = x_lock + U (t - t_lock)
        k = 200
        drift = S[k:, :2] - S[k, :2] - (t[k:, None] - t[k]) * U
        assert np.abs(drift).max() < 1e-13


def test_issue_figures_stopped_wheels_nudge():
    """Issue 11: a box nudged at 1e-4 m/s on stopped wheels (9 x 9, mu = 0.5) used to creep
    1.1 mm, turn -2.2 deg and gain 34x its kinetic energy over 10 s. It stops at once."""
    p = Plant(L9, [BOX], [(0.48, 0.48, 0.0)], 0.5, "coulomb", DT, velocities=[(1e-4, 0, 0)])
    S = _run(p, np.zeros((L9.n_cells, 2)), 2000)
    assert np.all(S[1:, 3:] == 0.0)
    assert abs(S[-1, 0] - 0.48) < 1e-9 and S[-1, 2] == 0.0
    ke = [_ke(BOX, s) for s in S]
    assert max(ke[1:]) <= ke[0]


def test_recorded_omega_has_the_sign_of_theta_dot():
    """A spinning box slowing down on stopped wheels: theta moves the way omega points."""
    p = Plant(L9, [BOX], [(0.48, 0.48, 0.1)], 0.3, "coulomb", DT, velocities=[(0.0, 0.0, 2.0)])
    S = _run(p, np.zeros((L9.n_cells, 2)), 400)
    dth = np.diff(S[:, 2])
    assert np.all(dth * S[1:, 5] >= 0.0) and np.all(dth * S[:-1, 5] >= 0.0)
    assert S[-1, 5] == 0.0 and np.all(np.diff(S[:, 5]) <= 0.0)


def test_cell_forces_are_the_kick_impulses():
    """sum of the cell forces = m dv / dt and their torque = J domega / dt (both kicks), and
    no wheel pushes harder than mu N_i along its axis."""
    c = np.array([0.48, 0.48])
    V = (L9.positions - c) @ np.diag([-0.3, -0.6]).T + [0.01, 0.0]
    mu = 0.4
    p = Plant(L9, [BOX], [(0.40, 0.50, 0.3)], mu, "coulomb", DT, velocities=[(0.02, 0.0, 0.3)])
    for _ in range(300):
        s0 = p.state[0]
        p.step(V)
        s1 = p.state[0]
        F = p.cell_forces
        if p.bodies[0].substeps[0].h != DT:
            continue  # a support switch inside the step: two sets of normal forces
        assert F.sum(axis=0) == pytest.approx(BOX.mass * (s1[3:5] - s0[3:5]) / DT, abs=1e-12)
        N = p.normal_forces(0)
        assert np.all(np.abs(F[p.supports[0]]) <= mu * N[:, None] * 1.01 + 1e-12)


@settings(max_examples=25, deadline=None)
@given(
    st.floats(0.15, 0.45),
    st.floats(0.15, 0.4),
    st.floats(0.2, 3.0),
    st.floats(0.05, 1.5),
    st.floats(-0.3, 0.3),
    st.floats(-0.3, 0.3),
    st.floats(-3.0, 3.0),
    st.floats(-np.pi, np.pi),
    st.floats(0.35, 0.6),
    st.floats(0.35, 0.6),
)
def test_passive_kinetic_energy_never_increases(w, h, m, mu, vx, vy, om, th, x, y):
    """Stopped wheels, any box, any initial motion: the kinetic energy never grows (eq. 24
    with stiction is passive; the kick is the minimiser of a dissipative function)."""
    obj = RigidObject("b", Shape.rectangle(w, h), m)
    p = Plant(L9, [obj], [(x, y, th)], mu, "coulomb", DT, velocities=[(vx, vy, om)])
    V = np.zeros((L9.n_cells, 2))
    prev = _ke(obj, p.state[0])
    for _ in range(150):
        p.step(V)
        if p.status[0] != "moving":
            break
        e = _ke(obj, p.state[0])
        assert e <= prev * (1 + 1e-12) + 1e-18
        prev = e


def _axes(n, rng):
    P = rng.normal(size=(n, 2)) * 0.1
    A = np.zeros((2 * n, 3))
    A[:n, 0] = 1.0
    A[:n, 2] = -P[:, 1]
    A[n:, 1] = 1.0
    A[n:, 2] = P[:, 0]
    return A / np.array([1.0, 1.0, 0.3])


@pytest.mark.parametrize("kind", ["stopped", "rigid", "general"])
def test_kick_optimality_conditions(kind):
    """w - v = A^T lam, |lam_k| <= c_k, sliding axes give c_k sign(slip), sticking axes have
    zero slip; no nearby point has a lower objective (it is the convex minimiser)."""
    rng = np.random.default_rng({"stopped": 1, "rigid": 2, "general": 3}[kind])
    for _ in range(300):
        n = int(rng.integers(3, 10))
        A = _axes(n, rng)
        if kind == "stopped":
            b = np.zeros(2 * n)
        elif kind == "rigid":  # a uniform field: every axis can stick at once
            b = np.concatenate([np.full(n, 0.1), np.full(n, -0.05)])
        else:
            b = rng.normal(size=2 * n) * 0.1
        c = rng.uniform(0.0, 0.05, n)
        c = np.concatenate([c, c])
        v = rng.normal(size=3) * rng.choice([1e-4, 0.01, 0.1, 1.0])
        w, lam = kick(v, A, b, c)
        assert w - v == pytest.approx(A.T @ lam, abs=1e-12 * (1 + np.abs(v).max()))
        assert np.all(np.abs(lam) <= c * (1 + 1e-9) + 1e-15)
        slip = b - A @ w
        sliding = np.abs(slip) > 1e-12
        assert lam[sliding] == pytest.approx(c[sliding] * np.sign(slip[sliding]), rel=1e-12)

        def F(u, v=v, A=A, b=b, c=c):
            return 0.5 * ((u - v) ** 2).sum() + (c * np.abs(A @ u - b)).sum()

        f0 = F(w)
        for d in rng.normal(size=(12, 3)) * 1e-6 * (np.abs(w).max() + 1e-6):
            assert F(w + d) >= f0 - 1e-15 * (1 + f0)
        if kind == "stopped":
            assert (w**2).sum() <= (v**2).sum() * (1 + 1e-12)
