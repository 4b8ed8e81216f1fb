"""Progress bar for ``mdms run``: tqdm on a terminal, nothing otherwise.

Theory of operation: the orchestrator's world task calls :meth:`Progress.update` with the
simulated time at every chunk it advances. The bar is a ``tqdm`` over simulated seconds,
shown only when stderr is a TTY, ``--quiet`` is off, and the run lasts longer than a moment
(``tqdm``'s ``delay``: nothing is drawn for runs finishing within ``delay`` wall seconds).
Updates are throttled to whole hundredths of a simulated second, so the bar costs nothing
measurable. The bar never touches the emulation's state: determinism is unaffected.
"""

from __future__ import annotations

import sys

__all__ = ["Progress"]


class Progress:
    """A tqdm bar over simulated seconds, or a no-op."""

    def __init__(self, total: float, *, enabled: bool = True, delay: float = 0.5, desc="mdms run"):
        self.total = float(total)
        self._shown = 0.0
        self._bar = None
        if enabled and sys.stderr.isatty():
            try:
                from tqdm import tqdm
            except ImportError:  # pragma: no cover - tqdm is a dependency
                return
            self._bar = tqdm(
                total=round(self.total, 2),
                unit="s",
                unit_scale=False,
                desc=desc,
                delay=delay,
                leave=False,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} sim-s "
                "[{elapsed}<{remaining}, {rate_fmt}]",
            )

    @property
    def active(self) -> bool:
        return self._bar is not None

    def update(self, t: float) -> None:
        if self._bar is None:
            return
        t = min(round(float(t), 2), round(self.total, 2))
        if t > self._shown:
            self._bar.update(t - self._shown)
            self._shown = t

    def set_status(self, text: str) -> None:
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
