"""Stable, named random streams.

Rules: every random number of an emulation comes from a stream made here.

Theory of operation: every random decision in an emulation (a link direction's fault draws,
the camera's noise, ...) comes from its own ``numpy.random.Generator``, obtained as
``rng(seed, name)``. The stream is a PCG64 generator seeded by a ``SeedSequence`` whose
entropy is the scenario seed and whose spawn key is the SHA-256 digest of ``name`` (as eight
32-bit words). Because the key is a cryptographic hash of the name — not Python's
``hash()``, which is salted per process by ``PYTHONHASHSEED`` — the same (seed, name) gives
the same stream in every process, and adding a new named stream (a link, a fault) does not
shift any other stream. Names in use: ``"link:R,C:P"`` (direction leaving cell (R, C)
through its own port P), ``"gateway:down"``, ``"gateway:up"``, ``"fault:I:<link name>"``
(fault number I on that link direction), ``"camera"``, ...
"""

from __future__ import annotations

import hashlib
import numbers

import numpy as np

__all__ = ["rng"]


def _name_key(name: str) -> tuple[int, ...]:
    digest = hashlib.sha256(name.encode("utf-8")).digest()
    return tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 32, 4))


def rng(seed: int, name: str) -> np.random.Generator:
    """The random stream called ``name`` under scenario seed ``seed`` (int >= 0)."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    if int(seed) < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty str, got {name!r}")
    ss = np.random.SeedSequence(entropy=int(seed), spawn_key=_name_key(name))
    return np.random.Generator(np.random.PCG64(ss))
