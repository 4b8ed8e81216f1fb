"""plant.normal_forces: eq. 8-13 against direct least squares, a QP with lift-off, tip-off."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from plant import TipOffError, normal_forces


def _eq8_direct(P, cm, W):
    """Solve the (n+3) x (n+3) system of eq. 8 directly."""
    n = len(P)
    A = np.zeros((n + 3, n + 3))
    A[:n, :n] = np.eye(n)
    A[:n, n] = 1
    A[:n, n + 1] = P[:, 0]
    A[:n, n + 2] = P[:, 1]
    A[n, :n] = 1
    A[n + 1, :n] = P[:, 0]
    A[n + 2, :n] = P[:, 1]
    rhs = np.zeros(n + 3)
    rhs[n:] = W * np.array([1, cm[0], cm[1]])
    return np.linalg.solve(A, rhs)[:n]


def test_symmetric_square_and_three_cells():
    P = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], float)
    assert normal_forces(P, (0.5, 0.5), 8.0) == pytest.approx([2, 2, 2, 2])
    P3 = np.array([[0, 0], [1, 0], [0, 1]], float)
    # statically determinate: N = W * barycentric coordinates of the CM
    N = normal_forces(P3, (0.2, 0.3), 10.0)
    assert pytest.approx([5.0, 2.0, 3.0]) == N


@settings(max_examples=60, deadline=None)
@given(st.integers(3, 15), st.integers(0, 2**31 - 1))
def test_without_liftoff_equals_eq8_and_min_norm_least_squares(n, seed):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-1, 1, (n, 2)) + rng.uniform(-50, 50, 2)
    w = rng.dirichlet(np.ones(n) * 5)
    cm = w @ P  # strictly inside the hull
    W = 9.81
    B = np.vstack([np.ones(n), P.T])
    N_ls = np.linalg.lstsq(B, W * np.array([1, *cm]), rcond=None)[0]  # min-norm solution
    if np.any(N_ls < 1e-9):
        return  # lift-off case: covered below
    N = normal_forces(P, cm, W)
    # three solvers of the same (possibly ill-conditioned: nearly colinear supports far
    # from the origin) system agree to within rounding amplified by its condition number
    rel = max(1e-8, 1e-14 * np.linalg.cond(B))
    assert pytest.approx(N_ls, rel=rel, abs=1e-9) == N
    assert pytest.approx(_eq8_direct(P, cm, W), rel=rel, abs=1e-9) == N


@settings(max_examples=40, deadline=None)
@given(st.integers(4, 12), st.integers(0, 2**31 - 1))
def test_liftoff_equals_nonnegative_qp(n, seed):
    """With lift-off N minimises the spring energy sum(N^2) s.t. eq. 3-5 and N >= 0."""
    rng = np.random.default_rng(seed)
    P = rng.uniform(0, 1, (n, 2))
    w = rng.dirichlet(np.ones(n) * 0.3)
    cm = w @ P
    W = 2.0
    try:
        N = normal_forces(P, cm, W)
    except TipOffError:
        return
    B = np.vstack([np.ones(n), P.T])
    b = W * np.array([1, *cm])
    res = minimize(
        lambda x: 0.5 * x @ x,
        np.full(n, W / n),
        jac=lambda x: x,
        constraints=[{"type": "eq", "fun": lambda x: B @ x - b, "jac": lambda x: B}],
        bounds=[(0, None)] * n,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert res.success
    assert pytest.approx(res.x, abs=1e-5) == N
    assert np.all(N >= 0)
    assert pytest.approx(b, rel=1e-10, abs=1e-12) == B @ N  # eq. 3-5


def test_liftoff_and_reengagement_consistency():
    P = np.array([[0, 0], [1, 0], [0, 1], [1, 1], [2, 0], [2, 1]], float)
    N = normal_forces(P, (0.2, 0.5), 1.0)
    assert N[4] == 0 and N[5] == 0
    assert N[:4] == pytest.approx([0.4, 0.1, 0.4, 0.1])
    # the plane of the bottom (linear in x here) would not compress the lifted cells
    assert 0.4 - 0.3 * 2 < 0


@pytest.mark.parametrize(
    "P, cm, kind",
    [
        ([[0, 0], [1, 0]], (0.5, 0), "too_few"),
        ([[0, 0], [1, 0], [2, 0], [3, 0]], (1.0, 0), "colinear"),
        ([[0, 0], [1, 0], [0, 1], [1, 1]], (1.5, 0.5), "outside_hull"),
        ([[0, 0], [1, 0], [0, 1], [1, 1]], (1.0, 0.5), "outside_hull"),  # on the edge
    ],
)
def test_tipoff(P, cm, kind):
    with pytest.raises(TipOffError) as ei:
        normal_forces(np.array(P, float), cm, 1.0)
    assert ei.value.kind == kind
    assert isinstance(ei.value, ValueError) and ei.value.reason


def test_validation():
    P = np.array([[0, 0], [1, 0], [0, 1]], float)
    with pytest.raises(ValueError, match="weight"):
        normal_forces(P, (0.2, 0.2), -1)
    with pytest.raises(ValueError, match="cm"):
        normal_forces(P, (0.2,), 1)
    with pytest.raises(ValueError, match="cells"):
        normal_forces(np.zeros((3, 3)), (0.2, 0.2), 1)
