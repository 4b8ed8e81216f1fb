"""Open-loop simulations of §3.5, checked against computed predictions.

* elliptic field: the translation is exactly the mass-spring-damper of eq. 38, compared
  with its closed-form solution while the supports change many times;
* an object the orientability analysis calls orientable settles in the aligned
  equilibrium; one it calls unorientable settles in the secondary equilibrium that
  ``OrientabilityResult.settle`` predicts;
* squeeze field (Fig. 17): the object reaches the x-axis at a non-zero orientation
  that is a static equilibrium of the field.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import plant
from supervisor.analysis.orientability import orientability
from supervisor.openloop import open_loop_field, simulate_open_loop

S = 0.12  # lattice spacing (m), the prototype's
LAYOUT = plant.ArrayLayout.grid(15, 15, S)
XE = np.array([7 * S, 7 * S])  # elliptic equilibrium on cell (7, 7): offset (0, 0)
K = (-20.0, -40.0)  # k_syy < k_sxx < 0


def box(w, h, mass=1.0):
    return plant.RigidObject("box", plant.Shape.rectangle(w * S, h * S), mass)


def msd(t, x0, k, m, c):
    """Closed-form solution of m x'' = k x - c x' from rest at x0 (underdamped)."""
    wn = math.sqrt(-k / m)
    zeta = c / (2 * math.sqrt(-k * m))
    assert zeta < 1
    wd = wn * math.sqrt(1 - zeta**2)
    return x0 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))


def test_elliptic_translation_is_exactly_eq38():
    mu, mass = 0.3, 1.0
    obj = box(3.1, 2.1, mass)
    x0 = np.array([0.10, -0.08])
    tr = simulate_open_loop(
        LAYOUT,
        obj,
        (*(XE + x0), 0.6),
        "elliptic",
        duration=6.0,
        mu=mu,
        k=K,
        equilibrium=XE,
        record_every=5,
    )
    assert tr.status == ["moving"]
    assert tr.n_support_changes[0] > 10  # the identity must hold across support changes
    c = mu * obj.weight
    ex = msd(tr.t, x0[0], K[0], mass, c)
    ey = msd(tr.t, x0[1], K[1], mass, c)
    # RK4 at dt = 1e-3 with located switches: error far below a micrometre
    np.testing.assert_allclose(tr.states[:, 0, 0] - XE[0], ex, atol=1e-7)
    np.testing.assert_allclose(tr.states[:, 0, 1] - XE[1], ey, atol=1e-7)
    assert np.ptp(tr.states[:, 0, 2]) > 0.1  # while the object also turned


def wrapped(theta):
    return (theta + math.pi / 2) % math.pi - math.pi / 2


def test_orientable_object_settles_aligned():
    """3.1 x 2.1 (the paper's global positive rotation property): from off-centre and
    turned by 34 degrees it ends in the aligned equilibrium predicted by the analysis
    (tolerance 1e-3 rad)."""
    r = orientability(3.1, 2.1)
    assert r.paper_globally_stable and r.settle(0.6) is r.aligned_equilibrium
    aligned = r.aligned_equilibrium
    tr = simulate_open_loop(
        LAYOUT,
        box(3.1, 2.1),
        (XE[0] + 0.1, XE[1] - 0.08, 0.6),
        "elliptic",
        duration=15.0,
        mu=0.3,
        k=K,
        equilibrium=XE,
        record_every=50,
    )
    theta = wrapped(tr.final[0, 2])
    assert aligned.contains(theta, 1e-3), (math.degrees(theta), aligned)
    assert abs(theta) < 0.06  # "very close to aligned with the array (but not quite)"
    assert np.hypot(*(tr.final[0, :2] - XE)) < 1e-6


@pytest.mark.parametrize("theta0_deg", [80.0, -75.0])
def test_unorientable_object_settles_at_predicted_secondary_equilibrium(theta0_deg):
    """2.6 x 2.1 (not globally stable): released at the equilibrium position at
    theta0, it turns until the torque of eq. 44 vanishes and rests in the secondary
    equilibrium that the analysis predicts (tolerance 1e-3 rad), well away from 0."""
    r = orientability(2.6, 2.1)
    assert not r.globally_stable
    theta0 = math.radians(theta0_deg)
    predicted = r.settle(theta0)
    assert predicted in r.secondary_equilibria
    tr = simulate_open_loop(
        LAYOUT,
        box(2.6, 2.1),
        (XE[0], XE[1], theta0),
        "elliptic",
        duration=8.0,
        mu=0.3,
        k=K,
        equilibrium=XE,
        record_every=50,
    )
    theta = wrapped(tr.final[0, 2])
    assert predicted.contains(theta, 1e-3), (math.degrees(theta), predicted)
    assert abs(tr.final[0, 5]) < 1e-6  # at rest
    assert abs(theta) > r.aligned_equilibrium.hi + 0.2


def test_squeeze_field_reaches_axis_at_nonzero_orientation():
    """Fig. 17: the squeeze field brings the object onto the x-axis but not to theta = 0;
    the final pose is a static equilibrium of the field (zero force and torque, computed
    with the plant), so continuous-field theory's theta = 0 is not reached."""
    obj = box(3.6, 2.6)
    speed, mu = 0.05, 5.0
    tr = simulate_open_loop(
        LAYOUT,
        obj,
        (XE[0] + 0.03, XE[1] + 2 * S, 0.3),
        "squeeze",
        duration=15.0,
        mu=mu,
        speed=speed,
        axis_y=XE[1],
        record_every=100,
    )
    assert tr.status == ["moving"]
    x, y, theta = tr.final[0, :3]
    assert abs(y - XE[1]) < 0.01 * S
    V = open_loop_field(LAYOUT, obj, "squeeze", speed=speed, axis_y=XE[1])

    def wrench_on_axis(th):
        idx = plant.supports(LAYOUT, obj, (x, XE[1], th))
        cells = LAYOUT.positions[idx]
        N = plant.normal_forces(cells, (x, XE[1]), obj.weight)
        return plant.wrench(cells, N, V[idx], (x, XE[1]), (0, 0), 0.0, mu)

    f, tau = wrench_on_axis(theta)
    scale = mu * obj.weight * speed
    assert abs(f[1]) < 1e-9 * scale and abs(tau) < 1e-9 * scale * S
    assert abs(wrapped(theta)) > 0.05  # clearly not aligned (about 13 degrees)
    # started at 0.3 rad, turned toward the axis while squeezed, stopped on entering
    # the zero-torque range: the torque just past the stopping angle is non-zero
    assert abs(wrench_on_axis(theta + 0.05)[1]) > 1e-3 * scale * S


def test_open_loop_field_choices_and_errors():
    obj = box(3.1, 2.1)
    V = open_loop_field(LAYOUT, obj, "elliptic", mu=2.0, k=K, equilibrium=XE)
    np.testing.assert_allclose(V[LAYOUT.cell_at(7, 7)], 0.0)
    U = open_loop_field(LAYOUT, obj, "uniform", velocity=(0.1, 0))
    assert np.all(U[:, 0] == 0.1)
    R = open_loop_field(LAYOUT, obj, "radial", speed=0.2)
    np.testing.assert_allclose(np.hypot(*R[1:].T)[np.hypot(*R[1:].T) > 0], 0.2)
    arr = open_loop_field(LAYOUT, obj, lambda p: np.zeros_like(p))
    assert arr.shape == (LAYOUT.n_cells, 2)
    with pytest.raises(ValueError, match="field"):
        open_loop_field(LAYOUT, obj, "spiral")
    with pytest.raises(ValueError, match="field"):
        open_loop_field(LAYOUT, obj, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="k"):
        open_loop_field(LAYOUT, obj, "elliptic", k=(1.0,))
    with pytest.raises(ValueError, match="pose"):
        simulate_open_loop(LAYOUT, obj, (0.1, 0.2), "uniform", duration=0.1)
    with pytest.raises(ValueError, match="mu"):
        simulate_open_loop(LAYOUT, obj, (0.8, 0.8, 0), "elliptic", mu=0.0, duration=0.1)
