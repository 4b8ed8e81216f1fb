"""Atomic file writes: a file is either the old one or the complete new one, never half-written.

Theory of operation: the new content goes to a temporary file created (``mkstemp``) in the
*same directory* as the destination, so the final step is a rename within one file system.
The temporary file is flushed and ``fsync``-ed, then :func:`os.replace` moves it over the
destination — atomic on POSIX and on Windows — and the directory is ``fsync``-ed so the
rename itself survives a crash. If anything fails before the rename (an exception, a
``KeyboardInterrupt``, a full disk) the temporary file is removed and the destination is
untouched. Temporary names start with ``.`` and end in ``.tmp`` plus the destination's
suffix (``.overhead.png.k3j2.tmp.png``), so tools that pick the format from the file name
(matplotlib's ``savefig``, ``PillowWriter``, ffmpeg) still work on the temporary path.

Everyone who writes output files (trace, summary, plots, animation, analysis maps) uses
:func:`write_bytes` / :func:`write_text`, :func:`atomic_open` for streamed writes, or
:func:`atomic_path` for libraries that insist on writing to a file name themselves.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

__all__ = ["atomic_open", "atomic_path", "fsync_dir", "write_bytes", "write_text"]


def _dest(path: str | os.PathLike) -> Path:
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"path: must be a path, got {type(path).__name__}")
    p = Path(path)
    if p.name in ("", ".", ".."):
        raise ValueError(f"path: must name a file, got {str(path)!r}")
    return p


def fsync_dir(directory: Path) -> None:
    """Make the renames in ``directory`` durable (fsync of the folder itself)."""
    # Not possible on every platform (Windows); the rename is still atomic there.
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _mktemp(dest: Path) -> tuple[int, Path]:
    fd, name = tempfile.mkstemp(
        dir=dest.parent, prefix=f".{dest.name}.", suffix=".tmp" + dest.suffix
    )
    return fd, Path(name)


def _commit(tmp: Path, dest: Path) -> None:
    # mkstemp creates 0600 files; give the result the usual permissions (umask applied).
    umask = os.umask(0)
    os.umask(umask)
    with contextlib.suppress(OSError):
        os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, dest)
    fsync_dir(dest.parent)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on normal exit it replaces ``path`` atomically.

    Whatever is written to the yielded path becomes ``path`` only if the ``with`` block
    finishes without an exception; otherwise the temporary file is deleted."""
    dest = _dest(path)
    fd, tmp = _mktemp(dest)
    os.close(fd)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"nothing was written to the temporary file for {dest}")
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        _commit(tmp, dest)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", encoding: str = "utf-8") -> Iterator[IO]:
    """Open a temporary file for writing (``mode`` "w" or "wb"); commit on normal exit.

    Text mode uses ``encoding`` and ``newline="\\n"`` so the bytes do not depend on the OS."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode: must be 'w' or 'wb', got {mode!r}")
    dest = _dest(path)
    fd, tmp = _mktemp(dest)
    try:
        if mode == "wb":
            f = os.fdopen(fd, "wb")
        else:
            f = os.fdopen(fd, "w", encoding=encoding, newline="\n")
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        _commit(tmp, dest)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ValueError(f"data: must be bytes, got {type(data).__name__}")
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (``\\n`` line endings); returns the path."""
    if not isinstance(text, str):
        raise ValueError(f"text: must be a str, got {type(text).__name__}")
    return write_bytes(path, text.encode(encoding))
