"""The scenario fuzzer of ``tests/scenario_fuzz.py`` at length: figures for issue 13's note.

Run: ``.venv/bin/python bench/fuzz_bench.py [--n N] [--start SEED]`` (N mutants of each
kind, seeds START..START+N-1; ~N/10 s). Prints, per kind, the mutants tried, how many
validated, how many of those ran, the slowest mutant, the violations of the contract (each with its seed, to
replay with ``scenario_fuzz.mutant(seed, kind)``) and the wall time.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from scenario_fuzz import KINDS, check, mutant


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="mutants of each kind (1000)")
    ap.add_argument("--start", type=int, default=0, help="first seed (0)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")  # a mutant may provoke warnings; the contract is exit codes
    print(f"{'kind':<10} {'tried':>7} {'valid':>7} {'ran':>7} {'violations':>10} {'wall s':>8}")
    total = 0
    for kind in KINDS:
        t0 = time.perf_counter()
        valid = ran = 0
        bad = []
        slowest = (0.0, "")
        for seed in range(args.start, args.start + args.n):
            raw, what = mutant(seed, kind)
            t1 = time.perf_counter()
            got = check(raw, kind)
            slowest = max(slowest, (time.perf_counter() - t1, what))
            valid += got["valid"]
            ran += got["ran"]
            bad += [f"{what}: {v}" for v in got["violations"]]
        total += len(bad)
        wall = time.perf_counter() - t0
        print(
            f"{kind:<10} {args.n:>7} {valid:>7} {ran:>7} {len(bad):>10} {wall:>8.1f}"
            f"  slowest {slowest[0]:.2f} s ({slowest[1]})",
            flush=True,
        )
        for line in bad:
            print("  " + line)
    print(f"violations in all: {total}")


if __name__ == "__main__":
    main()
