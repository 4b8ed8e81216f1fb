"""The scalar per-cell field path (fields.*_at) against the vectorised laws (eq. 53/59/65)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware import fields


def _random_cases(seed: int, n: int = 400):
    rng = np.random.default_rng(seed)
    cells = rng.uniform(-0.5, 0.5, size=(n, 2))
    cells[:20] *= 1e-3  # close to the CM: large computed speeds, saturated
    cells[20] = 0.0  # the cell at the CM (eq. 59 singular: idle)
    cells[21] = (0.0, 0.3)
    cells[22] = (-0.2, 0.0)
    return rng, cells


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kinematic_rotational_at_matches_vectorised(seed):
    rng, cells = _random_cases(seed)
    for td, alpha in [(rng.normal() * 3, rng.uniform(0.1, 5)) for _ in range(5)] + [(0.0, 1.0)]:
        V = fields.kinematic_rotational(cells, td, alpha)
        S = np.array([fields.kinematic_rotational_at(x, y, td, alpha) for x, y in cells])
        assert np.allclose(S, V, rtol=0.0, atol=1e-12)
        # independent closed form: rigid rotation at rate td*alpha
        assert np.allclose(S[:, 0], -td * alpha * cells[:, 1], rtol=0, atol=1e-12)
        assert np.allclose(S[:, 1], td * alpha * cells[:, 0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("v_max", [None, 0.05, 0.45])
def test_computed_rotational_at_matches_vectorised(seed, v_max):
    rng, cells = _random_cases(seed)
    saturated = 0
    for _ in range(5):
        tau, mu, w = rng.normal() * 0.05, rng.uniform(0.5, 10), rng.uniform(1, 20)
        V = fields.computed_rotational(cells, tau, mu, w, v_max)
        S = np.array([fields.computed_rotational_at(x, y, tau, mu, w, v_max) for x, y in cells])
        assert np.allclose(S, V, rtol=0.0, atol=1e-12)
        assert S[20, 0] == 0.0 and S[20, 1] == 0.0  # the cell at the CM drives zero
        speed = np.hypot(S[:, 0], S[:, 1])
        if v_max is not None:
            assert np.all(speed <= v_max * (1 + 1e-12))
            saturated += int(np.sum(speed > v_max * (1 - 1e-12)))
        # eq. 59 direction: perpendicular to the position, torque sign of tau
        cross = cells[:, 0] * S[:, 1] - cells[:, 1] * S[:, 0]
        assert np.all(cross * np.sign(tau) >= 0.0)
        assert np.allclose(cells[:, 0] * S[:, 0] + cells[:, 1] * S[:, 1], 0.0, atol=1e-12)
    if v_max is not None:
        assert saturated > 0  # the saturation branch was exercised


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("v_max", [None, 0.05, 0.45])
def test_scalar_kernels_equal_the_vectorised_laws_bitwise(seed, v_max):
    """The kernels the firmware calls (and the validating *_at functions around them) give
    exactly the bits of a row of the vectorised field: one source for each law."""
    rng, cells = _random_cases(seed)
    for _ in range(5):
        td, alpha = rng.normal() * 3, rng.uniform(0.1, 5)
        V = fields.kinematic_rotational(cells, td, alpha)
        K = np.array([fields.kinematic_rotational_kernel(x, y, td * alpha) for x, y in cells])
        A = np.array([fields.kinematic_rotational_at(x, y, td, alpha) for x, y in cells])
        assert np.array_equal(K, V) and np.array_equal(A, V)
        tau, mu, w = rng.normal() * 0.05, rng.uniform(0.5, 10), rng.uniform(1, 20)
        V = fields.computed_rotational(cells, tau, mu, w, v_max)
        K = np.array(
            [fields.computed_rotational_kernel(x, y, tau / (mu * w), v_max) for x, y in cells]
        )
        A = np.array([fields.computed_rotational_at(x, y, tau, mu, w, v_max) for x, y in cells])
        assert np.array_equal(K, V) and np.array_equal(A, V)


def test_uniform_at_matches_vectorised():
    rng = np.random.default_rng(5)
    cells = rng.uniform(-1, 1, size=(3, 2))
    for _ in range(20):
        f = rng.normal(size=2) * 10
        mu, w = rng.uniform(0.5, 10), rng.uniform(1, 20)
        V = fields.uniform(cells, f, mu, w)
        S = fields.uniform_at(f, mu, w)
        assert np.allclose(V, np.array(S)[None, :], rtol=0, atol=1e-12)
        assert abs(S[0] - f[0] / (mu * w)) <= 1e-12 and abs(S[1] - f[1] / (mu * w)) <= 1e-12


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: fields.kinematic_rotational_at(float("nan"), 0.0, 1.0, 1.0), "cell_rel"),
        (lambda: fields.kinematic_rotational_at(0.0, 0.0, 1.0, 0.0), "alpha"),
        (lambda: fields.kinematic_rotational_at(0.0, 0.0, "x", 1.0), "torque_d"),
        (lambda: fields.computed_rotational_at(0.1, 0.0, 1.0, 1.0, 1.0, v_max=-1), "v_max"),
        (lambda: fields.computed_rotational_at(0.1, 0.0, 1.0, 0.0, 1.0), "mu"),
        (lambda: fields.computed_rotational_at(0.1, 0.0, 1.0, 1.0, -2.0), "weight"),
        (lambda: fields.uniform_at((1.0,), 1.0, 1.0), "force"),
        (lambda: fields.uniform_at((1.0, float("inf")), 1.0, 1.0), "force"),
    ],
)
def test_scalar_bad_arguments_name_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()
