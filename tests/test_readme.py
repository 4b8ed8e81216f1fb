"""The README's promises: its Python example runs and says what eq. 38 says it should."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_opens_with_the_two_setup_commands():
    first_block = re.search(r"```sh\n(.*?)```", README.read_text(), re.S).group(1)
    lines = [ln for ln in first_block.splitlines() if ln.strip()]
    assert len(lines) == 2
    assert "mdms run" in lines[0] and "pip install" in lines[0]
    assert "pytest" in lines[1] and "pip install" in lines[1]


def test_readme_physics_example_gives_the_elliptic_field_spring_force():
    code = re.search(r"```python\nimport numpy as np, plant\n(.*?)```", README.read_text(), re.S)
    ns: dict = {}
    exec("import numpy as np, plant\n" + code.group(1), ns)
    # eq. 38: at rest the elliptic field's net force is k_s X_cm, whatever the supports
    np.testing.assert_allclose(ns["f"], [-20 * 0.05, -40 * 0.04], rtol=1e-12)
    assert abs(ns["N"].sum() - 9.81) < 1e-12  # eq. 3: the supports carry the weight
