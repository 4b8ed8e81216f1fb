"""Duplicate suppression for flooding broadcasts (sans-io).

Rules: the one record of which floods a cell has seen; forwarding is the endpoint's job.

Theory of operation: a flood carries ``(origin, seq)``; every cell forwards the first copy it
sees on all its other ports and drops later copies. :class:`FloodFilter` remembers, per
origin, the last ``window`` sequence numbers it has seen (a set plus a FIFO for eviction), so
memory stays bounded however long the run; a copy of a flood older than ``window`` newer
floods from the same origin would be taken as new (with one broadcast per control period and
a window of 1024 that is minutes of emulated time; floods do not live that long).
"""

from __future__ import annotations

from collections import deque

__all__ = ["FloodFilter"]


class FloodFilter:
    def __init__(self, window: int = 1024) -> None:
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window must be an int >= 1, got {window!r}")
        self.window = window
        self._seen: dict[int, tuple[set[int], deque[int]]] = {}

    def is_new(self, origin: int, seq: int) -> bool:
        """True the first time ``(origin, seq)`` is offered (and remembers it), else False."""
        entry = self._seen.get(origin)
        if entry is None:
            entry = self._seen[origin] = (set(), deque())
        seen, order = entry
        if seq in seen:
            return False
        seen.add(seq)
        order.append(seq)
        if len(order) > self.window:
            seen.discard(order.popleft())
        return True

    def clear(self) -> None:
        self._seen.clear()
