"""Step-size safety (plant.step_size and the plant.dt rules of mdms validate): the plant
sub-steps stiff objects or refuses the step with the limit and why; no accepted scenario
overflows. The issue-11 cases: a 1 g box with no-slip, a 1e-9 kg box, mu = 1e4 at 1 ms."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant import ArrayLayout, Plant, RigidObject, Shape
from plant.step_size import MAX_SUBSTEPS, RK4_LIMIT
from supervisor import cli, orchestrator
from supervisor.scenario import ScenarioError, loads_scenario

MDMS = ArrayLayout.mdms18()

SCENARIO = """
[run]
duration = {duration}
[array]
rows = 3
cols = 6
spacing = 0.12
[plant]
friction = "{friction}"
mu = {mu}
dt = {dt}
actuators = "{actuators}"
[[object]]
size = [0.37, 0.25]
mass = {mass}
pose = [0.25, 0.12, 0.1]
[control]
target = [0.35, 0.12, 0.0]
[sensing]
source = "ideal"
"""


def _scenario(**kw):
    p = {"duration": 0.5, "friction": "viscous", "mu": 5.0, "dt": 0.001, "actuators": "ideal"}
    p.update(mass=1.0)
    p.update(kw)
    return SCENARIO.format(**p)


def test_a_one_gram_box_with_no_slip_is_sub_stepped():
    """n b^N dt / m = 7 x 1.175 / 0.001 x 1e-3 = 8 > 2.5: the plant takes equal RK4
    sub-steps (the same trajectory as a plant at dt / n) instead of reaching 1e5 m/s."""
    box = RigidObject("g", Shape.rectangle(0.37, 0.25), 0.001)
    V = np.tile([0.05, 0.0], (MDMS.n_cells, 1))
    V[::2, 1] = 0.03
    p = Plant(MDMS, [box], [(0.25, 0.12, 0.1)], 0.0, "no-slip", 1e-3)
    n = p.bodies[0].n_sub
    assert 1 < n <= MAX_SUBSTEPS
    fine = Plant(MDMS, [box], [(0.25, 0.12, 0.1)], 0.0, "no-slip", 1e-3 / n)
    assert fine.bodies[0].n_sub == 1
    for _ in range(300):
        p.step(V)
        for _ in range(n):
            fine.step(V)
        assert np.abs(p.state - fine.state).max() < 1e-12
    assert np.abs(p.state[0, 3:5]).max() < 0.1  # it follows the wheels


def test_too_stiff_is_refused_with_the_limit_and_why():
    with pytest.raises(ValueError) as e:
        Plant(MDMS, [RigidObject("b", Shape.rectangle(0.37, 0.25), 1.0)], [(0.3, 0.12, 0)], 1e4)
    msg = str(e.value)
    assert msg.startswith("dt: 0.001 s is too large for 'b' under viscous friction")
    assert "rotational damping" in msg and f"at most {MAX_SUBSTEPS}" in msg
    assert "use dt <= 0.000272 s" in msg
    assert RK4_LIMIT == 2.5


def test_issue_cases_through_validation(tmp_path, capsys):
    # viscous mu = 1e4 at 1 ms: refused by validate and by run, naming plant.dt and why
    text = _scenario(mu=1e4)
    with pytest.raises(ScenarioError) as e:
        loads_scenario(text)
    (line,) = e.value.problems
    assert line.startswith("plant.dt: 0.001 s is too large") and "use dt <= 0.000272 s" in line
    path = tmp_path / "stiff.toml"
    path.write_text(text)
    assert cli.main(["validate", str(path)]) == 2
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "plant.dt" in err and "Traceback" not in err
    # a 1e-9 kg box under the closed loop's force gains (ideal wheels): refused
    with pytest.raises(ScenarioError) as e:
        loads_scenario(_scenario(mass=1e-9))
    (line,) = e.value.problems
    assert line.startswith("plant.dt:") and "control.v_max" in line
    # ... with emulated wheels (motor-limited) and a 1 g box with no-slip: accepted, bounded
    for kw in ({"mass": 1e-9}, {"mass": 0.001, "friction": "no-slip"}):
        sc = loads_scenario(_scenario(actuators="emulated", duration=0.3, **kw))
        res = orchestrator.run(sc, progress=False)
        assert np.isfinite(res.states).all() and np.abs(res.states[..., 3:5]).max() < 1.0


@settings(max_examples=12, deadline=None)
@given(
    st.sampled_from(["viscous", "coulomb", "no-slip"]),
    st.sampled_from([0.05, 1.0, 5.0, 50.0, 1e3, 1e5]),
    st.sampled_from([1e-9, 1e-4, 0.01, 1.0, 100.0]),
    st.sampled_from([1e-4, 1e-3, 5e-3, 0.02]),
)
def test_whatever_validate_accepts_runs_without_overflow(friction, mu, mass, dt):
    text = _scenario(friction=friction, mu=mu, mass=mass, dt=dt, duration=0.2)
    try:
        sc = loads_scenario(text)
    except ScenarioError as e:
        assert e.problems
        return
    with np.errstate(all="raise"):
        res = orchestrator.run(sc, progress=False)
    assert np.isfinite(res.states).all()
    assert np.abs(res.states[..., 3:5]).max() < 10.0
