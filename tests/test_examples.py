"""The worked examples of examples/ run the way a user runs them: copied to a temporary
folder outside the repository, their own pytest files against the installed mdms (no
PYTHONPATH, no conftest of ours) — together with the README's fixture example, run with
the example's user-written firmware in place of ``mypkg.fw:MyFirmware``."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _readme_fixture_example() -> str:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```python\n(import pytest\n+@pytest.mark.trio\n.*?)```", text, re.S)
    assert block, "README: the mdms_array example is missing"
    code = block.group(1)
    assert '"mypkg.fw:MyFirmware"' in code
    return code.replace('"mypkg.fw:MyFirmware"', '"wave_fw:WaveLocaliser"')


def test_examples_pass_from_a_folder_outside_the_repository(tmp_path):
    folders = sorted(p for p in EXAMPLES.iterdir() if p.is_dir() and any(p.glob("test_*.py")))
    assert folders, "examples/ holds no example with tests"
    results = {}
    for src in folders:
        dst = tmp_path / src.name
        shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__", "*-out"))
        if src.name == "wave_localisation":
            (dst / "test_readme_example.py").write_text(_readme_fixture_example())
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        proc = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts="],
            cwd=dst,
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        results[src.name] = proc
        assert proc.returncode == 0, f"{src.name}:\n{proc.stdout[-4000:]}\n{proc.stderr[-2000:]}"
        # every test of the example ran (none skipped), the README example included
        n_tests = sum(
            len(re.findall(r"^(?:async )?def test_", f.read_text(), re.M))
            for f in dst.glob("test_*.py")
        )
        passed = int(re.search(r"(\d+) passed", proc.stdout).group(1))
        assert passed >= n_tests and "skipped" not in proc.stdout
    assert "wave_localisation" in results
