"""Sweep files: validation with key paths (exit 2, no traceback), every bad point listed
before anything runs, key paths into scenario and summary data."""

from __future__ import annotations

import pytest

from supervisor.cli import main as mdms
from supervisor.sweep import keypath, metrics
from supervisor.sweep.plan import make_plan
from supervisor.sweep.spec import SweepError, loads_sweep, parse_sweep

BASE = """
[scenario.run]
duration = 0.5
[scenario.array]
rows = 4
cols = 4
spacing = 0.12
[scenario.plant]
actuators = "ideal"
[[scenario.object]]
name = "box"
size = [0.3, 0.25]
mass = 1.0
pose = [0.18, 0.18, 0.2]
[scenario.control]
mode = "open-loop"
field = "elliptic"
[scenario.sensing]
source = "ideal"
[[scenario.faults]]
kind = "drop"
p = 0.1
"""


def sweep_text(body: str) -> str:
    return body + BASE


def problems_of(text: str) -> list[str]:
    with pytest.raises(SweepError) as info:
        make_plan(loads_sweep(text, "t"))
    return info.value.problems


def test_keypath_parse_lookup_assign():
    assert keypath.parse("faults[0].p") == ("faults", 0, "p")
    assert keypath.parse("object[0].size") == ("object", 0, "size")
    assert keypath.format_path(("a", 2, "b", 0)) == "a[2].b[0]"
    data = {"faults": [{"p": 0.1}], "control": {}}
    keypath.assign(data, "faults[0].p", 0.3)
    keypath.assign(data, "control.gains.ktheta", 2.0)  # a missing table is created
    assert data == {"faults": [{"p": 0.3}], "control": {"gains": {"ktheta": 2.0}}}
    assert keypath.lookup(data, "control.gains.ktheta") == 2.0
    assert keypath.lookup(data, "faults[3].p") is keypath.MISSING
    with pytest.raises(keypath.KeyPathError, match=r"faults\[1\] does not exist"):
        keypath.assign(data, "faults[1].p", 0.2)
    for bad in ("", "a..b", "a[x]", "1a"):
        with pytest.raises(keypath.KeyPathError):
            keypath.parse(bad)


def test_a_valid_sweep_resolves_every_point():
    sw = loads_sweep(
        sweep_text(
            '[sweep]\nmetrics = ["final.box.x"]\nseeds = 2\n'
            '[[axis]]\nkey = "faults[0].p"\nvalues = [0.0, 0.5]\n'
            '[[axis]]\nkey = "control.gains.ktheta"\nrange = {start = 1.0, stop = 4.0, num = 3, scale = "log"}\n'
        ),
        "t",
    )
    plan = make_plan(sw)
    assert len(plan.points) == 6 and len(plan.runs) == 12
    assert [p.values for p in plan.points[:3]] == [(0.0, 1.0), (0.0, 2.0), (0.0, 4.0)]
    r = plan.runs[3]  # point 1, seed index 1
    assert (r.point, r.seed_index) == (1, 1)
    assert r.scenario["faults"][0]["p"] == 0.0
    assert r.scenario["control"]["gains"]["ktheta"] == 2.0
    assert r.scenario["run"]["seed"] == r.seed
    assert sw.base["faults"][0]["p"] == 0.1  # the base is never modified


def test_file_level_problems_name_their_keys_all_at_once():
    text = sweep_text(
        '[sweep]\nmetrics = ["final.box.x", "wall_time_s", "final.bx.x"]\ntime_limt = 3.0\n'
        'combine = "grid"\nsamples = 4\n'
        '[[axis]]\nkey = "faults[0].p"\nvalues = [0.1]\nrange = {start = 0.0, stop = 1.0, num = 2}\n'
        '[[axis]]\nkey = "plant.mu"\nrange = {start = 1.0, stop = 2.0}\nlabels = ["a"]\n'
        '[[plot]]\nkind = "heatmap"\nx = "plant.mew"\nmetric = "final.box.y"\n'
    )
    with pytest.raises(SweepError) as info:
        loads_sweep(text, "t")
    got = info.value.problems
    # pydantic's per-key problems come first and alone (the file's shape is wrong)
    assert got == ["sweep.time_limt: unknown key; did you mean 'time_limit'?"]
    text = text.replace("time_limt = 3.0\n", "")
    with pytest.raises(SweepError) as info:
        loads_sweep(text, "t")
    got = info.value.problems
    want = [
        "sweep.samples: only for combine = 'random' or 'latin-hypercube'",
        "sweep.metrics[1]: 'wall_time_s' depends on the machine; per-run wall times are in timings.csv",
        "axis[0]: give either values or range, not both",
        "axis[1].range.num: missing required key for combine = 'grid'",
        "plot[0].x: no axis named 'plant.mew'; did you mean 'plant.mu'?",
        "plot[0].metric: 'final.box.y' is not in sweep.metrics",
        "plot[0].y: missing required key for kind = 'heatmap'",
    ]
    for line in want:
        assert line in got, (line, got)
    # checked against the base scenario's objects, in the same report
    assert "sweep.metrics[2]: final.bx: the scenario has no object 'bx' (its objects: box)" in got


def test_object_names_of_metrics_are_checked_against_the_base():
    with pytest.raises(SweepError) as info:
        loads_sweep(sweep_text('[sweep]\nmetrics = ["final.bx.x"]\n'), "t")
    assert info.value.problems == [
        "sweep.metrics[0]: final.bx: the scenario has no object 'bx' (its objects: box)"
    ]


def test_every_bad_point_is_listed_before_anything_runs():
    got = problems_of(
        sweep_text(
            '[sweep]\nmetrics = ["final.box.x"]\n'
            '[[axis]]\nkey = "faults[0].p"\nname = "p"\nvalues = [0.5, 1.5, 2.0]\n'
            '[[axis]]\nkey = "object[0].mass"\nvalues = [1.0, -1.0]\n'
        )
    )
    bad = [p for p in got if p.startswith("point ")]
    # points (p, mass): 1.5 and 2.0 fail with any mass, -1.0 fails with any p
    assert {p.split(":")[0] for p in bad} == {
        "point 1 (p=0.5, object[0].mass=-1)",
        "point 2 (p=1.5, object[0].mass=1)",
        "point 3 (p=1.5, object[0].mass=-1)",
        "point 4 (p=2, object[0].mass=1)",
        "point 5 (p=2, object[0].mass=-1)",
    }
    assert any("faults[0].p" in p and "1.5" in p for p in bad)
    assert any("object[0].mass" in p for p in bad if p.startswith("point 1 "))


def test_axis_key_that_does_not_fit_the_base_is_reported_once():
    got = problems_of(
        sweep_text(
            '[sweep]\nmetrics = ["final.box.x"]\n[[axis]]\nkey = "faults[2].p"\nvalues = [0.1, 0.2]\n'
        )
    )
    assert got == [
        "axis[0].key: faults[2] does not exist (the base scenario has 1 entry in faults)"
    ]


def test_scenario_problems_of_the_base_are_prefixed():
    text = sweep_text(
        '[sweep]\nmetrics = ["final.box.x"]\nset = { "plant.frcition" = "viscous" }\n'
    )
    with pytest.raises(SweepError) as info:
        loads_sweep(text, "t")
    assert any(p.startswith("scenario: plant.frcition: unknown key") for p in info.value.problems)


def test_metric_values_and_kinds():
    s = {
        "stop_reason": "at_target",
        "sim_time_s": 3.5,
        "localisation": {"cells_total": 9, "cells_correct": 9, "converged_at_s": None},
        "objects": {"a": {"position_error_m": 0.01, "theta_error_rad": -0.2}, "b": {}},
    }
    assert metrics.value(s, "reached_target") is True
    assert metrics.value(s, "localisation_complete") is True
    assert metrics.value(s, "time_to_target_s") == 3.5
    assert metrics.value(s, "theta_error_rad") == 0.2
    assert metrics.value(s, "localisation.converged_at_s") is None
    assert metrics.value(s, "localisation.nothing") is None
    assert metrics.value(s, "localisation") is None  # a table is not a value
    assert metrics.kind_of([True, None, False]) == "boolean"
    assert metrics.kind_of([1, 2.5, None]) == "numeric"
    assert metrics.kind_of(["a", 1]) == "text"


def test_summary_roots_named_by_metric_checks_exist_in_a_real_summary():
    """metrics.metric_problem knows the tables final / objects / localisation / network by
    name: they must be what summary_dict really writes."""
    from supervisor import orchestrator
    from supervisor.outputs import summary_dict
    from supervisor.scenario import parse_scenario

    sw = loads_sweep(sweep_text('[sweep]\nmetrics = ["final.box.x"]\n'), "t")
    res = orchestrator.run(parse_scenario(sw.base, "t"), progress=False, duration=0.05)
    s = summary_dict(res, "0" * 64)
    for root in ("final", "objects", "object_status", "network", "localisation"):
        assert isinstance(s[root], dict)
    assert "wall_time_s" in s and "stop_reason" in s and "sim_time_s" in s


def test_cli_bad_sweep_file_exits_2_one_line_per_problem(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        sweep_text(
            '[sweep]\nmetrics = ["final.box.x"]\n[[axis]]\nkey = "plant.mu"\nvalues = [-1.0]\n'
        )
    )
    assert mdms(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "point 0 (plant.mu=-1): plant.mu: " in err
    assert not (tmp_path / "o").exists()  # nothing ran, nothing was written
    (tmp_path / "notoml.toml").write_text("[sweep\n")
    assert mdms(["sweep", str(tmp_path / "notoml.toml")]) == 2
    assert "invalid TOML" in capsys.readouterr().err


def test_parse_sweep_needs_exactly_one_base(tmp_path):
    with pytest.raises(SweepError, match=r"sweep.scenario: give either"):
        parse_sweep({"sweep": {"metrics": ["final.box.x"]}}, "t")
    with pytest.raises(SweepError, match=r"no such file"):
        parse_sweep({"sweep": {"metrics": ["x.y"], "scenario": "nope.toml"}}, "t", tmp_path)
