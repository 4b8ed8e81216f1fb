"""Positive rotation property (§3.3-3.4, eq. 44-45) and the stability map (Fig. 13).

Checked against closed-form transition angles, against the plant (``plant.supports``
and ``plant.normal_forces`` on a real lattice), against the paper's symmetric form
eq. 45 and its definition of the global property, and against §3.6's two objects.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import plant
from supervisor import cli
from supervisor.analysis import stability_map as smap
from supervisor.analysis.orientability import orientability

DEG = math.pi / 180


# --------------------------------------------------------------------------- §3.6 objects


def test_paper_orientable_object_3_1_by_2_1():
    """§3.6/Fig. 18: 3.1 x 2.1 is orientable: first transition B at the closed-form angle."""
    r = orientability(3.1, 2.1)
    assert r.locally_stable and r.paper_globally_stable
    # ... but not globally stable in the strict sense: the perpendicular band (the aligned
    # band turned by 90 deg, zero torque by symmetry) holds a box released in it
    (band,) = r.holding_bands
    assert band.contains(math.pi / 2) and band.kind == "unstable" and not r.globally_stable
    assert 0.9 < r.aligned_fraction < 1.0
    assert r.first_transition_type == "B"
    # cell (1, -1) leaves through the bottom edge: sqrt(2) sin(theta + 45 deg) = H/2
    expected = math.asin(1.05 / math.sqrt(2)) - math.pi / 4
    assert r.first_transition_angle == pytest.approx(expected, abs=1e-12)
    assert r.secondary_equilibria == []
    (main,) = r.stable_orientations
    assert main.lo == pytest.approx(-expected) and main.hi == pytest.approx(expected)


def test_paper_unorientable_object_2_6_by_2_1():
    """§3.6/Fig. 19: 2.6 x 2.1 is not orientable: it has a secondary equilibrium range."""
    r = orientability(2.6, 2.1)
    assert not r.globally_stable and not r.paper_globally_stable
    assert r.locally_stable  # the first change (B) is stabilising, as for 3.1 x 2.1
    # the secondary range opens when cell (1, 1) leaves through the right edge (D) and
    # closes when it comes back through the top edge (A): sqrt(2) cos(theta - 45) = W/2
    d = math.pi / 4 - math.acos(1.3 / math.sqrt(2))
    sec = [e for e in r.secondary_equilibria if e.lo > 0]
    assert len(sec) == 1
    assert sec[0].lo == pytest.approx(d, abs=1e-12)
    assert sec[0].hi == pytest.approx(math.pi / 2 - d, abs=1e-12)
    types = [t.type for t in r.transitions if t.changes_torque]
    assert types == ["B", "D", "A", "C"]


def test_map_reproduces_paper_data_points(tmp_path):
    m = smap.stability_map(widths=[2.6, 3.1], heights=[2.1], offset=(0, 0))
    assert m.lookup(3.1, 2.1)["globally_stable"] is True
    assert m.lookup(2.6, 2.1)["globally_stable"] is False
    assert m.category.tolist() == [[1, 2]]


# --------------------------------------------------------------------------- vs the plant


def plant_c(w, h, off, theta, s=0.1):
    """sum N_i x_i y_i / W from plant.supports + plant.normal_forces on a real lattice."""
    layout = plant.ArrayLayout.grid(30, 30, s)
    centre = (np.array([15.0, 15.0]) + np.asarray(off)) * s
    obj = plant.RigidObject("r", plant.Shape.rectangle(w * s, h * s), 2.0)
    idx = plant.supports(layout, obj, (centre[0], centre[1], theta))
    cells = layout.positions[idx]
    try:
        N = plant.normal_forces(cells, centre, obj.weight)
    except plant.TipOffError:
        return math.nan, idx, layout, centre
    rel = (cells - centre) / s
    return float(np.sum(N * rel[:, 0] * rel[:, 1]) / obj.weight), idx, layout, centre


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def _lexsorted(a):
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    return a[np.lexsort((a[:, 1], a[:, 0]))]


@given(
    st.floats(1.5, 5.5),
    st.floats(1.5, 5.5),
    st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    st.data(),
)
def test_support_intervals_and_torque_match_the_plant(w, h, off, data):
    """Every interval's supports and eq. 44 torque agree with the plant at its midpoint."""
    r = orientability(w, h, off)
    k = data.draw(st.integers(0, len(r.c) - 1))
    lo, hi = r.boundaries[k], r.boundaries[k + 1]
    # The plant grows the outline by SUPPORT_TOL (1e-9 m = 1e-8 spacings here); the analysis
    # uses the exact outline. They may only disagree on slivers of orientation that narrow.
    assume(hi - lo > 1e-6)
    theta = 0.5 * (lo + hi)
    # ...and a midpoint can itself be a degenerate orientation, with lattice points exactly
    # on the outline (w = h = 2 at theta = 0: the edges run through two columns of cells),
    # where the grown and the exact outline disagree: keep 1e-7 spacings clear of it.
    g = np.arange(-8, 9)
    P = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2) - np.asarray(off)
    ct, st_ = math.cos(theta), math.sin(theta)
    qx = ct * P[:, 0] + st_ * P[:, 1]
    qy = -st_ * P[:, 0] + ct * P[:, 1]
    assume(np.abs(np.maximum(np.abs(qx) - w / 2, np.abs(qy) - h / 2)).min() > 1e-7)
    c_plant, idx, layout, centre = plant_c(w, h, off, theta)
    got = r.supports_at(theta)
    want = (layout.positions[idx] - centre) / 0.1
    assert len(got) == len(want)
    # the same cells: lattice points differ by >= 1 spacing, so a lexicographic sort pairs
    # them up; compare to rounding (rounding both sides can split a straddling value)
    np.testing.assert_allclose(_lexsorted(got), _lexsorted(want), atol=1e-9)
    rel = got
    if len(rel) >= 3 and np.linalg.matrix_rank(np.c_[np.ones(len(rel)), rel]) == 3:
        B = np.vstack([np.ones(len(rel)), rel.T])
        n13 = B.T @ np.linalg.solve(B @ B.T, [1.0, 0.0, 0.0])
        # CM exactly on the hull boundary (N_i = 0): plant's tip-off call is rounding
        assume(np.min(np.abs(n13)) > 1e-9)
    if math.isnan(c_plant):
        assert math.isnan(r.c[k])
    else:
        assert r.c[k] == pytest.approx(c_plant, abs=1e-8)


@pytest.mark.parametrize(("w", "h", "off"), [(3.1, 2.1, (0, 0)), (4.3, 2.7, (0.2, -0.3))])
def test_no_transition_missed_and_angles_exact(w, h, off):
    """Brute force: a fine scan with plant.supports finds no change the analysis missed,
    and each reported transition is a real change within 1e-7 rad (the plant's
    boundary tolerance is 1e-9 m, ~1e-8 rad here)."""
    r = orientability(w, h, off)
    s = 0.1
    layout = plant.ArrayLayout.grid(30, 30, s)
    centre = (np.array([15.0, 15.0]) + np.asarray(off)) * s
    obj = plant.RigidObject("r", plant.Shape.rectangle(w * s, h * s), 1.0)

    def sup(theta):
        return tuple(plant.supports(layout, obj, (centre[0], centre[1], theta)))

    thetas = np.linspace(0.0, math.pi / 2, 1500)
    sets = [sup(t) for t in thetas]
    angles = np.array([t.angle for t in r.all_transitions] + [t.angle for t in r.transitions])
    for a, b, sa, sb in zip(thetas[:-1], thetas[1:], sets[:-1], sets[1:], strict=True):
        if sa != sb:
            assert np.any((angles >= a - 1e-12) & (angles <= b + 1e-12)), (a, b)
    for t in r.transitions:
        if t.angle < math.pi / 2 - 1e-6:
            assert sup(t.angle - 1e-7) != sup(t.angle + 1e-7)


# --------------------------------------------------------------------------- paper identities


@pytest.mark.parametrize(("w", "h"), [(3.1, 2.1), (4.7, 3.3), (5.9, 2.4), (3.3, 3.1)])
def test_symmetric_case_is_eq45_and_global_definition(w, h):
    """Zero offset: c = sum x_i y_i / n on every interval (eq. 45) and the global
    property is the paper's 'sum x y > 0 from just after the first change after 0
    until just before the last change before 90 degrees' (§3.3.2)."""
    r = orientability(w, h)
    np.testing.assert_allclose(r.c, r.sum_xy / r.n_supports, atol=1e-12)
    inner = [
        k
        for k in range(len(r.c))
        if r.boundaries[k] >= r.transitions[0].angle - 1e-12
        and r.boundaries[k + 1] <= r.transitions[-1].angle + 1e-12
    ]
    paper_global = all(r.sum_xy[k] > 1e-9 for k in inner)
    paper_local = r.sum_xy[r.interval_index(r.transitions[0].angle + 1e-9)] > 1e-9
    assert r.paper_globally_stable == paper_global
    assert r.locally_stable == paper_local
    # antisymmetry of the torque under theta -> -theta (mirror-symmetric lattice)
    for theta in np.linspace(0.01, 1.5, 37):
        assert r.c_at(theta) == pytest.approx(-r.c_at(-theta), abs=1e-12)


@pytest.mark.parametrize(("w", "h"), [(3.1, 2.1), (2.6, 2.1), (5.3, 4.1), (4.45, 2.35)])
def test_transition_types_match_their_effect_on_sum_xy(w, h):
    """A and B raise sum x_i y_i (stabilising), C and D lower it (Fig. 12)."""
    r = orientability(w, h)
    for t in r.transitions:
        if t.type in ("A", "B", "C", "D"):
            k = r.interval_index(t.angle + 1e-9)
            d = r.sum_xy[k] - r.sum_xy[(k - 1) % len(r.c)]
            assert (d > 0) == (t.type in ("A", "B")), t


def test_offset_breaks_symmetry_and_zero_torque():
    """With an offset the aligned object can feel a torque: on the rectangular block
    of supports at theta = 0, eq. 44 gives c(0) = -x_bar y_bar (no lift-off here)."""
    r = orientability(3.1, 2.1, (0.1, 0.2))
    cells = r.supports_at(0.0)
    xb, yb = cells.mean(axis=0)
    assert xb * yb != pytest.approx(0.0)
    assert r.c_at(0.0) == pytest.approx(-xb * yb, abs=1e-12)
    assert not r.locally_stable
    assert r.c_at(0.3) != pytest.approx(-r.c_at(-0.3))  # no mirror symmetry any more
    # every stable orientation is a + -> - sign change of the torque
    assert r.stable_orientations
    for e in r.stable_orientations:
        assert r.torque_at(e.lo - 1e-6) > 0 > r.torque_at(e.hi + 1e-6)


def test_settle_prediction_follows_the_torque():
    r = orientability(2.6, 2.1)
    assert r.settle(80 * DEG) in r.secondary_equilibria
    assert r.settle(10 * DEG) is r.aligned_equilibrium
    assert r.settle(45 * DEG).contains(45 * DEG)


# --------------------------------------------------------------------------- issue 11


L11 = plant.ArrayLayout.grid(11, 11, 0.12)


def _release(w, h, off, theta0, T=20.0):
    """Final orientation of a w x h box (cell spacings) released at rest at the elliptic
    field's equilibrium (offset ``off`` from the centre cell of an 11 x 11 array) at
    ``theta0``: the plant's open-loop run (viscous, k = (-20, -40) N/m)."""
    from supervisor.openloop import simulate_open_loop

    obj = plant.RigidObject("b", plant.Shape.rectangle(w * 0.12, h * 0.12), 1.0)
    e = (0.6 + off[0] * 0.12, 0.6 + off[1] * 0.12)
    tr = simulate_open_loop(
        L11, obj, (*e, theta0), "elliptic", duration=T, mu=5.0, k=(-20.0, -40.0), equilibrium=e
    )
    assert tr.status == ["moving"]
    return float(tr.final[0, 2])


@pytest.mark.parametrize(
    ("w", "h", "off"), [(2.6, 2.1, (0.5, 0.0)), (3.1, 2.1, (0.0, 0.0)), (3.4, 2.5, (0.5, 0.0))]
)
def test_verdicts_hold_in_the_plant(w, h, off):
    """Released at rest at sampled angles, the plant's box ends where settle() says: in the
    aligned band, or in a band that holds it; 'globally stable' only if none does."""
    r = orientability(w, h, off)
    for deg in (-70, -35, -10, 10, 25, 40, 55, 70, 85, 89):
        t0 = deg * DEG
        end = r.settle(t0)
        t1 = _release(w, h, off, t0)
        assert end is not None and end.contains(t1, 1e-6), (deg, math.degrees(t1), end)
        if end is not r.aligned_equilibrium:
            assert not r.globally_stable and end.holds


def test_issue_2_6_by_2_1_at_offset_half_is_not_globally_stable(capsys):
    """Issue 11: 'globally stable' with zero torque from 46.66 to 133.34 deg -- a box
    released at 60 or 80 deg stays there."""
    r = orientability(2.6, 2.1, (0.5, 0.0))
    assert r.locally_stable and not r.globally_stable
    (band,) = r.holding_bands
    assert math.degrees(band.lo) == pytest.approx(46.656, abs=1e-3)
    assert math.degrees(band.hi) == pytest.approx(133.344, abs=1e-3)
    for deg in (60, 80):
        assert math.degrees(_release(2.6, 2.1, (0.5, 0.0), deg * DEG)) == pytest.approx(deg)
    assert cli.main(["analyse", "orientability", "--width", "2.6", "--height", "2.1"]) == 0
    assert (
        cli.main(
            [
                "analyse",
                "orientability",
                "--width",
                "2.6",
                "--height",
                "2.1",
                "--offset",
                "0.5",
                "0",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out.split("Orientability")[-1]
    assert "globally stable: no -- a box released at rest in [46.66, 133.34] deg" in out


@pytest.mark.parametrize("w", [4.0, 6.0])
def test_whole_number_sizes_are_classified_as_the_plant_treats_them(w, capsys):
    """4 x 2.1 and 6 x 2.1: cells exactly on the edges at 0 deg. Analysed as the plant's
    closed boundary rule has it (the limit of a box larger by a hair), flagged degenerate;
    the same verdict and first transition as the box larger by 1e-6, none of the isolated
    artefacts the exact coincidence used to produce."""
    r = orientability(w, 2.1)
    near = orientability(w + 1e-6, 2.1)
    assert r.degenerate is not None and "exactly on the edges" in r.degenerate
    assert near.degenerate is None and orientability(w - 1e-6, 2.1).degenerate is None
    assert (r.locally_stable, r.globally_stable) == (near.locally_stable, near.globally_stable)
    assert r.first_transition_type == near.first_transition_type == "D"
    assert [e.kind for e in r.equilibria] == [e.kind for e in near.equilibria]
    assert r.degenerate_smaller == (False, False)
    assert r.to_dict()["degenerate"]["smaller_by_a_hair"]["locally_stable"] is False
    assert "degenerate:" in str(r) and orientability(3.1, 2.1).degenerate is None
    # the plant agrees: released slightly off aligned, the box turns away from 0 into the
    # secondary band settle() names
    end = _release(w, 2.1, (0.0, 0.0), 0.01)
    assert end > 0.015 and r.settle(0.01).contains(end, 1e-6) and r.settle(0.01).kind == "stable"


def test_the_smaller_box_of_a_degenerate_size_is_analysed_with_the_same_field():
    # degenerate_smaller is the verdict of the box smaller by a hair under the caller's
    # field constants (it used the default ones whatever the caller gave)
    for k_sxx, k_syy in ((-20.0, -40.0), (-40.0, -20.0)):
        for w, h in ((4.0, 3.0), (6.0, 2.1)):
            r = orientability(w, h, k_sxx=k_sxx, k_syy=k_syy)
            small = orientability(w - 1e-6, h - 1e-6, k_sxx=k_sxx, k_syy=k_syy)
            assert r.degenerate is not None and small.degenerate is None
            assert r.degenerate_smaller == (small.locally_stable, small.globally_stable)


# --------------------------------------------------------------------------- output / CLI


def test_result_outputs(tmp_path):
    r = orientability(3.1, 2.1)
    d = r.to_dict()
    for key in (
        "first_transition_type",
        "first_transition_angle",
        "locally_stable",
        "globally_stable",
        "stable_orientations",
        "transitions",
    ):
        assert key in d
    json.dumps(d)
    assert "type B" in str(r)
    ax = r.plot()
    ax.figure.savefig(tmp_path / "o.png")
    assert (tmp_path / "o.png").stat().st_size > 1000


def test_cli_json_and_errors(capsys):
    assert (
        cli.main(["analyse", "orientability", "--width", "2.6", "--height", "2.1", "--json"]) == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["first_transition_type"] == "B"
    assert out["locally_stable"] is True and out["globally_stable"] is False
    assert out["first_transition_angle"] == pytest.approx(
        orientability(2.6, 2.1).first_transition_angle
    )
    assert cli.main(["analyse", "orientability", "--width", "-1", "--height", "2"]) == 2
    err = capsys.readouterr().err
    assert "width" in err and len(err.strip().splitlines()) == 1
    assert (
        cli.main(
            ["analyse", "orientability", "--width", "3", "--height", "2", "--offset", "0.1", "0.2"]
        )
        == 0
    )
    assert "offset (0.1, 0.2)" in capsys.readouterr().out


def test_stability_map_cli_writes_csv_and_png(tmp_path, capsys):
    out = tmp_path / "m"
    code = cli.main(
        [
            "analyse",
            "stability-map",
            "--width",
            "2.1",
            "3.1",
            "--height",
            "2.1",
            "2.6",
            "--step",
            "0.5",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    rows = list(csv.DictReader((out / smap.CSV_NAME).read_text().splitlines()))
    assert len(rows) == 3 * 2
    for row in rows:
        r = orientability(float(row["width"]), float(row["height"]))
        assert int(row["locally_stable"]) == r.locally_stable
        assert int(row["globally_stable"]) == r.paper_globally_stable  # the map: §3.3.2
    assert (out / smap.PNG_NAME).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    assert cli.main(["analyse", "stability-map", "--step", "0", "--out", str(out)]) == 2


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"width": 0, "height": 1}, "width"),
        ({"width": 1, "height": float("nan")}, "height"),
        ({"width": 1, "height": 1, "offset": (1,)}, "offset"),
        ({"width": 2, "height": 1, "k_sxx": -2, "k_syy": -2}, "k_syy"),
        ({"width": 2, "height": 1, "spacing": -1}, "spacing"),
    ],
)
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        orientability(**kwargs)
