"""Build of the optional compiled kernel ``plant._drive`` (plant/drive.py; everything else is
in pyproject.toml).

The kernel is optional: without a C compiler the build skips it (``optional=True``) and
plant/drive.py runs its Python reference, with the same results. It is compiled without
fast-math and without floating-point contraction (no fused multiply-add), so that every
operation rounds as the Python reference's does (the reference's bits on any IEEE-754
machine). The source's SHA-256 is compiled in: plant/drive.py refuses a stale build.
"""

import hashlib
from pathlib import Path

from setuptools import Extension, setup

SOURCE = Path("plant") / "_drive.c"
DIGEST = hashlib.sha256((Path(__file__).parent / SOURCE).read_bytes()).hexdigest()

setup(
    ext_modules=[
        Extension(
            "plant._drive",
            [str(SOURCE)],
            define_macros=[("DRIVE_SOURCE_SHA256", f'"{DIGEST}"')],
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c99"],
            optional=True,
        )
    ]
)
