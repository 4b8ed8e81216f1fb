"""Benchmark of scenario validation against size: the cases of issue 13 that were quadratic.

Run: ``.venv/bin/python bench/validate_bench.py [--cases NAME,...] [--base REV] [--timeout S]``.

Each (case, size) runs in its own subprocess (``--case NAME --size N --root PATH``; the
child prints one JSON line): wall time of ``supervisor.scenario.loads_scenario`` on the
generated text (the problems it reports counted) and the child's peak memory
(``ru_maxrss``, imports included, ~100 MiB). ``--base REV`` runs every point on commit REV
too (checked out with ``bench/run_bench.py``'s ``base_checkout``), alternating, so both are
measured in one run; a point slower than ``--timeout`` seconds (default 60) prints ``>``.

Cases (the issue's "done when": each under 2 s and 500 MB at its largest size):

* ``dup_holes`` — a 20 x 20 grid listing the hole [1, 1] N times (N - 1 problems);
* ``polygon`` — one object, a simple star polygon with N vertices (every check passes);
* ``positions`` — N explicit cell positions on a jittered grid, without ``spacing`` (the
  median nearest-neighbour distance is the spacing);
* ``faults`` — the demo with N ``[[faults]]`` tables (short drop windows spread over the
  run); ``faults_run`` — the same scenario validated and run for 0.2 emulated s.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SIZES = {
    "dup_holes": (10_000, 20_000, 40_000, 200_000),
    "polygon": (500, 1_000, 2_000),
    "positions": (10_000, 20_000),
    "faults": (200, 2_000),
    "faults_run": (200, 2_000),
}


def _demo(root: Path) -> str:
    text = (root / "scenarios" / "mdms18_closed_loop.toml").read_text()
    return text.replace("duration = 20.0", "duration = 0.2")


def scenario_text(case: str, n: int, root: Path) -> str:
    if case == "dup_holes":
        holes = ", ".join(["[1, 1]"] * n)
        return (
            f"[array]\nrows = 20\ncols = 20\nspacing = 0.1\nholes = [{holes}]\n"
            "[[object]]\nsize = [0.3, 0.2]\npose = [0.9, 0.9, 0.0]\ntarget = [1.0, 1.0, 0.0]\n"
        )
    if case == "polygon":
        pts = []
        for i in range(n):  # a star: radii alternate between 0.15 and 0.1, angles increase
            a = 2 * math.pi * i / n
            r = 0.15 if i % 2 == 0 else 0.1
            pts.append(f"[{r * math.cos(a):.9f}, {r * math.sin(a):.9f}]")
        return _demo(root).replace(
            'shape = "rectangle"\nsize = [0.372, 0.252]',
            f'shape = "polygon"\nvertices = [{", ".join(pts)}]',
        )
    if case == "positions":
        side = math.ceil(math.sqrt(n))
        pts = []
        for i in range(n):
            r, c = divmod(i, side)
            jx, jy = 1e-4 * ((i * 7919) % 11 - 5), 1e-4 * ((i * 104729) % 11 - 5)
            pts.append(f"[{0.1 * c + jx:.6f}, {0.1 * r + jy:.6f}]")
        mid = 0.1 * (side - 1) / 2
        return (
            f"[array]\npositions = [{', '.join(pts)}]\n"
            f"[[object]]\nsize = [0.3, 0.2]\npose = [{mid}, {mid}, 0.0]\n"
            f"target = [{mid + 0.05}, {mid}, 0.0]\n"
        )
    if case in ("faults", "faults_run"):
        tables = []
        for i in range(n):  # windows of 0.1 ms spread over the 0.2 s run
            t0 = 0.2 * i / n
            tables.append(
                f'[[faults]]\nkind = "drop"\np = 0.5\nlinks = "all"\n'
                f"start = {t0:.7f}\nend = {t0 + 1e-4:.7f}\n"
            )
        return _demo(root) + "\n" + "\n".join(tables)
    raise SystemExit(f"unknown case {case!r}")


def child(case: str, n: int, root: Path) -> dict:
    sys.path.insert(0, str(root))
    from supervisor.scenario import ScenarioError, loads_scenario

    text = scenario_text(case, n, root)
    t0 = time.perf_counter()
    problems = 0
    try:
        sc = loads_scenario(text, name=f"{case}_{n}")
    except ScenarioError as exc:
        sc, problems = None, len(exc.problems)
    out = {"case": case, "n": n, "validate_s": time.perf_counter() - t0, "problems": problems}
    if case == "faults_run" and sc is not None:
        from supervisor import orchestrator

        t1 = time.perf_counter()
        res = orchestrator.run(sc, progress=False)
        out["run_s"] = time.perf_counter() - t1
        out["dropped"] = res.network.get("dropped")
    out["peak_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def measure(case: str, n: int, root: Path, timeout: float) -> dict:
    cmd = [sys.executable, __file__, "--case", case, "--size", str(n), "--root", str(root)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"case": case, "n": n, "timeout": timeout}
    try:
        return json.loads(p.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"case": case, "n": n, "error": (p.stderr.strip().splitlines() or ["?"])[-1]}


def fmt(r: dict) -> str:
    if "timeout" in r:
        return f"{r['case']:<11} {r['n']:>8}   > {r['timeout']:.0f} s"
    if "error" in r:
        return f"{r['case']:<11} {r['n']:>8}   error: {r['error'][:80]}"
    s = f"{r['case']:<11} {r['n']:>8} {r['validate_s']:>9.3f} s {r['peak_mib']:>8.0f} MiB"
    s += f"  problems {r['problems']}"
    if "run_s" in r:
        s += f"  run {r['run_s']:.2f} s (dropped {r['dropped']})"
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", help="(internal) one case")
    ap.add_argument("--size", type=int, help="(internal) its size")
    ap.add_argument("--root", help="(internal) the checkout to import")
    ap.add_argument("--cases", help="comma-separated subset of " + ",".join(SIZES))
    ap.add_argument("--base", metavar="REV", help="also measure commit REV, alternating")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per point (60)")
    ap.add_argument("--json", help="also write the results to this JSON file")
    args = ap.parse_args()
    if args.case:
        print(json.dumps(child(args.case, args.size, Path(args.root))))
        return
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from run_bench import base_checkout

    cases = args.cases.split(",") if args.cases else list(SIZES)
    print(f"{'case':<11} {'size':>8} {'validate':>11} {'peak':>12}")
    results = []
    with contextlib.ExitStack() as stack:
        base = stack.enter_context(base_checkout(args.base)) if args.base else None
        for case in cases:
            for n in SIZES[case]:
                if base is not None:
                    b = measure(case, n, base[0], args.timeout)
                    print(fmt(b) + f"  [base {base[1][:7]}]", flush=True)
                    results.append({**b, "commit": base[1]})
                r = measure(case, n, ROOT, args.timeout)
                print(fmt(r) + ("  [this]" if base is not None else ""), flush=True)
                results.append(r)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
