"""plant.motion: closed forms, scipy solve_ivp on the per-cell RHS, stops, cell forces."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from plant import (
    GRAVITY,
    ArrayLayout,
    NoSlipMotor,
    Plant,
    RigidObject,
    Shape,
    normal_forces,
    simulate,
    supports,
    wrench,
)

MDMS = ArrayLayout.mdms18()
BOX = RigidObject("box", Shape.rectangle(0.37, 0.25), 1.0)
MU = 5.0


def test_uniform_wheel_speeds_first_order_response():
    """f = mu W (V - v) on any support set: v(t) = V (1 - exp(-t mu W / m))."""
    L = ArrayLayout.grid(12, 20, 0.1)
    obj = RigidObject("b", Shape.rectangle(0.33, 0.27), 2.0)
    U = np.array([0.08, 0.03])
    V = np.tile(U, (L.n_cells, 1))
    tr = simulate(L, [obj], [(0.4, 0.4, 0.4)], V, 1.0, MU, dt=1e-3)
    tau = obj.mass / (MU * obj.weight)
    t = tr.t
    v = U[None] * (1 - np.exp(-t / tau))[:, None]
    x = np.array([0.4, 0.4]) + U[None] * (t - tau * (1 - np.exp(-t / tau)))[:, None]
    # RK4 at dt / tau = 0.05: velocity error ~ 2e-8 V, position error ~ 1e-11 m
    assert tr.states[:, 0, 3:5] == pytest.approx(v, abs=1e-8)
    assert tr.states[:, 0, 0:2] == pytest.approx(x, abs=1e-10)
    assert np.abs(tr.states[:, 0, 5]).max() < 1e-12 and tr.states[-1, 0, 2] == pytest.approx(0.4)
    assert tr.n_support_changes[0] > 3  # it did cross support boundaries


def test_elliptic_linear_field_is_mass_spring_damper():
    """V_i = K (X_i - c): k_s = mu W K, f_o = -k_s c on every support set (§3.5)."""
    L = ArrayLayout.grid(12, 12, 0.1)
    c = np.array([0.55, 0.55])
    K = np.diag([-3.0, -6.0])
    V = (L.positions - c) @ K.T
    x0 = np.array([0.4, 0.65])
    tr = simulate(L, [BOX], [(*x0, 0.0)], V, 1.5, MU, dt=1e-3)
    g = MU * GRAVITY  # mu W / m
    A = np.zeros((4, 4))
    A[0:2, 2:4] = np.eye(2)
    A[2:4, 0:2] = g * K
    A[2:4, 2:4] = -g * np.eye(2)
    z0 = np.array([*(x0 - c), 0, 0])
    for i in range(0, len(tr.t), 100):
        z = expm(A * tr.t[i]) @ z0
        assert tr.states[i, 0, 0:2] - c == pytest.approx(z[:2], abs=5e-9)
        assert tr.states[i, 0, 3:5] == pytest.approx(z[2:], abs=5e-8)
    assert tr.n_support_changes[0] > 0


def _per_cell_rhs(layout, obj, V, mu, friction="viscous", motor=None):
    P = layout.positions

    def rhs(t, s):
        u = supports(layout, obj, s[:3])
        N = normal_forces(P[u], s[:2], obj.weight)
        f, tau = wrench(P[u], N, V[u], s[:2], s[3:5], s[5], mu, friction, motor)
        return [s[3], s[4], s[5], f[0] / obj.mass, f[1] / obj.mass, tau / obj.J]

    return rhs


def test_against_solve_ivp_with_support_changes_and_liftoff():
    """Integration error bound at dt = 1e-3 (the reference is limited by solve_ivp
    stepping across the support switches)."""
    obj = RigidObject("off", Shape.rectangle(0.4, 0.25), 1.0, cm=(0.08, 0.0))
    c = np.array([0.3, 0.12])
    P = MDMS.positions
    V = np.stack([0.04 - 0.3 * (P[:, 1] - c[1]), 0.01 + 0.3 * (P[:, 0] - c[0])], 1)
    s0 = [0.3, 0.1, 0.2, 0, 0, 0]
    plant = Plant(MDMS, [obj], [s0[:3]], MU, dt=1e-3)
    lifted = 0
    states = [plant.state[0]]
    for _ in range(1500):
        plant.step(V)
        states.append(plant.state[0])
        lifted += len(plant.under[0]) > len(plant.supports[0])
    assert plant.status == ["moving"]
    assert plant.n_support_changes[0] >= 3 and lifted > 0
    t = np.arange(len(states)) * 1e-3
    sol = solve_ivp(
        _per_cell_rhs(MDMS, obj, V, MU),
        (0, t[-1]),
        s0,
        method="DOP853",
        rtol=1e-13,
        atol=1e-15,
        t_eval=t[::50],
    )
    err = np.abs(np.array(states)[::50] - sol.y.T).max(axis=0)
    print("max |plant - solve_ivp| x, y, theta, vx, vy, omega:", err)
    assert err[:2].max() < 1e-9 and err[2] < 1e-8
    assert err[3:5].max() < 1e-8 and err[5] < 1e-7


def test_noslip_against_solve_ivp():
    motor = NoSlipMotor()
    V = np.tile([0.05, 0.02], (MDMS.n_cells, 1))
    V[::3, 1] = -0.03
    s0 = [0.3, 0.12, 0.1, 0, 0, 0]
    tr = simulate(MDMS, [BOX], [s0[:3]], V, 0.3, 0.0, "no-slip", 1e-3, motor)
    sol = solve_ivp(
        _per_cell_rhs(MDMS, BOX, V, 0.0, "no-slip", motor),
        (0, 0.3),
        s0,
        method="DOP853",
        rtol=1e-12,
        atol=1e-14,
        t_eval=tr.t[::50],
    )
    assert np.abs(tr.states[::50, 0] - sol.y.T).max() < 1e-8


def test_coulomb_uniform_constant_acceleration():
    V = np.tile([0.2, 0.0], (MDMS.n_cells, 1))
    mu_c = 0.5
    tr = simulate(MDMS, [BOX], [(0.2, 0.12, 0.0)], V, 0.03, mu_c, "coulomb", 1e-3)
    # while the wheels slip, f = mu W sign(V - v): v = mu g t  until v = V (t = 0.0408 s)
    assert tr.states[:, 0, 3] == pytest.approx(mu_c * GRAVITY * tr.t, rel=1e-12, abs=1e-15)


def test_left_array_and_tip_off():
    V = np.tile([0.05, 0.0], (MDMS.n_cells, 1))
    tr = simulate(MDMS, [BOX], [(0.3, 0.12, 0.0)], V, 8.0, MU)
    tau = BOX.mass / (MU * BOX.weight)
    assert tr.status == ["left_array"] and "off the array" in tr.stop_reason[0]
    # the CM reaches the last column x = 0.6 at t = 6 + tau (first-order response)
    assert tr.stop_time[0] == pytest.approx(6.0 + tau, abs=1e-6)
    assert tr.final[0, 0] == pytest.approx(0.6, abs=1e-9)
    assert tr.n_supports[-1, 0] == 0
    # interior gap (columns 5-7 missing): the box tips off before reaching it
    L = ArrayLayout.grid(5, 12, 0.1, holes=[(r, c) for r in range(5) for c in (5, 6, 7)])
    obj = RigidObject("b", Shape.rectangle(0.35, 0.25), 1.0)
    tr = simulate(L, [obj], [(0.2, 0.2, 0.0)], np.tile([0.05, 0.0], (L.n_cells, 1)), 8.0, MU)
    assert tr.status == ["tipped_off"] and "hull" in tr.stop_reason[0]
    assert tr.final[0, 0] == pytest.approx(0.4, abs=1e-9)
    # placed where it cannot stand: stopped at t = 0
    p = Plant(L, [obj], [(0.6, 0.2, 0.0)], MU)
    assert p.status == ["left_array"] and p.stop_time == [0.0]


def test_two_objects_far_apart_are_independent():
    """Objects interact only by contact (plant.contacts): two boxes a field keeps apart move
    as each would alone (to rounding: the bulk path's blocks are cut by the contact
    certificate), step by step bit for bit."""
    L = ArrayLayout.grid(10, 14, 0.1)
    V = np.zeros((L.n_cells, 2))
    V[:, 1] = -2.0 * (L.positions[:, 1] - 0.45)  # towards y = 0.45 only
    a = RigidObject("a", Shape.rectangle(0.3, 0.22), 1.0)
    b = RigidObject(
        "b", Shape.polygon([[0, 0], [0.3, 0], [0.3, 0.1], [0.1, 0.1], [0.1, 0.3], [0, 0.3]]), 0.7
    )
    poses = [(0.3, 0.3, 0.1), (1.0, 0.6, -0.4)]
    both = simulate(L, [a, b], poses, V, 0.5, MU)
    one = simulate(L, [a], poses[:1], V, 0.5, MU)
    two = simulate(L, [b], poses[1:], V, 0.5, MU)
    assert np.abs(both.states[:, 0] - one.states[:, 0]).max() < 1e-12
    assert np.abs(both.states[:, 1] - two.states[:, 0]).max() < 1e-12
    step = simulate(L, [a, b], poses, lambda t, s: V, 0.5, MU)
    alone = simulate(L, [a], poses[:1], lambda t, s: V, 0.5, MU)
    assert np.array_equal(step.states[:, 0], alone.states[:, 0])


def test_cell_forces_balance_momentum():
    c = np.array([0.3, 0.12])
    V = (MDMS.positions - c) @ np.diag([-1.0, -2.0]).T + [0.02, 0.0]
    p = Plant(MDMS, [BOX], [(0.25, 0.1, 0.3)], MU, velocities=[(0.01, 0.0, 0.2)])
    for _ in range(300):
        s0 = p.state[0]
        p.step(V)
        s1 = p.state[0]
        F = p.cell_forces
        assert F.sum(axis=0) == pytest.approx(
            BOX.mass * (s1[3:5] - s0[3:5]) / p.dt, rel=1e-9, abs=1e-12
        )
        off = np.setdiff1d(np.arange(MDMS.n_cells), p.supports[0])
        assert np.all(F[off] == 0)


def test_callable_field_matches_array():
    V = (MDMS.positions - [0.3, 0.12]) @ np.diag([-1.0, -2.0]).T
    a = simulate(MDMS, [BOX], [(0.25, 0.1, 0.3)], V, 0.5, MU)
    b = simulate(MDMS, [BOX], [(0.25, 0.1, 0.3)], lambda t, s: V.copy(), 0.5, MU)
    # the array path runs Plant.advance (the same RK4 map, evaluated in bulk): rounding
    assert np.array_equal(a.t, b.t) and np.array_equal(a.n_supports, b.n_supports)
    assert np.abs(a.states - b.states).max() < 1e-12


def test_validation():
    with pytest.raises(ValueError, match="dt"):
        Plant(MDMS, [BOX], [(0.3, 0.12, 0)], 500.0, dt=0.01)  # > MAX_SUBSTEPS sub-steps
    with pytest.raises(ValueError, match="poses"):
        Plant(MDMS, [BOX], [(0.3, 0.12)], MU)
    with pytest.raises(ValueError, match="friction"):
        Plant(MDMS, [BOX], [(0.3, 0.12, 0)], MU, friction="glue")
    p = Plant(MDMS, [BOX], [(0.3, 0.12, 0)], MU)
    with pytest.raises(ValueError, match="V"):
        p.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="wheel_velocities"):
        simulate(MDMS, [BOX], [(0.3, 0.12, 0)], np.zeros((3, 2)), 1.0, MU)


@pytest.mark.parametrize("friction", ["viscous", "coulomb", "no-slip"])
def test_a_pickled_plant_continues_identically(friction):
    """A plant can be pickled mid-run (checkpoints, worker processes): the copy steps to
    the same bytes as the original (the right-hand side is rebuilt from the constants)."""
    import pickle

    V = (MDMS.positions - [0.3, 0.12]) @ np.diag([-0.5, -1.0]).T
    mu = {"viscous": MU, "coulomb": 0.3, "no-slip": 0.0}[friction]
    p = Plant(MDMS, [BOX], [(0.22, 0.10, 0.3)], mu, friction, dt=1e-3)
    for _ in range(300):
        p.step(0.3 * V)
    q = pickle.loads(pickle.dumps(p))
    assert np.array_equal(q.cell_forces, p.cell_forces)
    for _ in range(300):
        p.step(0.3 * V)
        q.step(0.3 * V)
        assert np.array_equal(p.state, q.state)
        assert np.array_equal(p.cell_forces, q.cell_forces)
    if friction == "viscous":
        a, b = p.advance(V, 2000, record_every=7), q.advance(V, 2000, record_every=7)
        assert np.array_equal(a[0], b[0]) and np.array_equal(p.cell_forces, q.cell_forces)
        assert p.n_support_changes[0] > 0
    assert p.n_support_changes[0] == q.n_support_changes[0]
