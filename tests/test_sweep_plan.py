"""Run keys and seeds: each run's seed is SeedSequence(sweep seed, hash of its key), never
a function of the order, the other points or the process; sampling designs."""

from __future__ import annotations

import hashlib
import struct
import subprocess
import sys

import numpy as np
import pytest
from test_sweep_spec import sweep_text

from supervisor.sweep.plan import derive_seed, format_value, make_plan, run_key
from supervisor.sweep.spec import loads_sweep


def plan_of(body: str):
    return make_plan(loads_sweep(sweep_text(body), "t"))


def seeds_by_key(plan):
    return {(r.values, r.seed_index): r.seed for r in plan.runs}


def test_seed_is_seedsequence_of_the_sweep_seed_and_the_hash_of_the_key():
    key = run_key([("faults[0].p", 0.25)], 3)
    assert key == '{"axes":[["faults[0].p",0.25]],"seed_index":3}'
    words = struct.unpack("<4I", hashlib.sha256(key.encode()).digest()[:16])
    want = int(np.random.SeedSequence(11, spawn_key=words).generate_state(1, np.uint32)[0])
    assert derive_seed(11, key) == want
    assert derive_seed(12, key) != want


def test_seeds_do_not_depend_on_order_or_on_the_other_points():
    head = '[sweep]\nseed = 5\nmetrics = ["final.box.x"]\nseeds = 3\n'
    a = plan_of(head + '[[axis]]\nkey = "faults[0].p"\nvalues = [0.1, 0.2]\n')
    b = plan_of(head + '[[axis]]\nkey = "faults[0].p"\nvalues = [0.3, 0.2, 0.1]\n')
    sa, sb = seeds_by_key(a), seeds_by_key(b)
    assert all(sb[k] == v for k, v in sa.items())
    assert len(set(sb.values())) == len(sb)  # every run its own seed
    # the same runs hash the same (that is what resuming relies on)
    ha = {(r.values, r.seed_index): r.run_hash for r in a.runs}
    hb = {(r.values, r.seed_index): r.run_hash for r in b.runs}
    assert all(hb[k] == v for k, v in ha.items())
    # a different sweep seed changes every seed
    c = plan_of(
        head.replace("seed = 5", "seed = 6")
        + '[[axis]]\nkey = "faults[0].p"\nvalues = [0.1, 0.2]\n'
    )
    assert not set(seeds_by_key(c).values()) & set(sa.values())


def test_seed_list_picks_seed_indices():
    head = '[sweep]\nmetrics = ["final.box.x"]\n'
    full = seeds_by_key(plan_of(head + "seeds = 5\n"))
    some = seeds_by_key(plan_of(head + "seeds = [4, 1]\n"))
    assert some == {k: full[k] for k in [((), 4), ((), 1)]}


PLAN_BODY = (
    '[sweep]\nmetrics = ["final.box.x"]\nseeds = 2\n'
    '[[axis]]\nkey = "object[0].pose"\nvalues = [[0.18, 0.18, 0.2], [0.2, 0.18, 0.0]]\n'
)


def test_plan_is_the_same_in_another_process_with_another_hash_seed():
    code = (
        "import sys; sys.path.insert(0, 'tests');"
        "from test_sweep_plan import plan_of, PLAN_BODY;"
        "print([(r.seed, r.run_hash) for r in plan_of(PLAN_BODY).runs])"
    )
    env = {"PYTHONHASHSEED": "12345", "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    ).stdout
    assert out.strip() == str([(r.seed, r.run_hash) for r in plan_of(PLAN_BODY).runs])


def test_ranges_are_rounded_to_what_one_would_type():
    p = plan_of(
        '[sweep]\nmetrics = ["final.box.x"]\n'
        '[[axis]]\nkey = "faults[0].p"\nrange = {start = 0.0, stop = 0.6, num = 7}\n'
    )
    assert [v for (v,) in (pt.values for pt in p.points)] == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    p = plan_of(
        '[sweep]\nmetrics = ["final.box.x"]\n'
        '[[axis]]\nkey = "network.baud"\nrange = {start = 1200, stop = 9600, num = 4, scale = "log", integer = true}\n'
    )
    assert [v for (v,) in (pt.values for pt in p.points)] == [1200, 2400, 4800, 9600]


@pytest.mark.parametrize("combine", ["latin-hypercube", "random"])
def test_sampled_designs(combine):
    body = (
        f'[sweep]\nmetrics = ["final.box.x"]\ncombine = "{combine}"\nsamples = 10\nseed = 9\n'
        '[[axis]]\nkey = "faults[0].p"\nrange = {start = 0.0, stop = 1.0}\n'
        '[[axis]]\nkey = "control.gains.ktheta"\nrange = {start = 0.1, stop = 10.0, scale = "log"}\n'
        '[[axis]]\nkey = "object[0].mass"\nvalues = [0.5, 1.0]\n'
    )
    p = plan_of(body)
    assert len(p.points) == 10 and len(p.runs) == 10
    ps = np.array([pt.values[0] for pt in p.points])
    ks = np.array([pt.values[1] for pt in p.points])
    assert ((ps >= 0) & (ps < 1)).all() and ((ks >= 0.1) & (ks <= 10)).all()
    assert {pt.values[2] for pt in p.points} <= {0.5, 1.0}
    if combine == "latin-hypercube":
        # one point in each of the 10 strata of every axis (linear, and log for ktheta)
        assert sorted(np.floor(ps * 10).astype(int)) == list(range(10))
        u = (np.log(ks) - np.log(0.1)) / (np.log(10.0) - np.log(0.1))
        assert sorted(np.floor(u * 10 + 1e-9).astype(int)) == list(range(10))
        assert sorted(pt.values[2] for pt in p.points) == [0.5] * 5 + [1.0] * 5
    again = plan_of(body)
    assert [r.values for r in again.runs] == [r.values for r in p.runs]
    other = plan_of(body.replace("seed = 9", "seed = 10"))
    assert [r.values for r in other.runs] != [r.values for r in p.runs]


def test_linked_keys_move_with_their_axis():
    p = plan_of(
        '[sweep]\nmetrics = ["final.box.x"]\n'
        '[[axis]]\nkey = "object[0].pose"\nvalues = [[0.18, 0.18, 0.2], [0.2, 0.18, 0.0]]\n'
        'link = { "control.target" = [[0.1, 0.1, 0.0], [0.2, 0.2, 0.0]] }\n'
    )
    assert [r.scenario["control"]["target"] for r in p.runs] == [[0.1, 0.1, 0.0], [0.2, 0.2, 0.0]]


def test_value_formatting_is_fixed():
    assert [
        format_value(v) for v in (True, 3, 0.1, -0.0, 1e-7, float("nan"), None, [1, 0.5], "a")
    ] == ["true", "3", "0.1", "0", "1e-07", "", "", "[1,0.5]", "a"]
    assert format_value(0.1 + 0.2) == "0.3"
