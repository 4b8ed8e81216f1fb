"""The supervisor's closed-loop controller (eq. 67-70) and its pose sensing, sans-io.

The net force and torque a command produces are checked against the viscous traction sum
``f = mu sum N_i V_i``, ``tau = mu sum N_i (r_i x V_i)`` with the normal forces of eq. 13
(plant.normal_forces), i.e. independently of how the fields were derived: the uniform field
applies exactly the desired force and no torque (eq. 53-54), the computed field exactly the
desired torque (eq. 60), the kinematic field no force (eq. 63-64) and the torque of eq. 66.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import ArrayLayout, normal_forces
from supervisor.camera import Camera, IdealSensor
from supervisor.controller import (
    ROT_COMPUTED,
    ROT_KINEMATIC,
    Controller,
    ObjectController,
    command_field,
    nearest_assignment,
    wrap_angle,
)

MU, MASS, G = 5.0, 1.0, 9.81
W = MASS * G


def loop(field="kinematic", **kw):
    args = dict(mass=MASS, weight=W, mu=MU, kf=40.0, ktheta=2.0, field=field, alpha=1.5)
    args.update(kw)
    return ObjectController(0, **args)


def wrench_of(V, cells, cm, weight=W, mu=MU):
    """Viscous traction on a body at rest: f = mu sum N V, tau = mu sum N (r x V)."""
    N = normal_forces(cells, cm, weight)
    r = cells - cm
    f = mu * (N[:, None] * V).sum(axis=0)
    tau = mu * float(np.sum(N * (r[:, 0] * V[:, 1] - r[:, 1] * V[:, 0])))
    return f, tau, N


def supports_of_box():
    """A 3 x 4 block of cells, irregular CM, so no symmetry makes things vanish by luck."""
    lay = ArrayLayout.grid(3, 4, 0.12)
    cm = np.array([0.17, 0.13])
    return np.asarray(lay.positions, dtype=float), cm


@pytest.mark.parametrize(
    ("a", "expected"),
    [
        (0.0, 0.0),
        (math.pi, math.pi),
        (-math.pi, math.pi),
        (3 * math.pi / 2, -math.pi / 2),
        (-7.0, -7.0 + 2 * math.pi),
        (2 * math.pi, 0.0),
    ],
)
def test_wrap_angle(a, expected):
    assert wrap_angle(a) == pytest.approx(expected, abs=1e-12)
    assert -math.pi < wrap_angle(a) <= math.pi


def test_position_loop_command_is_proportional_and_uniform_field_applies_it():
    cells, cm = supports_of_box()
    oc = loop(field="none", waypoints=[(0.40, -0.05, 0.0)])
    cmd = oc.command((cm[0], cm[1], 0.3))
    assert cmd.force == pytest.approx((40.0 * (0.40 - cm[0]), 40.0 * (-0.05 - cm[1])))
    assert cmd.velocity == pytest.approx(tuple(np.array(cmd.force) / (MU * W)))
    V = command_field(cells - cm, cmd)
    assert np.allclose(V, np.array(cmd.velocity))  # uniform, eq. 53
    f, tau, _ = wrench_of(V, cells, cm)
    assert f == pytest.approx(np.array(cmd.force), rel=1e-9)  # exactly the desired force
    assert tau == pytest.approx(0.0, abs=1e-12)  # and no torque, eq. 54


def test_computed_field_applies_exactly_the_torque():
    cells, cm = supports_of_box()
    oc = loop(field="computed", waypoints=[(cm[0], cm[1], 0.5)])
    cmd = oc.command((cm[0], cm[1], 0.2))
    assert cmd.rot_mode == ROT_COMPUTED
    assert cmd.torque == pytest.approx(2.0 * 0.3)
    assert cmd.rot_command == pytest.approx(cmd.torque / (MU * W))
    V = command_field(cells - cm, cmd)
    f, tau, _ = wrench_of(V, cells, cm)
    assert tau == pytest.approx(cmd.torque, rel=1e-9)  # eq. 60: independent of the supports
    # and a disturbance force (eq. 61) that is not zero for this unsymmetric support set
    assert np.hypot(*f) > 1e-4


def test_kinematic_field_applies_no_force_and_the_torque_of_eq66():
    cells, cm = supports_of_box()
    oc = loop(field="kinematic", waypoints=[(cm[0], cm[1], -0.4)])
    cmd = oc.command((cm[0], cm[1], 0.1))
    assert cmd.rot_mode == ROT_KINEMATIC
    tau_d = 2.0 * (-0.5)
    assert cmd.torque == pytest.approx(tau_d)
    assert cmd.rot_command == pytest.approx(tau_d * 1.5)
    V = command_field(cells - cm, cmd)
    f, tau, N = wrench_of(V, cells, cm)
    assert np.abs(f).max() < 1e-9  # eq. 63-64
    r2 = ((cells - cm) ** 2).sum(axis=1)
    assert tau == pytest.approx(tau_d * MU * 1.5 * float(np.sum(N * r2)), rel=1e-9)  # eq. 66


def test_orientation_error_takes_the_short_way_round():
    oc = loop(field="computed", waypoints=[(0, 0, 3.0)])
    cmd = oc.command((0.0, 0.0, -3.0))
    e = wrap_angle(3.0 - (-3.0))  # 6 rad == -0.283 rad
    assert cmd.torque == pytest.approx(2.0 * e)
    assert cmd.torque < 0


@pytest.mark.parametrize("field", ["computed", "kinematic"])
def test_v_max_clips_every_cell_speed(field):
    cells, cm = supports_of_box()
    goal = [(0.6, 0.6, 1.0)]
    V = command_field(
        cells - cm, loop(field=field, v_max=0.05, waypoints=goal).command((cm[0], cm[1], 0.0))
    )
    free = command_field(cells - cm, loop(field=field, waypoints=goal).command((cm[0], cm[1], 0.0)))
    speed = np.hypot(free[:, 0], free[:, 1])
    assert speed.max() > 0.05  # the limit does bite
    assert np.hypot(V[:, 0], V[:, 1]).max() <= 0.05 + 1e-12
    if field == "kinematic":  # linear field: clipping keeps every direction
        cross = V[:, 0] * free[:, 1] - V[:, 1] * free[:, 0]
        assert np.allclose(cross, 0.0, atol=1e-12)
        assert np.all((V * free).sum(axis=1) > 0)


def test_waypoints_advance_within_tolerance_and_stop_at_the_last():
    wps = [(0.1, 0.0, 0.0), (0.2, 0.0, 0.5), (0.3, 0.1, 0.0)]
    oc = loop(waypoints=wps, tolerance=(0.01, 0.05))
    assert oc.target == wps[0]
    oc.observe(0.0, (0.0, 0.0, 0.0))
    assert oc.index == 0
    oc.observe(1.0, (0.095, 0.004, 0.03))  # within 1 cm and 0.05 rad of the first
    assert oc.index == 1 and oc.reached_at == [1.0]
    oc.observe(2.0, (0.2, 0.0, 0.0))  # position ok, angle 0.5 rad off: stays
    assert oc.index == 1
    oc.observe(3.0, (0.2, 0.0, 0.49))
    assert oc.index == 2 and oc.on_last_waypoint
    oc.observe(4.0, (0.3, 0.1, 0.0))
    assert oc.index == 2  # the last waypoint is the target; never passed
    assert oc.command((0.3, 0.1, 0.0)).force == pytest.approx((0.0, 0.0))


def test_controller_steps_every_object_and_assigns_cells():
    a = ObjectController(0, mass=1, weight=W, mu=MU, kf=10, ktheta=1, waypoints=[(0, 0, 0)])
    b = ObjectController(1, mass=2, weight=2 * W, mu=MU, kf=10, ktheta=1, waypoints=[(1, 1, 0)])
    ctl = Controller([a, b])
    cmds = ctl.step(0.0, [(0.1, 0.0, 0.0), (1.0, 0.8, 0.0)])
    assert [c.object_id for c in cmds] == [0, 1]
    cells = np.array([[0.0, 0.0], [0.12, 0.0], [1.0, 1.0], [0.5, 0.5]])
    assign = nearest_assignment(cells, np.array([[0.1, 0.0], [1.0, 0.8]]), [np.array([1]), []])
    assert assign.tolist() == [0, 0, 1, 1]  # (0.5, 0.5) is nearer (1.0, 0.8)
    V = Controller.wheel_velocities(cells, cmds, np.array([0, -1, 1, 1]))
    assert np.allclose(V[0], cmds[0].velocity)
    assert np.allclose(V[1], 0.0)
    assert np.allclose(V[2], cmds[1].velocity)
    with pytest.raises(ValueError, match="poses"):
        ctl.step(0.0, [(0, 0, 0)])


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"mass": -1}, "mass"),
        ({"mu": 0}, "mu"),
        ({"kf": -1}, "kf"),
        ({"field": "x"}, "field"),
        ({"waypoints": []}, "waypoints"),
        ({"tolerance": (0, 1)}, "tolerance"),
        ({"v_max": 0}, "v_max"),
    ],
)
def test_controller_arguments_are_validated(kw, name):
    with pytest.raises(ValueError, match=name):
        loop(**kw)


# --------------------------------------------------------------------------- sensing


def test_camera_rate_latency_and_noise_statistics():
    cam = Camera(rate=30.0, latency=0.02, noise=(0.001, 0.002, 0.005), seed=4, names=["box"])
    dt = 0.001
    truth = np.array([[0.3, 0.2, 0.1, 0, 0, 0]])
    frames = []
    for i in range(0, 30001):
        t = i * dt
        cam.observe(t, truth)
        f = cam.latest(t)
        if i == 19:
            assert f is None  # first frame exposed at 0, delivered at 0.020
        if f is not None and (not frames or f.t != frames[-1].t):
            frames.append(f)
            assert t == pytest.approx(f.t + 0.02, abs=dt + 1e-12)  # delivered after latency
    exposures = np.array([f.t for f in frames])
    assert np.allclose(np.diff(exposures), 1 / 30.0, atol=dt + 1e-12)  # 30 Hz
    err = np.array([f.poses[0] - truth[0, :3] for f in frames])
    assert len(err) > 800
    assert np.abs(err.mean(axis=0)).max() < 3e-4
    assert err.std(axis=0) == pytest.approx([0.001, 0.002, 0.005], rel=0.1)


def test_camera_noise_is_seeded_per_object():
    def frames(seed, names):
        cam = Camera(rate=10.0, noise=(0.01, 0.01, 0.01), seed=seed, names=names)
        out = []
        for i in range(10):
            cam.observe(i * 0.1, np.zeros((len(names), 6)))
            out.append(cam.latest(i * 0.1).poses.copy())
        return np.array(out)

    a, b = frames(1, ["box"]), frames(1, ["box"])
    assert np.array_equal(a, b)
    assert not np.array_equal(a, frames(2, ["box"]))
    # adding another object does not shift the first one's noise stream
    assert np.array_equal(frames(1, ["box", "other"])[:, 0], a[:, 0])


def test_ideal_sensor_is_the_truth_at_once():
    s = IdealSensor()
    assert s.latest(0.0) is None
    st = np.array([[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]])
    s.observe(0.5, st)
    assert s.latest(0.5).poses.tolist() == [[1.0, 2.0, 3.0]]


@pytest.mark.parametrize(
    ("kw", "name"),
    [({"rate": 0}, "rate"), ({"latency": -1}, "latency"), ({"noise": (1, 2)}, "noise")],
)
def test_camera_arguments_are_validated(kw, name):
    args = {"rate": 30.0, **kw}
    with pytest.raises(ValueError, match=name):
        Camera(**args)
