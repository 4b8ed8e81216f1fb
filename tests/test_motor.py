"""plant.motor: DC gear-motor + wheel + encoder (eq. 27 lumped constants), presence sensor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import ArrayLayout, RigidObject, Shape, supports
from plant.motor import (
    MotorParams,
    WheelBank,
    local_to_world,
    presence,
    rotation_matrices,
    world_to_local,
)

P = MotorParams()


def test_default_lumped_constants_are_the_documented_ones() -> None:
    # K_m = k_t gear / r, B_m = b gear^2 / r^2, M = (J_r gear^2 + J_w) / r^2
    assert P.K_m == pytest.approx(0.004 * 50 / 0.02)
    assert P.B_m == pytest.approx(4e-7 * 50**2 / 0.02**2)
    assert P.mass == pytest.approx((1.2e-7 * 2500 + 2e-5) / 4e-4)
    assert P.speed_per_duty == pytest.approx(0.5333333, rel=1e-6)
    assert 1 / P.pole == pytest.approx(0.0355556, rel=1e-5)
    assert P.counts_per_metre == pytest.approx(48 * 50 / (2 * math.pi * 0.02))


@pytest.mark.parametrize(("duty", "load"), [(1.0, 0.0), (0.4, 2.0), (-0.7, -1.5)])
def test_open_loop_step_matches_the_analytic_first_order_response(duty, load) -> None:
    # M dv/dt = K_m (d V_s - K_m v)/R_m - B_m v - F  =>  v = v_ss (1 - e^{-a t}),
    # x = v_ss (t - (1 - e^{-a t})/a)
    wb = WheelBank(1)
    dt = 1e-3
    a = (P.B_m + P.K_m**2 / P.r_m) / P.mass
    v_ss = (P.K_m * duty * P.v_supply / P.r_m - load) / (P.B_m + P.K_m**2 / P.r_m)
    for k in range(1, 301):
        wb.step([[duty, 0.0]], [[load, 0.0]], dt, load_frame="local")
        t = k * dt
        assert wb.velocity_local[0, 0] == pytest.approx(v_ss * (1 - math.exp(-a * t)), abs=1e-12)
        assert wb.travel[0, 0] == pytest.approx(v_ss * (t - (1 - math.exp(-a * t)) / a), abs=1e-12)
    assert wb.velocity_local[0, 1] == 0.0


def test_steady_state_under_proportional_feedback_is_eq27() -> None:
    # u = G (r - v): eq. 27 says f = r K_m G / R_m - v (B_m + K_m^2/R_m + K_m G/R_m).
    # Drive one wheel with that law (small dt) against a constant load and check the
    # balance at steady state.
    G, r, F = 20.0, 0.2, 1.5  # V/(m/s), m/s, N
    wb = WheelBank(1)
    for _ in range(20000):
        v = wb.velocity_local[0, 0]
        duty = G * (r - v) / P.v_supply
        wb.step([[duty, 0.0]], [[F, 0.0]], 1e-4, load_frame="local")
    v = wb.velocity_local[0, 0]
    f_eq27 = r * P.K_m * G / P.r_m - v * (P.B_m + P.K_m**2 / P.r_m + P.K_m * G / P.r_m)
    assert f_eq27 == pytest.approx(F, rel=1e-9)


def test_duty_is_clipped_to_the_supply() -> None:
    a, b = WheelBank(1), WheelBank(1)
    a.step([[3.0, -3.0]], None, 0.5)
    b.step([[1.0, -1.0]], None, 0.5)
    np.testing.assert_array_equal(a.velocity_local, b.velocity_local)


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_rotated_cell_maps_its_wheels_into_world_axes(k) -> None:
    wb = WheelBank(1, rotations=np.array([k]))
    wb.step([[1.0, 0.0]], None, 1.0)  # x-wheel only, ~28 time constants: steady
    v = wb.surface_velocity[0]
    ang = k * math.pi / 2
    np.testing.assert_allclose(
        v, P.speed_per_duty * np.array([math.cos(ang), math.sin(ang)]), atol=1e-9
    )
    # a world-axes load along the x-wheel's direction slows the x-wheel only
    wb2 = WheelBank(1, rotations=np.array([k]))
    wb2.step([[1.0, 0.0]], [[math.cos(ang) * 3.0, math.sin(ang) * 3.0]], 1.0)
    assert wb2.velocity_local[0, 0] == pytest.approx(P.steady_speed(1.0, 3.0), abs=1e-9)
    assert abs(wb2.velocity_local[0, 1]) < 1e-12


def test_rotation_helpers_are_inverse_and_integer() -> None:
    rng = np.random.default_rng(0)
    rot = rng.integers(0, 4, 50)
    v = rng.normal(size=(50, 2))
    np.testing.assert_allclose(world_to_local(local_to_world(v, rot), rot), v)
    R = rotation_matrices(np.array([1]))[0]
    np.testing.assert_array_equal(R, [[0, -1], [1, 0]])


def test_encoder_counts_floor_the_travel_and_wrap_at_16_bits() -> None:
    wb = WheelBank(2)
    wb.travel[:] = [[1.0 / P.counts_per_metre * 10.5, -0.25 / P.counts_per_metre], [0, 0]]
    np.testing.assert_array_equal(wb.encoder_counts, [[10, -1], [0, 0]])
    wb.travel[1, 0] = 40000 / P.counts_per_metre + 1e-9
    assert wb.encoder_counts[1, 0] == 40000 - 65536
    assert wb.encoder_counts.dtype == np.int16


def test_presence_agrees_with_supports_and_with_an_offset_point_in_polygon() -> None:
    layout = ArrayLayout.grid(4, 6, 0.1, holes=[(1, 1)])
    box = RigidObject("box", Shape.rectangle(0.25, 0.17), 1.0)
    pose = (0.21, 0.14, 0.3)
    got = presence(layout, [box], [pose])
    want = np.zeros(layout.n_cells, bool)
    want[supports(layout, box, pose)] = True
    np.testing.assert_array_equal(got, want)
    assert got.sum() >= 3
    # shifted sensing point: brute-force half-plane test on the rectangle
    off = np.array([0.03, -0.02])
    got_off = presence(layout, [box], [pose], sensor_offset=off)
    q = layout.positions + off - np.array(pose[:2])
    c, s = math.cos(pose[2]), math.sin(pose[2])
    qx = c * q[:, 0] + s * q[:, 1]
    qy = -s * q[:, 0] + c * q[:, 1]
    want_off = (np.abs(qx) < 0.125) & (np.abs(qy) < 0.085)
    np.testing.assert_array_equal(got_off, want_off)
    assert not np.array_equal(got_off, got)


def test_arguments_are_validated() -> None:
    with pytest.raises(ValueError, match="r_m"):
        MotorParams(r_m=0.0)
    with pytest.raises(ValueError, match="duty"):
        WheelBank(2).step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="dt"):
        WheelBank(1).step([[0, 0]], None, -1.0)
    with pytest.raises(ValueError, match="rotations"):
        WheelBank(2, rotations=[0, 1, 2])
