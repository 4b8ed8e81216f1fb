"""The paper's identities for the manipulation fields (eq. 35-38, 49, 53-54, 59-62, 65-66).

Every net wrench is computed through the plant -- ``plant.normal_forces`` (eq. 13 with
lift-off) and the per-cell reference ``plant.wrench`` / ``plant.cell_forces`` (eq. 14)
with the object at rest, so the damping terms are excluded -- on random support sets
and object positions, and compared with the closed forms of the paper.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import plant
from firmware import fields

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MU = 4.0


@st.composite
def support_sets(draw):
    """(cells, cm): random supports and a CM strictly inside their hull.

    Either scattered points (any support set at all) or the cells of a square
    lattice under a rectangle at a random pose (the realistic case).
    """
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    if draw(st.booleans()):
        n = draw(st.integers(3, 25))
        centre = rng.uniform(-2.0, 2.0, 2)
        cells = centre + rng.uniform(-0.4, 0.4, (n, 2))
        w = rng.dirichlet(np.ones(n))
        cm = w @ cells
    else:
        s = draw(st.floats(0.05, 0.2))
        layout = plant.ArrayLayout.grid(14, 14, s)
        wdt = draw(st.floats(1.6, 5.0)) * s
        hgt = draw(st.floats(1.6, 5.0)) * s
        obj = plant.RigidObject("box", plant.Shape.rectangle(wdt, hgt), 1.0)
        x = draw(st.floats(4 * s, 9 * s))
        y = draw(st.floats(4 * s, 9 * s))
        th = draw(st.floats(-np.pi, np.pi))
        idx = plant.supports(layout, obj, (x, y, th))
        cells = layout.positions[idx]
        cm = np.array([x, y])
    assume(len(cells) >= 3)
    return np.asarray(cells, float), np.asarray(cm, float)


def carried(cells, cm, weight):
    try:
        return plant.normal_forces(cells, cm, weight)
    except plant.TipOffError:
        assume(False)


def net(cells, N, V, cm):
    """Net force and torque at rest (damping terms excluded)."""
    f, tau = plant.wrench(cells, N, V, cm, (0.0, 0.0), 0.0, MU)
    return np.asarray(f), float(tau)


# --------------------------------------------------------------------------- elliptic


@SETTINGS
@given(
    support_sets(),
    st.floats(-60.0, -1.0),
    st.floats(-60.0, -1.0),
    st.floats(0.5, 5.0),
    st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)),
)
def test_elliptic_constants_of_motion_are_designed_values(sc, kxx, kyy, mass, xe):
    """eq. 35/38: k_s = diag(k_sxx, k_syy) and f_o = -k_s X_e for any supports."""
    cells, cm = sc
    W = mass * plant.GRAVITY
    V = fields.elliptic(cells, kxx, kyy, MU, W, equilibrium=xe)
    try:
        com = plant.ConstantsOfMotion(cells, V, W, MU)
    except ValueError:
        assume(False)
    ks = np.diag([kxx, kyy])
    scale = max(abs(kxx), abs(kyy))
    np.testing.assert_allclose(com.k_s, ks, atol=1e-7 * scale)
    np.testing.assert_allclose(com.f_o, -ks @ np.asarray(xe), atol=1e-7 * scale * 3)
    # and through the per-cell reference: f = k_s (X_cm - X_e) at rest (eq. 38)
    N = carried(cells, cm, W)
    f, _ = net(cells, N, V, cm)
    np.testing.assert_allclose(f, ks @ (cm - np.asarray(xe)), atol=1e-7 * scale * 5)


def test_elliptic_formula_and_equilibrium():
    cells = np.array([[0.0, 0.0], [1.0, 2.0], [-3.0, 0.5]])
    V = fields.elliptic(cells, -2.0, -4.0, 0.5, 2.0, equilibrium=(1.0, 0.5))
    np.testing.assert_allclose(V, [[2.0, 2.0], [0.0, -6.0], [8.0, 0.0]])


# --------------------------------------------------------------------------- uniform


@SETTINGS
@given(support_sets(), st.tuples(st.floats(-20, 20), st.floats(-20, 20)), st.floats(0.3, 4.0))
def test_uniform_field_force_exact_zero_torque(sc, force, mass):
    """eq. 53/54: net force exactly the designed one and zero torque."""
    cells, cm = sc
    W = mass * plant.GRAVITY
    N = carried(cells, cm, W)
    V = fields.uniform(cells - cm, force, MU, W)
    f, tau = net(cells, N, V, cm)
    np.testing.assert_allclose(f, force, atol=1e-9 * (1 + np.abs(force).max()))
    assert abs(tau) <= 1e-9 * (1 + np.abs(force).max())


# --------------------------------------------------------------------------- computed rotational


def eq61_force(rel, torque):
    """Disturbance force of eq. 61 (both components), from the support sums."""
    x, y = rel[:, 0], rel[:, 1]
    r2 = x * x + y * y
    M = np.array(
        [
            [len(x), x.sum(), y.sum()],
            [x.sum(), (x * x).sum(), (x * y).sum()],
            [y.sum(), (x * y).sum(), (y * y).sum()],
        ]
    )
    gx = np.array([(-y / r2).sum(), (-x * y / r2).sum(), (-y * y / r2).sum()])
    gy = np.array([(x / r2).sum(), (x * x / r2).sum(), (x * y / r2).sum()])
    e1 = np.linalg.solve(M, [1.0, 0.0, 0.0])
    return torque * np.array([e1 @ gx, e1 @ gy])


@SETTINGS
@given(support_sets(), st.floats(-5.0, 5.0), st.floats(0.3, 4.0))
def test_computed_rotational_torque_exact_and_eq61_force(sc, torque, mass):
    """eq. 59/60: torque exactly tau, per-cell tau_i = N_i/W tau; force = eq. 61."""
    cells, cm = sc
    W = mass * plant.GRAVITY
    N = carried(cells, cm, W)
    rel = cells - cm
    assume(np.min(np.hypot(rel[:, 0], rel[:, 1])) > 1e-6)
    V = fields.computed_rotational(rel, torque, MU, W)
    f, tau = net(cells, N, V, cm)
    assert tau == pytest.approx(torque, abs=1e-9 * (1 + abs(torque)))
    fi = plant.cell_forces(cells, N, V, cm, (0.0, 0.0), 0.0, MU)
    tau_i = rel[:, 0] * fi[:, 1] - rel[:, 1] * fi[:, 0]
    np.testing.assert_allclose(tau_i, N / W * torque, atol=1e-9 * (1 + abs(torque)))
    # eq. 61 holds where eq. 13 needs no lift-off
    N13 = fields.normal_forces_eq13(rel, W)
    if np.all(N13 > 0):
        scale = abs(torque) / np.min(np.hypot(rel[:, 0], rel[:, 1]))
        np.testing.assert_allclose(f, eq61_force(rel, torque), atol=1e-8 * (1 + scale))


def test_computed_rotational_disturbance_nonzero_in_general():
    """eq. 61: an off-centre, asymmetric support set feels a net force."""
    rel = np.array([[0.3, 0.1], [-0.2, 0.25], [-0.15, -0.3], [0.25, -0.2], [0.05, 0.32]])
    W = 9.81
    N = plant.normal_forces(rel, (0.0, 0.0), W)
    V = fields.computed_rotational(rel, 1.0, MU, W)
    f, tau = net(rel, N, V, np.zeros(2))
    assert tau == pytest.approx(1.0)
    assert np.hypot(*f) > 0.05
    np.testing.assert_allclose(f, eq61_force(rel, 1.0), atol=1e-9)


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.integers(2, 12), st.floats(-5, 5), st.floats(0.3, 4.0))
def test_computed_rotational_no_force_on_radially_symmetric_supports(seed, half, torque, mass):
    """eq. 62: supports symmetric under X -> -X about the CM give zero net force."""
    rng = np.random.default_rng(seed)
    h = rng.uniform(-0.5, 0.5, (half, 2))
    assume(np.min(np.hypot(h[:, 0], h[:, 1])) > 1e-3)
    cm = rng.uniform(-1, 1, 2)
    cells = cm + np.vstack([h, -h])
    W = mass * plant.GRAVITY
    N = carried(cells, cm, W)
    V = fields.computed_rotational(cells - cm, torque, MU, W)
    f, tau = net(cells, N, V, cm)
    scale = (1 + abs(torque)) / np.min(np.hypot(h[:, 0], h[:, 1]))
    np.testing.assert_allclose(f, 0.0, atol=1e-9 * scale)
    assert tau == pytest.approx(torque, abs=1e-9 * scale)


def test_computed_rotational_saturation_and_singular_cell():
    rel = np.array([[0.0, 0.0], [0.01, 0.0], [0.3, 0.0], [0.0, -0.4], [-0.3, 0.3]])
    W, tau, vmax = 9.81, 2.0, 0.2
    free = fields.computed_rotational(rel, tau, MU, W)
    sat = fields.computed_rotational(rel, tau, MU, W, v_max=vmax)
    np.testing.assert_array_equal(free[0], 0.0)  # the cell at the CM is idle
    speed_free = np.hypot(free[:, 0], free[:, 1])
    speed_sat = np.hypot(sat[:, 0], sat[:, 1])
    assert np.all(speed_sat <= vmax * (1 + 1e-12))
    over = speed_free > vmax
    assert over.sum() >= 1
    np.testing.assert_allclose(sat[~over], free[~over])  # unsaturated cells untouched
    np.testing.assert_allclose(speed_sat[over], vmax)
    # directions kept: parallel to the unsaturated vectors
    cross = free[over, 0] * sat[over, 1] - free[over, 1] * sat[over, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)
    # torque lost = sum over saturated cells of (N_i/W) tau (1 - vmax/|V_i|)  (§4.2.2)
    cells = rel[1:]  # a carriable set without the singular cell
    N = plant.normal_forces(cells, (0.0, 0.0), W)
    V = fields.computed_rotational(cells, tau, MU, W, v_max=vmax)
    _, t = net(cells, N, V, np.zeros(2))
    sp = np.hypot(*fields.computed_rotational(cells, tau, MU, W).T)
    lost = np.sum(N / W * tau * np.clip(1 - vmax / sp, 0, None))
    assert t == pytest.approx(tau - lost)
    assert t < tau


# --------------------------------------------------------------------------- kinematic


@SETTINGS
@given(support_sets(), st.floats(-5.0, 5.0), st.floats(0.01, 3.0), st.floats(0.3, 4.0))
def test_kinematic_rotational_zero_force_and_eq66_torque(sc, torque_d, alpha, mass):
    """eq. 65/66: zero net force and torque tau_d mu alpha sum N_i r_i^2."""
    cells, cm = sc
    W = mass * plant.GRAVITY
    N = carried(cells, cm, W)
    rel = cells - cm
    V = fields.kinematic_rotational(rel, torque_d, alpha)
    f, tau = net(cells, N, V, cm)
    expected = torque_d * MU * alpha * np.sum(N * (rel**2).sum(axis=1))
    scale = (1 + abs(torque_d) * alpha) * W
    np.testing.assert_allclose(f, 0.0, atol=1e-9 * scale)
    assert tau == pytest.approx(expected, abs=1e-9 * scale)
    if abs(expected) > 1e-9 * scale:  # (a subnormal torque_d underflows to tau = 0)
        assert np.sign(tau) == np.sign(torque_d)


# --------------------------------------------------------------------------- pseudoinverse


@SETTINGS
@given(
    support_sets(),
    st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
    st.floats(-3, 3),
    st.floats(0.3, 4.0),
)
def test_pseudoinverse_field_applies_exact_force_and_torque(sc, force, torque, mass):
    """eq. 49: the centralised field applies exactly the requested wrench."""
    cells, cm = sc
    W = mass * plant.GRAVITY
    N = carried(cells, cm, W)
    rel = cells - cm
    V = fields.pseudoinverse_force_torque(rel, force, torque, MU, W, normal_forces=N)
    f, tau = net(cells, N, V, cm)
    scale = 1 + max(abs(torque), *np.abs(force))
    np.testing.assert_allclose(f, force, atol=1e-7 * scale)
    assert tau == pytest.approx(torque, abs=1e-7 * scale)
    # with eq. 13's own normal forces (no lift-off) the default path is exact too
    if np.all(fields.normal_forces_eq13(rel, W) > 1e-9 * W):
        V13 = fields.pseudoinverse_force_torque(rel, force, torque, MU, W)
        f13, tau13 = net(cells, N, V13, cm)
        np.testing.assert_allclose(f13, force, atol=1e-6 * scale)
        assert tau13 == pytest.approx(torque, abs=1e-6 * scale)


def test_pseudoinverse_is_minimum_norm():
    """eq. 49 is the least-squares (minimum sum of squared speeds) solution."""
    rng = np.random.default_rng(3)
    rel = rng.uniform(-0.3, 0.3, (8, 2))
    rel -= rel.mean(axis=0)
    W = 9.81
    V = fields.pseudoinverse_force_torque(rel, (1.0, -0.5), 0.2, MU, W)
    N = fields.normal_forces_eq13(rel, W)
    n = len(rel)
    Q = MU * np.block([[N, np.zeros(n)], [np.zeros(n), N], [-N * rel[:, 1], N * rel[:, 0]]])
    ref = np.linalg.lstsq(Q, [1.0, -0.5, 0.2], rcond=None)[0]
    np.testing.assert_allclose(np.concatenate([V[:, 0], V[:, 1]]), ref, atol=1e-10)


# --------------------------------------------------------------------------- open-loop fields


def test_squeeze_uniform_radial_definitions():
    cells = np.array([[0.0, 0.3], [1.0, -0.2], [2.0, 0.0], [0.5, 0.1]])
    V = fields.squeeze(cells, 0.05, axis_y=0.1)
    np.testing.assert_array_equal(V, [[0, -0.05], [0, 0.05], [0, 0.05], [0, 0]])
    U = fields.uniform_open(cells, (0.1, -0.2))
    np.testing.assert_array_equal(U, np.tile([0.1, -0.2], (4, 1)))
    R = fields.radial(cells, 0.2, centre=(0.5, 0.1))
    np.testing.assert_allclose(np.hypot(*R[:3].T), 0.2)
    np.testing.assert_array_equal(R[3], 0.0)
    d = np.array([0.5, 0.1]) - cells[:3]
    np.testing.assert_allclose(R[:3, 0] * d[:, 1] - R[:3, 1] * d[:, 0], 0, atol=1e-15)
    assert np.all(np.einsum("ij,ij->i", R[:3], d) > 0)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: fields.elliptic(np.zeros((3, 3)), -1, -2, 1, 1), "cells"),
        (lambda: fields.elliptic(np.zeros((3, 2)), -1, -2, 0.0, 1), "mu"),
        (lambda: fields.elliptic(np.zeros((3, 2)), -1, -2, 1, -1), "weight"),
        (lambda: fields.elliptic(np.zeros((3, 2)), np.nan, -2, 1, 1), "k_sxx"),
        (lambda: fields.elliptic(np.zeros((3, 2)), -1, -2, 1, 1, (0, 0, 0)), "equilibrium"),
        (lambda: fields.squeeze(np.zeros((3, 2)), -1.0), "speed"),
        (lambda: fields.radial(np.zeros((3, 2)), 1.0, centre="ab"), "centre"),
        (lambda: fields.uniform_open(np.zeros((3, 2)), (1, 2, 3)), "velocity"),
        (lambda: fields.uniform([[np.inf, 0]], (1, 0), 1, 1), "cells_rel"),
        (lambda: fields.uniform(np.zeros((3, 2)), (1, 0), 1, 0), "weight"),
        (lambda: fields.computed_rotational(np.ones((3, 2)), 1, 1, 1, v_max=0), "v_max"),
        (lambda: fields.computed_rotational(np.ones((3, 2)), "x", 1, 1), "torque"),
        (lambda: fields.kinematic_rotational(np.ones((3, 2)), 1, 0.0), "alpha"),
        (lambda: fields.pseudoinverse_force_torque(np.ones((2, 2)), (0, 0), 1, 1, 1), "cells_rel"),
        (
            lambda: fields.pseudoinverse_force_torque([[0, 0], [1, 0], [2, 0]], (0, 0), 1, 1, 1),
            "cells_rel",
        ),
    ],
)
def test_bad_arguments_name_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()
