"""Named random streams: stable across processes and hash seeds, independent per name."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from cellnet import rng

CODE = "from cellnet import rng; print(rng(42, 'link:3,4:E').integers(0, 2**32, 4).tolist())"


def test_same_name_same_stream_and_names_independent():
    a = rng(42, "link:3,4:E").random(1000)
    assert np.array_equal(a, rng(42, "link:3,4:E").random(1000))
    b = rng(42, "link:3,4:W").random(1000)
    c = rng(43, "link:3,4:E").random(1000)
    assert not np.array_equal(a, b) and not np.array_equal(a, c)
    # weakly correlated, as independent uniforms should be (|r| < 5/sqrt(n))
    assert abs(np.corrcoef(a, b)[0, 1]) < 5 / np.sqrt(1000)


def test_stable_across_processes_and_hash_seeds():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    outs = set()
    for hs in ("0", "12345"):
        env = dict(os.environ, PYTHONHASHSEED=hs, PYTHONPATH=root)
        outs.add(subprocess.check_output([sys.executable, "-c", CODE], env=env, text=True))
    assert len(outs) == 1
    here = str(rng(42, "link:3,4:E").integers(0, 2**32, 4).tolist())
    assert outs == {here + "\n"}


@pytest.mark.parametrize(("seed", "name"), [(-1, "x"), (1.5, "x"), (True, "x"), (1, ""), (1, 3)])
def test_validation(seed, name):
    with pytest.raises(ValueError, match="seed" if name == "x" else "name"):
        rng(seed, name)
