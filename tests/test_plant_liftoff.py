"""Lift-off at the boundary: cells exactly at N_i = 0, whole lattice rows switching at once.

Regression tests for the spurious "tipped_off" ("normal forces did not settle on a
consistent set of supports") with the CM well inside its supports: the active-set
iteration of plant.normal_forces never terminated when a cell sat within rounding of
the lift-off boundary, which is exactly where the integrator's switch bisection puts
the state. The object must only stop when it physically cannot be carried.
"""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant import ArrayLayout, Plant, RigidObject, Shape, normal_forces, simulate

MU = 5.0


def _consistent_sets(P, cm, W, tol):
    """Brute force: N of every support subset whose eq. 13 solution is consistent
    (carrying cells N >= -tol, lifted cells not compressed by more than tol)."""
    n = len(P)
    Bt = np.column_stack([np.ones(n), P - cm])
    out = []
    for k in range(3, n + 1):
        for sub in itertools.combinations(range(n), k):
            m = np.zeros(n, bool)
            m[list(sub)] = True
            BA = Bt[m]
            H = BA.T @ BA
            if np.linalg.cond(H) > 1e12:
                continue
            p = -np.linalg.solve(H, [W, 0.0, 0.0])
            pen = -(Bt @ p)
            if pen[m].min() >= -tol and (m.all() or pen[~m].max() <= tol):
                N = np.where(m, np.maximum(pen, 0.0), 0.0)
                out.append(N)
    return out


@settings(max_examples=80, deadline=None)
@given(
    st.integers(2, 3),
    st.integers(2, 3),
    st.integers(0, 2**31 - 1),
    st.sampled_from([0.0, 1e-16, -1e-16, 1e-13, -1e-13, 1e-11, -1e-11]),
)
def test_cell_exactly_at_liftoff_boundary(rows, cols, seed, delta):
    """Lattice-aligned supports with the CM on (or within rounding of) the line where one
    cell's eq. 13 load is zero: a consistent set exists (the CM is inside the hull), so
    normal_forces must find it; it equals the brute-force consistent set."""
    rng = np.random.default_rng(seed)
    s = 0.12
    P = s * np.array([[c, r] for r in range(rows) for c in range(cols)], float)
    P += s * rng.integers(0, 8, 2)
    n = len(P)
    W = 9.81
    o = P.mean(axis=0)
    Pc = P - o
    Bt = np.column_stack([np.ones(n), Pc])
    M = np.linalg.solve(Bt.T @ Bt, Bt.T).T  # N / W = M [1; X - o]
    k = int(rng.integers(n))
    g = M[k, 1:]
    if g @ g < 1e-12:
        return  # the centre cell of a 3 x 3 block carries W / 9 wherever the CM is
    X = o + rng.dirichlet(np.ones(n)) @ Pc
    X = X - (M[k, 0] + g @ (X - o)) * g / (g @ g)  # N_k = 0 on the full set
    X = X + delta * rng.standard_normal(2)
    lo, hi = P.min(axis=0), P.max(axis=0)
    if np.any(lo + 1e-6 >= X) or np.any(hi - 1e-6 <= X):
        return  # not strictly inside the hull: a genuine tip-off
    N = normal_forces(P, X, W)
    assert np.all(N >= 0.0)
    B = np.vstack([np.ones(n), P.T])
    assert pytest.approx(W * np.array([1.0, *X]), rel=1e-12, abs=1e-12) == B @ N  # eq. 3-5
    ref = _consistent_sets(P, X, W, 1e-9 * W)
    assert ref, "brute force found no consistent set"
    assert min(np.abs(N - r).max() for r in ref) < 1e-9


# One-step repro from the closed-loop computed-field scenario (NOTES-supervisor-run.md):
# box 0.372 x 0.252 on a 10 x 10 lattice, uniform + computed rotational field.
_REPRO_STATE = [
    0.6389068723515037,
    0.6291844311941246,
    0.03304816076711001,
    -0.08609433794255102,
    -0.07309407055683362,
    -0.14530437737449062,
]
_REPRO_U = np.array([-0.08065799987890207, -0.0727294036241587])
_REPRO_C = -0.00134752949101366


def _repro():
    L = ArrayLayout.grid(10, 10, 0.12)
    box = RigidObject("box", Shape.rectangle(0.372, 0.252), 1.0)
    rel = L.positions - _REPRO_STATE[:2]
    r2 = (rel**2).sum(axis=1)
    V = _REPRO_U + _REPRO_C * np.stack([-rel[:, 1], rel[:, 0]], axis=1) / r2[:, None]
    return L, box, V


def test_repro_step_with_cell_at_liftoff_keeps_moving():
    L, box, V = _repro()
    s = np.array([_REPRO_STATE])
    p = Plant(L, [box], s[:, :3], MU, dt=1e-3, velocities=s[:, 3:])
    p.step(V)
    assert p.status == ["moving"], p.stop_reason
    # against the same step in 64 sub-steps (every switch located again)
    q = Plant(L, [box], s[:, :3], MU, dt=1e-3 / 64, velocities=s[:, 3:])
    for _ in range(64):
        q.step(V)
    assert q.status == ["moving"]
    err = np.abs(p.state[0] - q.state[0])
    assert err[:3].max() < 1e-11 and err[3:].max() < 1e-10
    # and it goes on moving (the field held: a constant-velocity drift)
    for _ in range(300):
        p.step(V)
    assert p.status == ["moving"] and p.n_supports[0] >= 3


@pytest.mark.parametrize("U", [(0.0, 0.1), (0.1, 0.1), (0.07, 0.03), (-0.1, -0.06)])
@pytest.mark.parametrize("y0", [0.6, 0.63, 0.66, 0.725])
def test_lattice_aligned_box_uniform_field_closed_form(U, y0):
    """theta = 0 exactly: whole rows of cells enter and leave together. A uniform field
    gives f = mu W (U - v) and no torque on every support set, so
    v = U (1 - exp(-t / tau)) whatever the supports do (tau = m / (mu W))."""
    L = ArrayLayout.grid(11, 11, 0.12)
    box = RigidObject("box", Shape.rectangle(0.37, 0.25), 1.0)
    U = np.array(U)
    V = np.tile(U, (L.n_cells, 1))
    x0 = np.array([0.6, y0])
    tr = simulate(L, [box], [(*x0, 0.0)], V, 2.0, MU, dt=1e-3)
    assert tr.status == ["moving"], tr.stop_reason
    assert tr.n_support_changes[0] >= 2
    tau = box.mass / (MU * box.weight)
    t = tr.t
    v = U[None] * (1 - np.exp(-t / tau))[:, None]
    x = x0 + U[None] * (t - tau * (1 - np.exp(-t / tau)))[:, None]
    assert tr.states[:, 0, 3:5] == pytest.approx(v, abs=1e-8)
    assert tr.states[:, 0, 0:2] == pytest.approx(x, abs=1e-10)
    assert np.abs(tr.states[:, 0, 2]).max() < 1e-12 and np.abs(tr.states[:, 0, 5]).max() < 1e-9


def _translate_run(dt, duration=3.0):
    """Closed-loop translation with the kinematic rotational field to theta_r = 0 (eq. 65)
    plus the uniform field (eq. 53) with K_f = 40: theta converges to ~1e-19, so the box
    edges end up lattice-aligned (NOTES-circle.md)."""
    L = ArrayLayout.grid(11, 11, 0.12)
    box = RigidObject("box", Shape.rectangle(0.37, 0.25), 1.0)
    x0 = np.array([0.631, 0.647])
    target = x0 + np.array([0.17, 0.11])
    K = 39.241318060614624  # the eq. 73 bound of this box (alpha = 1)
    p = Plant(L, [box], [(*x0, 0.5)], MU, dt=dt)
    P = L.positions
    for _ in range(round(duration / dt)):
        x, y, th = p.state[0, :3]
        rel = P - (x, y)
        V = K * (0.0 - th) * np.stack([-rel[:, 1], rel[:, 0]], axis=1)
        V += 40.0 * (target - (x, y)) / (MU * box.weight)
        p.step(V)
        if p.status[0] != "moving":
            break
    return p, target


def test_lattice_aligned_closed_loop_translation_keeps_moving():
    ref, target = _translate_run(1.25e-4)
    assert ref.status == ["moving"]
    for dt in (1e-3, 5e-4, 2.5e-4):
        p, _ = _translate_run(dt)
        assert p.status == ["moving"], (dt, p.stop_reason)
        assert p.n_support_changes[0] >= 10
        # same path as the fine-step run: the loop is sampled (zero-order hold) at dt, so
        # the difference is first order in dt (measured 1.56e-2 m/s * (dt - dt_ref))
        err = np.abs(p.state[0, :2] - ref.state[0, :2]).max()
        assert err < 2e-2 * (dt - 1.25e-4)
        assert abs(p.state[0, 2]) < 1e-12  # theta converged: lattice-aligned
    x0 = np.array([0.631, 0.647])
    assert np.abs(ref.state[0, :2] - target).max() < 0.1 * np.abs(target - x0).max()
