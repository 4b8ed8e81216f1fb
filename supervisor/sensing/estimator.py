"""Pose of one object from binary presence readings: a sans-io particle estimator.

Rules: pure numpy, no trio, no network, no plant: everything it knows arrives through its
methods (the object's outline, the cells' positions as the cells reported them, presence
readings with their times, the commanded motion). All randomness comes from the
Generator it is given. Testable on its own (tests/test_sensing_estimator.py).

Theory of operation
-------------------
A cell's presence bit says whether its centre is under the object's outline. With the
outline known, a set of readings leaves a *consistent set* of poses: those that cover
every covered cell and no uncovered one. The set is represented by ``n`` weighted
particles ``(x, y, theta)`` of the CM pose *now*.

* **Motion** (:meth:`PoseEstimator.move`): the supervisor broadcasts a rigid-body field —
  the uniform field ``v`` plus a rotation at ``omega`` about the broadcast pose (eq. 53,
  65; for the computed field eq. 59 ``omega = tau/(mu W) / k^2`` with ``k`` the outline's
  radius of gyration, eq. 60). Under viscous traction the object follows it, so its flow
  over ``dt`` is one rigid transform of the plane, the same for every particle
  (:func:`field_flow`). The particles are moved by it, plus a diffusion proportional to
  the distance moved (``motion_noise``: the model's error) and a small floor.
* **Edges** (:meth:`PoseEstimator.edge`): a cell that changed state at time ``t_e`` had its
  centre *on* the outline then. Mapped forward by the flow since ``t_e`` (kept as a short
  history of rigid transforms), that point is on the outline now: each particle is
  weighted by a Gaussian of its signed distance to the point (``edge_sigma``, grown with
  the time since the edge by the motion noise). Edges pin the outline as the object moves
  across the lattice: this is where precision beyond one spacing comes from.
* **Levels** (:meth:`PoseEstimator.levels`): the current covered / uncovered state of the
  cells near the object; each particle is weighted by ``1 - eps`` for each agreeing and
  ``eps`` for each contradicting cell (a soft constraint: one wrong sensor costs a factor,
  it does not empty the set).
* **Recovery and robustness**: when almost no particle agrees with every reading (the
  cloud has drifted, or a sensor lies), the cloud is drawn again from broad candidates
  around the estimate, weighted by every reading and every edge kept in the horizon and by
  a continuity prior (a Gaussian around the current estimate). A cell whose reading is
  more likely wrong than right under that posterior is *blamed*; a cell blamed at
  ``suspect_count`` recoveries in a row over ``suspect_time`` is discounted (its levels
  and edges ignored from then on: a sensor stuck only for a while stays discounted). This is how a stuck sensor is
  tolerated.
* **Resampling**: systematic, when the effective sample size falls below half, with a
  small jitter. The estimate is the weighted mean; ``theta`` is kept continuous (no
  wrapping), so the estimate is continuous in time; the outline's rotational symmetry
  (order ``symmetry``) only matters at initialisation, where ``theta`` is drawn from one
  period around the covered cells' principal axis.

Signed distance: the outline is used through its convex hull, as half-planes ``n_j . p <=
h_j`` in the object frame (CM at the origin); ``max_j (n_j . p - h_j)`` is the exact
signed distance inside and a lower bound outside — enough for weighting.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = ["EstimatorSettings", "PoseEstimator", "field_flow", "half_planes", "signed_distance"]


def half_planes(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (m, 2) and offsets (m,) of the convex hull of ``vertices``
    (object frame, CM at the origin), so that inside is ``normals @ p <= offsets``."""
    from plant.shapes import convex_hull

    v = np.asarray(convex_hull(np.asarray(vertices, dtype=float)), dtype=float)
    e = np.roll(v, -1, axis=0) - v
    n = np.column_stack([e[:, 1], -e[:, 0]])
    n /= np.hypot(n[:, 0], n[:, 1])[:, None]
    if np.mean(n @ np.zeros(2) - (n * v).sum(axis=1)) > 0:  # clockwise hull: flip
        n = -n
    return n, (n * v).sum(axis=1)


def signed_distance(poses: np.ndarray, points: np.ndarray, normals, offsets) -> np.ndarray:
    """(k, p) signed distance of each of ``points`` (p, 2) to the outline at each of
    ``poses`` (k, 3): negative inside (exact), positive outside (a lower bound)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    c = np.cos(poses[:, 2])[:, None]
    s = np.sin(poses[:, 2])[:, None]
    dx = pts[None, :, 0] - poses[:, 0, None]
    dy = pts[None, :, 1] - poses[:, 1, None]
    bx = c * dx + s * dy  # R(-theta) (p - c)
    by = -s * dx + c * dy
    d = bx[..., None] * normals[:, 0] + by[..., None] * normals[:, 1] - offsets
    return d.max(axis=2)


def field_flow(v, omega: float, origin, dt: float) -> tuple[float, float, float]:
    """The rigid transform ``(phi, bx, by)``, ``p -> R(phi) p + b``, by which the velocity
    field ``v + omega J (p - origin)`` (J the quarter turn) carries the plane in ``dt``."""
    vx, vy = float(v[0]), float(v[1])
    phi = float(omega) * dt
    c, s = math.cos(phi), math.sin(phi)
    if abs(phi) < 1e-9:
        ix, iy = vx * dt, vy * dt
    else:  # integral of R(omega s) v over [0, dt]
        a = math.sin(phi) / omega
        b = (1.0 - math.cos(phi)) / omega
        ix, iy = a * vx - b * vy, b * vx + a * vy
    ox, oy = float(origin[0]), float(origin[1])
    # p' = o + R(phi)(p - o) + I v
    return phi, ox - (c * ox - s * oy) + ix, oy - (s * ox + c * oy) + iy


def _compose(f, g):
    """``f`` after ``g`` (both ``(phi, bx, by)``)."""
    pf, fx, fy = f
    pg, gx, gy = g
    c, s = math.cos(pf), math.sin(pf)
    return pf + pg, c * gx - s * gy + fx, s * gx + c * gy + fy


def _inverse(f):
    p, bx, by = f
    c, s = math.cos(p), math.sin(p)
    return -p, -(c * bx + s * by), -(-s * bx + c * by)


def _apply(f, pts: np.ndarray) -> np.ndarray:
    p, bx, by = f
    c, s = math.cos(p), math.sin(p)
    return np.column_stack([c * pts[:, 0] - s * pts[:, 1] + bx, s * pts[:, 0] + c * pts[:, 1] + by])


@dataclass(frozen=True)
class EstimatorSettings:
    """Tuning of :class:`PoseEstimator` (lengths in units of the lattice spacing)."""

    particles: int = 600
    init_particles: int = 20000
    eps: float = 0.02  # probability that one level reading is wrong
    edge_sigma: float = 0.04  # spacing: how exactly an edge pins the outline
    motion_noise: float = 0.03  # per unit distance moved (fraction), and per rad turned
    floor_noise: float = 0.002  # spacing per update
    jitter: float = 0.03  # spacing, at resampling
    horizon: float = 3.0  # s: edges older than this are forgotten
    recover_level: float = 0.05  # weight of the fully consistent particles below which
    recover_particles: int = 3000  # the cloud is drawn again from this many candidates
    recover_angle: float = 0.35  # rad, half-width of their angle range
    recover_prior: float = 0.5  # spacing: standard deviation of the continuity prior
    suspect_time: float = 1.0  # s a cell must be blamed before it is discounted
    suspect_count: int = 5  # and at this many recoveries in a row
    level_radius: float = 1.5  # spacing beyond the outline's radius: cells that count


class PoseEstimator:
    """The pose of one object from presence readings (the module docstring).

    ``vertices``: the outline in the object frame with the CM at the origin; ``spacing``:
    the lattice spacing [m]; ``symmetry``: order of the outline's rotational symmetry (2 for
    a rectangle); ``rng``: a numpy Generator.
    """

    def __init__(self, vertices, spacing: float, rng, symmetry: int = 1, settings=None):
        self.settings = settings or EstimatorSettings()
        self.spacing = float(spacing)
        self.normals, self.offsets = half_planes(vertices)
        v = np.asarray(vertices, dtype=float)
        self.radius = float(np.hypot(v[:, 0], v[:, 1]).max())
        self.symmetry = max(1, int(symmetry))
        self.rng = rng
        self.particles: np.ndarray | None = None  # (n, 3)
        self.weights: np.ndarray | None = None
        self.t = 0.0
        self._flow = (0.0, 0.0, 0.0)  # flow from time 0 to self.t
        #: segments of held commands (t0, flow from 0 to t0, v, omega, origin), for mapping
        #: edges forward
        self._flows: deque = deque()
        self._suspect: dict[int, list] = {}  # cell -> [blamed since, recoveries in a row]
        #: cells whose readings are ignored (persistently inconsistent: a faulty sensor)
        self.discounted: set[int] = set()
        self._edges: deque = deque()  # (point, t_e) of the edges within the horizon
        #: times the cloud was drawn again (:meth:`_recover`)
        self.recoveries = 0

    # --- state -----------------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        return self.particles is not None

    def estimate(self) -> tuple[float, float, float]:
        """The weighted mean pose of the particles."""
        w = self.weights
        p = self.particles
        return tuple(float(v) for v in (w @ p))

    def spread(self) -> tuple[float, float]:
        """Weighted standard deviation of the particles: position [m], angle [rad]."""
        w = self.weights
        m = w @ self.particles
        d = self.particles - m
        return float(math.sqrt(w @ (d[:, 0] ** 2 + d[:, 1] ** 2))), float(
            math.sqrt(w @ d[:, 2] ** 2)
        )

    # --- initialisation --------------------------------------------------------------------
    def initialise(self, t: float, covered: np.ndarray, uncovered: np.ndarray) -> bool:
        """Draw the particles from the poses consistent with ``covered`` / ``uncovered``
        cell positions ((k, 2) each), seeded by the covered cells' moments (centroid and
        principal axis). False if no cell is covered."""
        covered = np.asarray(covered, dtype=float).reshape(-1, 2)
        if len(covered) == 0:
            return False
        st = self.settings
        g = self.rng
        s = self.spacing
        if len(covered) >= 2:
            cov = np.cov(covered.T)
            axis = 0.5 * math.atan2(2.0 * cov[0, 1], cov[0, 0] - cov[1, 1])
        else:
            axis = 0.0
        period = 2.0 * math.pi / self.symmetry
        n0 = st.init_particles
        lo = covered.min(axis=0) - s
        hi = covered.max(axis=0) + s
        cand = np.column_stack(
            [
                g.uniform(lo[0], hi[0], n0),
                g.uniform(lo[1], hi[1], n0),
                axis + g.uniform(-0.5 * period, 0.5 * period, n0),
            ]
        )
        logw = self._level_logw(cand, covered, uncovered)
        w = np.exp(logw - logw.max())
        w /= w.sum()
        idx = _systematic(w, st.particles, g)
        self.particles = cand[idx] + self._noise(st.particles, st.jitter, st.jitter)
        self.weights = np.full(st.particles, 1.0 / st.particles)
        self.t = float(t)
        return True

    # --- motion ----------------------------------------------------------------------------
    def move(self, t: float, v, omega: float, origin) -> None:
        """Carry the particles to time ``t`` with the commanded field (``v`` [m/s], ``omega``
        [rad/s] about ``origin``) held since the last call."""
        dt = float(t) - self.t
        if dt <= 0:
            return
        f = field_flow(v, omega, origin, dt)
        seg = (self.t, self._flow, (float(v[0]), float(v[1])), float(omega), tuple(origin))
        self._flows.append(seg)
        self._flow = _compose(f, self._flow)
        self.t = float(t)
        while len(self._flows) > 1 and self._flows[1][0] < self.t - self.settings.horizon:
            self._flows.popleft()
        while self._edges and self._edges[0][1] < self.t - self.settings.horizon:
            self._edges.popleft()
        if self.particles is None:
            return
        p = self.particles
        xy = _apply(f, p[:, :2])
        p[:, 0] = xy[:, 0]
        p[:, 1] = xy[:, 1]
        p[:, 2] += f[0]
        st = self.settings
        dist = math.hypot(float(v[0]), float(v[1])) * dt
        pos = st.motion_noise * dist / self.spacing + st.floor_noise
        ang = st.motion_noise * abs(f[0]) + st.floor_noise * self.spacing / self.radius
        p += self._noise(len(p), pos, ang * self.radius / self.spacing)

    def _noise(self, n: int, pos: float, ang: float) -> np.ndarray:
        """Gaussian jitter: ``pos`` spacings in x, y; ``ang`` spacings at the outline's
        radius in theta."""
        sd = np.array([pos * self.spacing, pos * self.spacing, ang * self.spacing / self.radius])
        return self.rng.normal(0.0, 1.0, (n, 3)) * sd

    def flow_since(self, t_e: float):
        """The rigid transform that carries the plane from ``t_e`` to now (``t_e`` within
        the horizon; earlier: from the oldest kept time)."""
        at = None
        for seg in self._flows:  # the segment of held commands that contains t_e
            if seg[0] > t_e + 1e-12:
                break
            at = seg
        if at is None:
            return (
                self._flow if not self._flows else _compose(self._flow, _inverse(self._flows[0][1]))
            )
        t0, f0, v, omega, origin = at
        f_te = _compose(field_flow(v, omega, origin, max(0.0, t_e - t0)), f0)
        return _compose(self._flow, _inverse(f_te))

    # --- measurements ----------------------------------------------------------------------
    def edge(self, cell: int, point, t_e: float) -> None:
        """Cell ``cell`` at ``point`` changed state at time ``t_e`` (its centre was on the
        outline then)."""
        if self.particles is None or cell in self.discounted:
            return
        if t_e < self.t - self.settings.horizon:
            return
        point = (float(point[0]), float(point[1]))
        self._edges.append((point, float(t_e)))
        self._reweight(self._edge_logw(self.particles, point, t_e))

    def _edge_logw(self, poses, point, t_e: float) -> np.ndarray:
        """Log-likelihood of an edge at ``point`` at ``t_e`` for each of ``poses`` (now)."""
        st = self.settings
        f = self.flow_since(t_e)
        q = _apply(f, np.asarray(point, dtype=float).reshape(1, 2))
        age = max(0.0, self.t - t_e)
        moved = math.hypot(f[1], f[2]) + abs(f[0]) * self.radius
        sig = st.edge_sigma * self.spacing
        sig = math.hypot(sig, st.motion_noise * moved + st.floor_noise * self.spacing * age)
        d = signed_distance(poses, q, self.normals, self.offsets)[:, 0]
        return -0.5 * (d / sig) ** 2

    def levels(self, cells, points, covered, at: float | None = None) -> None:
        """The current readings: ``covered[i]`` of cell ``cells[i]`` at ``points[i]``, as
        they were at time ``at`` (default now: a reading is known only as of the latency
        of a change that would contradict it; the points are mapped forward by the flow
        since ``at``). Only cells near the particles count, discounted cells are skipped.
        When the cloud has (almost) no particle that agrees with every reading, it is
        drawn again (:meth:`_recover`)."""
        if self.particles is None:
            return
        st = self.settings
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if at is not None and at < self.t:
            pts = _apply(self.flow_since(at), pts)
        cov = np.asarray(covered, dtype=bool)
        cells = np.asarray(cells)
        m = self.estimate()
        near = np.hypot(pts[:, 0] - m[0], pts[:, 1] - m[1]) <= (
            self.radius + st.level_radius * self.spacing
        )
        near &= ~np.isin(cells, list(self.discounted))
        if not near.any():
            return
        pts, cov, cells = pts[near], cov[near], cells[near]
        inside = signed_distance(self.particles, pts, self.normals, self.offsets) <= 0.0
        agree = inside == cov[None, :]
        if float(self.weights @ agree.all(axis=1)) < st.recover_level:
            self._recover(cells, pts, cov)
            inside = signed_distance(self.particles, pts, self.normals, self.offsets) <= 0.0
            agree = inside == cov[None, :]
            keep = ~np.isin(cells, list(self.discounted))
            agree = agree[:, keep]
        le, lo = math.log(st.eps), math.log(1.0 - st.eps)
        self._reweight(np.where(agree, lo, le).sum(axis=1))

    def _recover(self, cells, pts, cov) -> None:
        """Draw the cloud again from a broad set of candidates around the estimate (and the
        cloud itself), weighted by every reading, every edge kept in the horizon and a
        continuity prior. A cell whose reading is more likely wrong than right under that
        posterior is blamed (:meth:`_track_suspect`)."""
        st = self.settings
        g = self.rng
        s = self.spacing
        m = np.asarray(self.estimate())
        n = st.recover_particles
        span = np.array([s, s, st.recover_angle])
        cand = np.vstack([self.particles, m + g.uniform(-1.0, 1.0, (n, 3)) * span])
        inside = signed_distance(cand, pts, self.normals, self.offsets) <= 0.0
        wrong = inside != cov[None, :]
        logw = np.zeros(len(cand))
        for point, t_e in self._edges:
            logw += self._edge_logw(cand, point, t_e)
        # continuity: a candidate far from the current estimate is less likely
        d = (cand - m) / np.array([st.recover_prior * s, st.recover_prior * s, st.recover_angle])
        logw -= 0.5 * (d**2).sum(axis=1)
        le, lo = math.log(st.eps), math.log(1.0 - st.eps)
        logw += np.where(wrong, le, lo).sum(axis=1)
        # blame: the posterior probability that a cell's reading is wrong
        w = np.exp(logw - logw.max())
        w /= w.sum()
        blamed = (w @ wrong) > 0.5
        for cell, b in zip(cells.tolist(), blamed.tolist(), strict=True):
            self._track_suspect(cell, b)
        out = np.isin(cells, list(self.discounted))
        if out.any():  # cells discounted now: their readings no longer count
            logw -= np.where(wrong[:, out], le, lo).sum(axis=1)
        w = np.exp(logw - logw.max())
        w /= w.sum()
        k = len(self.particles)
        idx = _systematic(w, k, g)
        self.particles = cand[idx] + self._noise(k, st.jitter, st.jitter)
        self.weights = np.full(k, 1.0 / k)
        self.recoveries += 1

    def _track_suspect(self, cell: int, blamed: bool) -> None:
        """``cell`` was (or was not) blamed at a recovery: discounted once it has been
        blamed at ``suspect_count`` recoveries in a row spanning ``suspect_time``."""
        st = self.settings
        if not blamed:
            self._suspect.pop(cell, None)
            return
        rec = self._suspect.setdefault(cell, [self.t, 0])
        rec[1] += 1
        if rec[1] >= st.suspect_count and self.t - rec[0] >= st.suspect_time:
            self.discounted.add(cell)

    def _level_logw(self, poses, covered, uncovered) -> np.ndarray:
        st = self.settings
        le, lo = math.log(st.eps), math.log(1.0 - st.eps)
        out = np.zeros(len(poses))
        if len(covered):
            inside = signed_distance(poses, covered, self.normals, self.offsets) <= 0.0
            out += np.where(inside, lo, le).sum(axis=1)
        unc = np.asarray(uncovered, dtype=float).reshape(-1, 2)
        if len(unc):
            inside = signed_distance(poses, unc, self.normals, self.offsets) <= 0.0
            out += np.where(inside, le, lo).sum(axis=1)
        return out

    def _reweight(self, logw: np.ndarray) -> None:
        w = np.log(np.maximum(self.weights, 1e-300)) + logw
        w = np.exp(w - w.max())
        w /= w.sum()
        self.weights = w
        n = len(w)
        if 1.0 / float(w @ w) < 0.5 * n:
            st = self.settings
            idx = _systematic(w, n, self.rng)
            self.particles = self.particles[idx] + self._noise(n, st.jitter, st.jitter)
            self.weights = np.full(n, 1.0 / n)


def _systematic(w: np.ndarray, n: int, g) -> np.ndarray:
    """Systematic resampling: ``n`` indices drawn with probabilities ``w``."""
    u = (g.uniform(0.0, 1.0) + np.arange(n)) / n
    c = np.cumsum(w)
    c[-1] = 1.0
    return np.searchsorted(c, u)
