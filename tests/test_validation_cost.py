"""The linear-time (or n log n) kernels of issue 13 against their definitions: the fault
windows' segments (a frame visits only the faults it can meet, with the same draws), the
median nearest-neighbour spacing (k-d tree), the array's cell lookup, the nesting scan
of the TOML text."""

from __future__ import annotations

import numpy as np
import pytest

from cellnet.faults import Fault, LinkFaults
from plant.layout import median_nn_distance
from supervisor.scenario import ScenarioError, loads_scenario
from supervisor.scenario._array import ArraySection
from supervisor.scenario._loading import MAX_NESTING, nesting_depth


class ScanEveryFault(LinkFaults):
    SCAN_ALL = 10**9  # the reference: every frame visits every fault


def _faults(n: int, seed: int) -> list[Fault]:
    rng = np.random.default_rng(seed)
    kinds = ("drop", "duplicate", "delay", "corrupt", "link_down")
    out = []
    for i in range(n):
        start = float(rng.uniform(0, 1))
        end = None if i % 7 == 0 else start + float(rng.exponential(0.05))
        kind = kinds[i % len(kinds)]
        extra = {"p": 0.4} if kind in ("drop", "duplicate", "corrupt") else {}
        if kind == "delay":
            extra = {"delay": 0.001, "jitter": 0.0005}
        out.append(Fault(kind=kind, start=start, end=end, **extra))
    return out


@pytest.mark.parametrize("n", [3, 9, 200])
def test_segments_make_the_same_decisions_as_visiting_every_fault(n):
    faults = _faults(n, seed=n)
    streams = lambda: [(f, np.random.default_rng(i)) for i, f in enumerate(faults)]  # noqa: E731
    fast, ref = LinkFaults(streams()), ScanEveryFault(streams())
    rng = np.random.default_rng(1)
    t = 0.0
    for _ in range(3000):
        t += float(rng.exponential(0.0005))
        tx = float(rng.uniform(1e-4, 2e-3))
        assert fast.decide(t, t + tx) == ref.decide(t, t + tx)
        assert fast.last_reason == ref.last_reason
    if n == 200:  # a stream is made at its first draw only: factories work as well
        lazy = LinkFaults(
            [(f, (lambda i=i: np.random.default_rng(i))) for i, f in enumerate(faults)]
        )
        again = ScanEveryFault(streams())
        for k in range(500):
            assert lazy.decide(k * 1e-3, k * 1e-3 + 5e-4) == again.decide(k * 1e-3, k * 1e-3 + 5e-4)


def test_median_nn_distance_matches_the_distance_matrix():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 1, (300, 2))
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    assert median_nn_distance(pos) == pytest.approx(float(np.median(d.min(axis=1))), rel=1e-12)
    assert median_nn_distance(np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])) == 0.0


def test_has_cells_is_membership_in_the_cell_indices():
    a = ArraySection.model_validate({"rows": 7, "cols": 9, "holes": [[0, 0], [3, 4], [6, 8]]})
    cells = {tuple(rc) for rc in a.cell_indices().tolist()}
    probe = [[r, c] for r in range(-2, 10) for c in range(-2, 12)] + [[10**12, 3]]
    got = a.has_cells(probe)
    assert got.tolist() == [tuple(rc) in cells for rc in probe]
    assert len(cells) == 7 * 9 - 3


def test_nesting_depth_counts_brackets_outside_strings_and_comments():
    text = 'a = [[1, 2], [3]]  # [[[[[[\nb = "[[[[[[" \nc = { d = [{ e = 1 }] }\n[[object]]\n'
    assert nesting_depth(text) == (3, 3)  # line 3: an inline table, an array, an inline table
    assert nesting_depth("x = '''\n[[[[[[\n'''\ny = [[[]]]\n") == (3, 4)


def test_deep_nesting_is_refused_with_its_line_not_a_recursion_error():
    deep = "[run]\nseed = 1\nx = " + "[" * 500 + "]" * 500 + "\n"
    with pytest.raises(ScenarioError) as e:
        loads_scenario(deep, "deep")
    assert e.value.problems == [
        f"deep: line 3: arrays or inline tables nested 500 deep; a scenario nests them at most "
        f"{MAX_NESTING} deep"
    ]
