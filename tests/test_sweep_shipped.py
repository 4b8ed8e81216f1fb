"""The shipped sweeps of scenarios/sweeps/: each one valid, of the size its comment says,
and — run in a reduced size — showing the result its comment expects; the figures they
draw (the stability chart with the circle criterion's bound)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from supervisor.scenario import SCENARIO_DIR
from supervisor.sweep import driver, plots
from supervisor.sweep.plan import make_plan
from supervisor.sweep.spec import load_sweep, parse_sweep

SWEEPS = Path(SCENARIO_DIR) / "sweeps"


def reduced(name: str, axes: dict[str, list], seeds=1, duration=None):
    """The shipped sweep ``name`` with other axis values (by axis name), seeds, duration."""
    data = tomllib.loads((SWEEPS / f"{name}.toml").read_text())
    for ax in data["axis"]:
        col = ax.get("name", ax["key"])
        if col in axes:
            ax.pop("range", None)
            vals = axes[col]
            if "link" in ax:  # keep the linked values of the values kept
                idx = [ax["values"].index(v) for v in vals]
                ax["link"] = {k: [lv[i] for i in idx] for k, lv in ax["link"].items()}
                ax["labels"] = [ax["labels"][i] for i in idx]
            ax["values"] = vals
    data["sweep"]["seeds"] = seeds
    if duration is not None:
        data["sweep"]["duration"] = duration
    return parse_sweep(data, name, SWEEPS)


def by(rows, *cols):
    return {tuple(r[c] for c in cols): r for r in rows}


def test_every_shipped_sweep_is_valid_and_as_large_as_it_says():
    sizes = {p.stem: len(make_plan(load_sweep(p)).runs) for p in sorted(SWEEPS.glob("*.toml"))}
    assert sizes == {"delay_instability": 48, "kinematic_gain": 24, "localisation_vs_drop": 140}
    for p in SWEEPS.glob("*.toml"):
        assert "Expected result" in p.read_text(), p.name


def test_localisation_vs_drop_reduced(tmp_path):
    sw = reduced("localisation_vs_drop", {"drop p": [0.0, 0.6]}, seeds=2, duration=1.5)
    res = driver.run(sw, out=tmp_path, jobs=2, plots=False)
    rows = res.rows
    clean = [r for r in rows if r["drop p"] == 0.0]
    lossy = [r for r in rows if r["drop p"] == 0.6]
    assert all(r["localisation_complete"] for r in clean)
    # without loss the protocol's timing does not depend on the seed: one completion time
    (t_clean,) = {r["localisation.converged_at_s"] for r in clean}
    assert 0.0 < t_clean < 1.5
    assert not any(r["localisation_complete"] for r in lossy)
    assert all(r["network.dropped"] > 0 for r in lossy)


def test_delay_instability_reduced(tmp_path):
    sw = reduced("delay_instability", {"k_theta": [0.5, 2.0], "baud": [9600, 38400]}, duration=8.0)
    res = driver.run(sw, out=tmp_path, jobs=2, plots=False, keep_runs=True)
    got = by(res.rows, "k_theta", "baud")
    assert got[(0.5, 9600)]["reached_target"] is True  # settles on the slow bus
    assert got[(2.0, 9600)]["reached_target"] is False  # the delay destabilises k_theta = 2
    # ... into a sustained oscillation: over the last 2 s of the kept trace the orientation
    # swings by more than 0.3 rad from its target (the end sample alone may be near a
    # zero crossing of the swing)
    trace = np.genfromtxt(
        tmp_path / "runs" / got[(2.0, 9600)]["run_id"] / "trace.csv", delimiter=",", names=True
    )
    late = trace["t"] > trace["t"][-1] - 2.0
    assert np.abs(np.remainder(trace["theta"][late] + np.pi, 2 * np.pi) - np.pi).max() > 0.3
    assert got[(2.0, 38400)]["reached_target"] is True  # a faster bus: short delay, settles
    assert got[(2.0, 38400)]["time_to_target_s"] < 5.0


def test_kinematic_gain_reduced(tmp_path):
    sw = reduced(
        "kinematic_gain",
        {"position": [[0.66, 0.60, 0.6]], "k_theta": [390.0, 3900.0]},
        duration=1.0,
    )
    res = driver.run(sw, out=tmp_path, jobs=2, plots=False)
    got = by(res.rows, "k_theta", "dt")
    assert got[(390.0, 0.001)]["reached_target"] is True
    assert got[(390.0, 0.00025)]["reached_target"] is True
    assert got[(3900.0, 0.001)]["reached_target"] is False  # K' dt = 3.9: sampling-unstable
    assert got[(3900.0, 0.00025)]["reached_target"] is True  # the same gain, dt/4: settles


def test_stability_chart_draws_the_circle_bound(tmp_path, monkeypatch):
    """The stability chart from journal records (no emulation); the bound is computed by
    supervisor.analysis.circle (slow: checked by its own tests), stubbed here."""
    from supervisor.sweep.journal import Record

    sw = reduced("delay_instability", {"k_theta": [0.5, 2.0], "baud": [9600, 38400]})
    plan = make_plan(sw)
    records = {
        r.run_hash: Record(
            r.run_hash,
            "ok",
            "",
            {
                "stop_reason": "at_target" if r.values != (2.0, 9600) else "duration",
                "sim_time_s": 4.0,
                "trace_sha256": "0" * 64,
                "objects": {"box": {"position_error_m": 0.01, "theta_error_rad": 0.01}},
                "localisation": {"converged_at_s": 1.3},
            },
            1.0,
            "h:1",
        )
        for r in plan.runs
    }
    calls = []

    def bounds(plan_, grid):
        calls.append(grid)
        return {"eq73": 39.1, "exact": 86.0}

    monkeypatch.setattr(plots, "circle_bounds", bounds)
    res = driver.write_folder(plan, records, tmp_path, status="complete")
    assert calls == [8]
    assert (tmp_path / "stability_ktheta_baud.png").stat().st_size > 10_000
    assert (tmp_path / "theta_error_ktheta_baud.png").exists()
    import json

    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["circle_ktheta_bounds"] == {"eq73": 39.1, "exact": 86.0}
    assert [a["mean"] for a in res.aggregate if a["metric"] == "reached_target"] == [1, 1, 0, 1]


@pytest.mark.parametrize("name", ["localisation_vs_drop", "kinematic_gain"])
def test_shipped_plots_render_from_records(tmp_path, name):
    from supervisor.sweep.journal import Record

    plan = make_plan(load_sweep(SWEEPS / f"{name}.toml"))
    records = {
        r.run_hash: Record(
            r.run_hash,
            "ok",
            "",
            {
                "stop_reason": "at_target" if r.seed_index % 2 else "duration",
                "sim_time_s": 1.0 + r.index % 3,
                "trace_sha256": "0" * 64,
                "objects": {"box": {"theta_error_rad": 0.01 * r.index}},
                "network": {"dropped": r.index},
                "localisation": {
                    "cells_total": 31,
                    "cells_correct": 31 - r.seed_index % 2,
                    "converged_at_s": 0.5 + 0.01 * r.index,
                },
            },
            1.0,
            "h:1",
        )
        for r in plan.runs[: len(plan.runs) // 2 + 1]  # half done: plots of a partial sweep
    }
    if name == "kinematic_gain":
        pytest.MonkeyPatch().setattr(
            plots, "circle_bounds", lambda p, g: {"eq73": 39.2, "exact": 86.5}
        )
    res = driver.write_folder(plan, records, tmp_path, status="interrupted")
    pngs = [p for p in res.files if p.suffix == ".png"]
    assert pngs and all(p.stat().st_size > 5_000 for p in pngs)
