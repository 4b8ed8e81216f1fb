"""The presence-sensor pose estimator (supervisor.sensing.estimator) against the true pose.

Static poses: the error is bounded by the size of the set of poses consistent with the
covered / uncovered cells, which these tests compute independently (a brute-force grid of
poses, each tested with its own point-in-rectangle rule, cross-checked against
plant.presence). Moving poses: a box driven by a known rigid-body field, integrated here
with small Euler steps, seen only through its presence edges (delivered late) and levels.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import ArrayLayout, RigidObject, Shape
from plant.motor import presence
from supervisor.sensing.estimator import EstimatorSettings, PoseEstimator, field_flow

SPACING = 0.12
W, H = 0.372, 0.252
LAYOUT = ArrayLayout.grid(6, 8, SPACING)
CELLS = np.asarray(LAYOUT.positions, dtype=float)
BOX = RigidObject("box", Shape.rectangle(W, H), 1.0)
OUTLINE = np.asarray(BOX.shape.vertices) - np.asarray(BOX.cm)


def covered_by(poses: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(k, p): is each point inside the W x H rectangle at each pose (own rule)."""
    poses = np.atleast_2d(poses)
    dx = pts[None, :, 0] - poses[:, 0, None]
    dy = pts[None, :, 1] - poses[:, 1, None]
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    u = c * dx + s * dy
    v = -s * dx + c * dy
    return (np.abs(u) <= W / 2) & (np.abs(v) <= H / 2)


def angle_diff(a, b):
    """a - b modulo the rectangle's half-turn symmetry, in (-pi/2, pi/2]."""
    return (np.asarray(a) - b + math.pi / 2) % math.pi - math.pi / 2


def consistent_set_size(true, reading):
    """The largest position and angle distance from ``true`` to a pose that gives the
    same ``reading``: a grid of poses (3 mm, 0.01 rad) over +-1.5 spacing, +-0.7 rad."""
    xs = true[0] + np.arange(-0.18, 0.1801, 0.003)
    ys = true[1] + np.arange(-0.18, 0.1801, 0.003)
    ths = true[2] + np.arange(-0.7, 0.7001, 0.01)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    dpos, dang = 0.0, 0.0
    for th in ths:
        poses = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, th)])
        ok = (covered_by(poses, CELLS) == reading[None, :]).all(axis=1)
        if ok.any():
            d = np.hypot(poses[ok, 0] - true[0], poses[ok, 1] - true[1]).max()
            dpos = max(dpos, float(d))
            dang = max(dang, abs(float(angle_diff(th, true[2]))))
    return dpos, dang


def test_own_rectangle_rule_is_the_plants_presence():
    g = np.random.default_rng(0)
    for _ in range(20):
        pose = np.array([g.uniform(0.2, 0.7), g.uniform(0.2, 0.4), g.uniform(-3, 3)])
        assert (covered_by(pose, CELLS)[0] == presence(LAYOUT, [BOX], pose[None])).all()


@pytest.mark.parametrize("k", range(6))
def test_static_estimate_within_the_consistent_set(k):
    g = np.random.default_rng(100 + k)
    true = np.array([g.uniform(0.3, 0.54), g.uniform(0.25, 0.36), g.uniform(-1.5, 1.5)])
    reading = covered_by(true, CELLS)[0]
    est = PoseEstimator(OUTLINE, SPACING, np.random.default_rng(k), symmetry=2)
    assert est.initialise(0.0, CELLS[reading], CELLS[~reading])
    for _ in range(5):
        est.levels(np.arange(len(CELLS)), CELLS, reading)
    e = np.array(est.estimate())
    dpos, dang = consistent_set_size(true, reading)
    assert dpos > 0.0 and dang > 0.0  # the set is not a point: the bound means something
    # the estimate is a mean over the set: within its size of the truth (+ the cloud's
    # jitter and the grid step)
    assert math.hypot(*(e[:2] - true[:2])) <= dpos + 0.004
    assert abs(angle_diff(e[2], true[2])) <= dang + 0.02
    # and its reading is the true one up to a cell on the outline
    assert (covered_by(e, CELLS)[0] != reading).sum() <= 1


def simulate(true0, duration, stuck=None, seed=0, latency=0.15, rate=30.0, tick=0.01):
    """A box under a proportional rigid-body field towards a moving goal, seen through its
    presence edges (tick resolution, delivered ``latency`` late) and levels; the commands
    come from the *estimate* (the closed loop). Returns (times, truth, estimates, est)."""
    est = PoseEstimator(OUTLINE, SPACING, np.random.default_rng(seed), symmetry=2)
    true = np.array(true0, dtype=float)
    goal = np.array([0.62, 0.40, -0.2])
    ids = np.arange(len(CELLS))

    def read(pose):
        r = covered_by(pose, CELLS)[0]
        if stuck is not None:
            r[stuck] = True
        return r

    state = read(true)
    history = [(0.0, state.copy())]  # (time, reading) at every tick
    edges = []  # (delivery time, cell, edge time)
    est.initialise(0.0, CELLS[state], CELLS[~state])
    v, w, origin = (0.0, 0.0), 0.0, (0.0, 0.0)
    out_t, out_true, out_est = [], [], []
    t = 0.0
    dt = 0.001
    next_tick, next_ctl = tick, 1.0 / rate
    while t < duration - 1e-9:
        # the true motion: Euler steps of the rigid field v + w J (p - origin)
        rx, ry = true[0] - origin[0], true[1] - origin[1]
        true += dt * np.array([v[0] - w * ry, v[1] + w * rx, w])
        t = round(t + dt, 9)
        if t >= next_tick - 1e-9:
            next_tick += tick
            now = read(true)
            for c in np.flatnonzero(now != state):
                edges.append((t + latency, int(c), t - tick / 2))
            state = now
            history.append((t, now.copy()))
        if t >= next_ctl - 1e-9:
            next_ctl += 1.0 / rate
            est.move(t, v, w, origin)
            for item in [e for e in edges if e[0] <= t]:
                est.edge(item[1], CELLS[item[1]], item[2])
                edges.remove(item)
            lag_t = t - latency
            old = [h for h in history if h[0] <= lag_t]
            if old:
                est.levels(ids, CELLS, old[-1][1], at=old[-1][0])
            e = np.array(est.estimate())
            out_t.append(t)
            out_true.append(true.copy())
            out_est.append(e)
            # the closed loop on the estimate (a kinematic field about the estimated CM)
            v = tuple(np.clip(1.0 * (goal[:2] - e[:2]), -0.08, 0.08))
            w = float(np.clip(1.5 * angle_diff(goal[2], e[2]), -0.6, 0.6))
            origin = (float(e[0]), float(e[1]))
    return np.array(out_t), np.array(out_true), np.array(out_est), est


def errors(truth, ests):
    dp = np.hypot(*(ests[:, :2] - truth[:, :2]).T)
    da = np.abs(angle_diff(ests[:, 2], truth[:, 2]))
    return dp, da


def test_field_flow_is_the_rigid_motion_of_the_field():
    """field_flow against Euler integration of the field at a few points."""
    v, w, o, T = (0.05, -0.02), 0.7, (0.3, 0.2), 0.8
    phi, bx, by = field_flow(v, w, o, T)
    pts = np.array([[0.0, 0.0], [0.3, 0.2], [0.5, -0.1]])
    p = pts.copy()
    n = 20000
    for _ in range(n):
        p = p + (T / n) * np.column_stack(
            [v[0] - w * (p[:, 1] - o[1]), v[1] + w * (p[:, 0] - o[0])]
        )
    c, s = math.cos(phi), math.sin(phi)
    mapped = np.column_stack(
        [c * pts[:, 0] - s * pts[:, 1] + bx, s * pts[:, 0] + c * pts[:, 1] + by]
    )
    assert phi == pytest.approx(w * T)
    assert np.allclose(mapped, p, atol=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_moving_closed_loop_tracks_the_true_pose(seed):
    t, truth, ests, _ = simulate([0.22, 0.22, 0.4], 6.0, seed=seed)
    dp, da = errors(truth, ests)
    # after the first second: the start is a static consistent set (tested above) until
    # the first edges narrow it
    moving = np.r_[False, np.hypot(*np.diff(truth[:, :2], axis=0).T) > 1e-5] & (t >= 1.0)
    assert moving.sum() > 50
    assert math.sqrt((dp[moving] ** 2).mean()) <= 0.25 * SPACING
    assert math.sqrt((da[moving] ** 2).mean()) <= 0.1
    # the true box ends near the goal: the loop closed on the estimate got it there
    goal = np.array([0.62, 0.40, -0.2])
    assert math.hypot(*(truth[-1, :2] - goal[:2])) <= 0.25 * SPACING
    assert abs(angle_diff(truth[-1, 2], goal[2])) <= 0.1


def test_a_stuck_sensor_on_the_path_is_discounted_and_the_box_still_tracked():
    stuck = LAYOUT.cell_at(2, 3)  # at (0.36, 0.24): on the way from the start to the goal
    _, truth, ests, est = simulate([0.22, 0.22, 0.4], 6.0, stuck=stuck, seed=3)
    dp, _ = errors(truth, ests)
    # the stuck reading contradicts every consistent pose once the box has gone past it
    assert not covered_by(truth[-1], CELLS[[stuck]])[0, 0]
    assert stuck in est.discounted
    assert est.discounted == {stuck}
    goal = np.array([0.62, 0.40, -0.2])
    assert math.hypot(*(truth[-1, :2] - goal[:2])) <= 0.25 * SPACING
    assert abs(angle_diff(truth[-1, 2], goal[2])) <= 0.1
    assert math.sqrt((dp**2).mean()) <= 0.3 * SPACING


def test_settings_are_plain_and_tunable():
    s = EstimatorSettings(particles=100)
    est = PoseEstimator(OUTLINE, SPACING, np.random.default_rng(0), 2, s)
    r = covered_by(np.array([0.4, 0.3, 0.1]), CELLS)[0]
    est.initialise(0.0, CELLS[r], CELLS[~r])
    assert est.particles.shape == (100, 3)
    assert not PoseEstimator(OUTLINE, SPACING, np.random.default_rng(0)).initialise(
        0.0, np.zeros((0, 2)), CELLS
    )
