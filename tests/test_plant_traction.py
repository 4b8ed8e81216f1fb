"""plant.traction: per-cell reference sum vs the constants of motion (eq. 14-28)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant import ConstantsOfMotion, NoSlipMotor, cell_forces, normal_forces, wrench

J = np.array([[0, 1], [-1, 0]])


def cross2(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _config(seed, offset=20.0):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 14))
    P = rng.uniform(-0.3, 0.3, (n, 2)) + rng.uniform(-offset, offset, 2)
    cm = rng.dirichlet(np.ones(n) * 4) @ P
    W = float(rng.uniform(1, 50))
    N = normal_forces(P, cm, W)
    A = N > 0
    V = rng.normal(0, 0.2, (n, 2))
    vel = rng.normal(0, 0.1, 2)
    w = float(rng.normal(0, 1))
    return P[A], N[A], V[A], cm, vel, w, W


def _wrench_eq18_eq23(C, X, v, w):
    """The wrench from the array-frame attributes, literally eq. 18 and 23 (with the
    no-slip lever of eq. 28 and the sign of eq. 19/22)."""
    F = C.k_s @ X + C.f_o
    L = C.lever[0] - C.lever[1] * X
    f = F - C.b_trans * v + w * np.array([L[1], -L[0]])
    e0, e, e2 = C.rot_damping
    tau = C.tau_o + C.k_stau @ X - cross2(X, F) - cross2(L, v) - w * (e0 + e @ X + e2 * X @ X)
    return f, float(tau)


def _slip_signs(P, V, cm, vel, w):
    r = P - cm
    u = np.stack([vel[0] - w * r[:, 1], vel[1] + w * r[:, 0]], 1)
    return np.sign(V - u)


@settings(max_examples=120, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["viscous", "coulomb", "no-slip"]))
def test_lifted_constants_agree_with_per_cell_sum(seed, friction):
    P, N, V, cm, vel, w, W = _config(seed)
    mu, motor = 5.0, NoSlipMotor()
    signs = _slip_signs(P, V, cm, vel, w) if friction == "coulomb" else None
    f_ref, t_ref = wrench(P, N, V, cm, vel, w, mu, friction, motor)
    C = ConstantsOfMotion(P, V, W, mu, friction, motor, signs=signs)
    scale = np.abs(f_ref).max() + abs(t_ref) + 1e-300
    for f, t in (C.wrench(cm, vel, w), _wrench_eq18_eq23(C, cm, vel, w)):
        assert np.abs(f - f_ref).max() <= 1e-9 * scale
        assert abs(t - t_ref) <= 1e-9 * scale


def test_eq18_eq23_literal_definitions():
    """k_s, f_o, k_stau, tau_o from the literal eq. 18/23 formulas in array coordinates."""
    P, N, V, cm, vel, w, W = _config(7, offset=1.0)
    mu = 3.0
    B = np.vstack([np.ones(len(P)), P.T])
    T = B.T @ np.linalg.inv(B @ B.T)
    Vm = V.T  # 2 x n  (eq. 15)
    k_s = mu * W * Vm @ T @ np.array([[0, 0], [1, 0], [0, 1]])
    f_o = mu * W * Vm @ T @ np.array([1, 0, 0])
    R = P[:, 0] * V[:, 1] - P[:, 1] * V[:, 0]
    tau_o = mu * W * R @ T @ np.array([1, 0, 0])
    k_stau = mu * W * R @ T @ np.array([[0, 0], [1, 0], [0, 1]])
    C = ConstantsOfMotion(P, V, W, mu)
    assert C.k_s == pytest.approx(k_s, rel=1e-9, abs=1e-12)
    assert C.f_o == pytest.approx(f_o, rel=1e-9, abs=1e-12)
    assert C.tau_o == pytest.approx(tau_o, rel=1e-9, abs=1e-12)
    assert C.k_stau == pytest.approx(k_stau, rel=1e-9, abs=1e-12)
    assert C.b_trans == pytest.approx(mu * W)
    # eq. 22 with the damping sum calX N^T evaluated directly
    calX = (P**2).sum(1)
    tau22 = mu * R @ N - mu * cross2(cm, Vm @ N) - w * mu * (calX @ N - W * cm @ cm)
    assert C.wrench(cm, vel, w)[1] == pytest.approx(tau22, rel=1e-9)
    # eq. 17
    assert C.wrench(cm, vel, w)[0] == pytest.approx(mu * Vm @ N - mu * vel * W, rel=1e-9)


def test_eq23_torque_sign():
    """-X_cm x (f_o + k_s X_cm) (eq. 22) and not the printed +X_cm x (...) of eq. 23."""
    P, N, V, cm, vel, _w, W = _config(11, offset=1.0)
    C = ConstantsOfMotion(P, V, W, 2.0)
    F = C.k_s @ cm + C.f_o
    _, t_ref = wrench(P, N, V, cm, vel, 0.0, 2.0)
    base = C.tau_o + C.k_stau @ cm
    assert t_ref == pytest.approx(base - cross2(cm, F), rel=1e-9)
    assert abs(t_ref - (base + cross2(cm, F))) > 1e-6 * abs(cross2(cm, F))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(-5, 5), st.floats(-1, 1), st.floats(-1, 1))
def test_viscous_identities_eq17_eq22(seed, w2, vx2, vy2):
    P, N, V, cm, vel, w, W = _config(seed)
    f1, t1 = wrench(P, N, V, cm, vel, w, 5.0)
    f2, _ = wrench(P, N, V, cm, vel, w2, 5.0)
    _, t3 = wrench(P, N, V, cm, (vx2, vy2), w, 5.0)
    s = np.abs(f1).max() + abs(t1)
    assert np.abs(f1 - f2).max() <= 1e-9 * s  # eq. 17: f independent of omega
    assert abs(t1 - t3) <= 1e-9 * s  # eq. 22: tau independent of Xdot_cm
    # uniform wheel speeds: f = mu W (V - Xdot) exactly, whatever the supports
    U = np.tile([0.1, -0.05], (len(P), 1))
    f, t = wrench(P, N, U, cm, vel, 0.0, 5.0)
    assert f == pytest.approx(5.0 * W * (np.array([0.1, -0.05]) - vel), rel=1e-12)
    assert abs(t) <= 1e-9 * np.abs(f).max()


def test_coulomb_each_wheel_along_its_axis():
    P = np.array([[0, 0], [1, 0], [0, 1]], float)
    N = np.array([1.0, 2.0, 3.0])
    V = np.array([[0.5, 0.0], [-0.5, 0.2], [0.0, -0.1]])
    f = cell_forces(P, N, V, (0.3, 0.3), (0.1, 0.0), 0.0, 0.4, "coulomb")
    assert f == pytest.approx(0.4 * np.array([[1, 0], [-2, 2], [-3, -3]]))


def test_noslip_eq27_eq28():
    m = NoSlipMotor(R_m=2.0, B_m=0.1, K_m=0.5, G=4.0)
    kf, b = 0.5 * 4 / 2, 0.1 + 0.25 / 2 + 0.5 * 4 / 2
    assert (m.force_gain, m.damping) == pytest.approx((kf, b))
    P = np.array([[0, 0], [1, 0], [0, 1], [1, 1.5]], float)
    r = np.array([[0.1, 0], [0.2, 0.1], [0, 0], [-0.1, 0.3]])
    cm, vel, w = np.array([0.4, 0.6]), np.array([0.05, -0.02]), 0.7
    f, tau = wrench(P, None, r, cm, vel, w, 0.0, "no-slip", m)
    n = len(P)
    f28 = kf * r.sum(0) - n * b * vel + w * b * J @ (P.sum(0) - n * cm)
    assert f == pytest.approx(f28, rel=1e-12)
    C = ConstantsOfMotion(P, r, 1.0, 0.0, "no-slip", m)
    f2, t2 = C.wrench(cm, vel, w)
    assert f2 == pytest.approx(f, rel=1e-12) and t2 == pytest.approx(tau, rel=1e-12)


def test_validation():
    P = np.array([[0, 0], [1, 0], [0, 1]], float)
    N = np.ones(3)
    with pytest.raises(ValueError, match="friction"):
        wrench(P, N, np.zeros((3, 2)), (0.3, 0.3), (0, 0), 0, 1.0, "sticky")
    with pytest.raises(ValueError, match="V"):
        wrench(P, N, np.zeros((2, 2)), (0.3, 0.3), (0, 0), 0, 1.0)
    with pytest.raises(ValueError, match="mu"):
        wrench(P, N, np.zeros((3, 2)), (0.3, 0.3), (0, 0), 0, -1.0)
    with pytest.raises(ValueError, match="motor"):
        wrench(P, N, np.zeros((3, 2)), (0.3, 0.3), (0, 0), 0, 1.0, "no-slip")
    with pytest.raises(ValueError, match="N"):
        wrench(P, -N, np.zeros((3, 2)), (0.3, 0.3), (0, 0), 0, 1.0)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_viscous_fast_packing_agrees_with_constants_of_motion(seed):
    """The integrator's viscous coefficient map (one product per new V) against the
    public ConstantsOfMotion, and its dynamics against the per-cell sum."""
    from plant.constants_of_motion import SupportGeometry, ViscousMap
    from plant.dynamics import lifted_dynamics

    P, N, V, cm, vel, w, W = _config(seed)
    mu = 5.0
    C = ConstantsOfMotion(P, V, W, mu)
    fast = ViscousMap(SupportGeometry(P), mu * W).constants(V)
    scale = max(abs(x) for x in C.lifted) + 1e-300
    assert fast._fields == C.lifted._fields
    for name, a, b in zip(fast._fields, fast, C.lifted, strict=True):
        assert abs(a - b) <= 1e-12 * scale, name
    fx, fy, tau = lifted_dynamics(fast)(*cm, *vel, w)
    f_ref, t_ref = wrench(P, N, V, cm, vel, w, mu)
    s = np.abs(f_ref).max() + abs(t_ref) + 1e-300
    assert abs(fx - f_ref[0]) + abs(fy - f_ref[1]) + abs(tau - t_ref) <= 1e-9 * s
