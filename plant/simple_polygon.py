"""Whether a polygon is simple: a sweep line over its edges, ``O(m log m)`` for m vertices.

Rules
-----
- This is the one test of "no two edges of a polygon meet, except neighbours at their
  shared vertex": :class:`plant.Shape` refuses a polygon that fails it, and the scenario
  validation (``mdms validate``: ``object[i].vertices``, ``wall[j].points``) asks it first,
  so both say the same about the same outline.
- Two edges *meet* by the closed-segment test :func:`segments_meet` (orientation tests with
  the tolerance ``eps`` in units of area): a proper crossing, or an end of one on the other.
  Neighbour edges meet only at their shared vertex, unless the outline doubles back there
  (a spike: the second edge runs back along the first), which counts as meeting too.

Theory of operation
-------------------
Shamos and Hoey's sweep (1976). The vertices are visited in lexicographic ``(x, y)``
order — a sweep line tilted infinitesimally, so vertical edges need no special case. An
edge enters the *status* (the edges the line crosses, ordered from below to above) at its
lexicographically smaller end and leaves at its larger one; at a point, entries come
before exits, so edges that only touch there are still neighbours once. Left of the
leftmost point where two non-neighbour edges meet, no two edges of the status cross, so
its order is a true order; those two edges become neighbours in it before the sweep
passes that point. Testing every pair of edges that become neighbours — the new edge with
the ones below and above it on entry, the two around an edge on its exit — therefore finds
a meeting pair if there is one (every test that reports is the exact closed-segment test:
a pair is never reported falsely). The status is a treap (random priorities from a fixed
seed, so the result is reproducible) with parent links, so entry, exit and the neighbour
queries each cost ``O(log m)`` expected.
"""

from __future__ import annotations

import random

import numpy as np

__all__ = ["first_meeting", "segments_meet"]


def _orient(a, b, c) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def segments_meet(p1, p2, q1, q2, eps: float) -> bool:
    """Closed-segment intersection test of ``p1 p2`` and ``q1 q2`` with tolerance ``eps``
    (orientation tests, area units)."""
    d1 = _orient(q1, q2, p1)
    d2 = _orient(q1, q2, p2)
    d3 = _orient(p1, p2, q1)
    d4 = _orient(p1, p2, q2)
    if ((d1 > eps and d2 < -eps) or (d1 < -eps and d2 > eps)) and (
        (d3 > eps and d4 < -eps) or (d3 < -eps and d4 > eps)
    ):
        return True

    def on_seg(a, b, c, d):
        return (
            abs(d) <= eps
            and min(a[0], b[0]) - 1e-15 <= c[0] <= max(a[0], b[0]) + 1e-15
            and min(a[1], b[1]) - 1e-15 <= c[1] <= max(a[1], b[1]) + 1e-15
        )

    return (
        on_seg(q1, q2, p1, d1)
        or on_seg(q1, q2, p2, d2)
        or on_seg(p1, p2, q1, d3)
        or on_seg(p1, p2, q2, d4)
    )


class _Node:
    __slots__ = ("edge", "left", "parent", "prio", "right")

    def __init__(self, edge: int, prio: float) -> None:
        self.edge = edge
        self.prio = prio
        self.left: _Node | None = None
        self.right: _Node | None = None
        self.parent: _Node | None = None


class _Status:
    """The sweep's ordered edges: a treap with parent links (insert by a comparison,
    remove and neighbours by node)."""

    def __init__(self) -> None:
        self.root: _Node | None = None
        self._rand = random.Random(0x5EED).random

    def insert(self, edge: int, below) -> _Node:
        """Insert ``edge``; ``below(edge, other)``: whether it goes below ``other``."""
        node = _Node(edge, self._rand())
        parent, cur = None, self.root
        go_left = False
        while cur is not None:
            parent = cur
            go_left = below(edge, cur.edge)
            cur = cur.left if go_left else cur.right
        node.parent = parent
        if parent is None:
            self.root = node
        elif go_left:
            parent.left = node
        else:
            parent.right = node
        while node.parent is not None and node.parent.prio < node.prio:
            self._rotate_up(node)
        return node

    def remove(self, node: _Node) -> None:
        while node.left is not None or node.right is not None:
            if node.left is None:
                child = node.right
            elif node.right is None or node.left.prio > node.right.prio:
                child = node.left
            else:
                child = node.right
            self._rotate_up(child)
        self._relink(node.parent, node, None)
        node.parent = None

    @staticmethod
    def below_of(node: _Node) -> _Node | None:
        return _Status.next_to(node, "left", "right")

    @staticmethod
    def above_of(node: _Node) -> _Node | None:
        return _Status.next_to(node, "right", "left")

    @staticmethod
    def next_to(node: _Node, near: str, far: str) -> _Node | None:
        """The in-order neighbour of ``node`` on its ``near`` side ("left": below)."""
        n = getattr(node, near)
        if n is not None:
            while getattr(n, far) is not None:
                n = getattr(n, far)
            return n
        while node.parent is not None and getattr(node.parent, near) is node:
            node = node.parent
        return node.parent

    def _rotate_up(self, x: _Node) -> None:
        p = x.parent
        g = p.parent
        if p.left is x:
            p.left = x.right
            if x.right is not None:
                x.right.parent = p
            x.right = p
        else:
            p.right = x.left
            if x.left is not None:
                x.left.parent = p
            x.left = p
        p.parent = x
        x.parent = g
        self._relink(g, p, x)

    def _relink(self, parent: _Node | None, old: _Node, new: _Node | None) -> None:
        """``new`` takes ``old``'s place under ``parent`` (the root if None)."""
        if parent is None:
            self.root = new
        elif parent.left is old:
            parent.left = new
        else:
            parent.right = new


def first_meeting(vertices, eps: float) -> tuple[int, int] | None:
    """A pair ``(i, j)``, ``i < j``, of edges of the closed polygon ``vertices`` ``(m, 2)``
    that meet (:func:`segments_meet`; edge ``k`` joins vertex ``k`` to vertex ``k + 1 mod
    m``; neighbours only where the outline doubles back), or None if the polygon is simple.
    ``O(m log m)``. The polygon has no zero-length edge (``plant.Shape`` and the scenario
    rules refuse repeated consecutive vertices before they ask)."""
    v = np.asarray(vertices, dtype=float).reshape(-1, 2)
    m = len(v)
    e = np.roll(v, -1, axis=0) - v
    en = np.roll(e, -1, axis=0)  # the next edge
    cross = e[:, 0] * en[:, 1] - e[:, 1] * en[:, 0]
    back = np.flatnonzero((np.abs(cross) <= eps) & ((e * en).sum(axis=1) < 0.0))
    if back.size:  # a spike: edge k + 1 runs back along edge k
        k = int(back[0])
        return tuple(sorted((k, (k + 1) % m)))
    if m < 4:
        return None  # every pair of a triangle's edges are neighbours
    pts = [(float(x), float(y)) for x, y in v]
    lo: list[tuple[float, float]] = []
    hi: list[tuple[float, float]] = []
    for k in range(m):
        a, b = pts[k], pts[(k + 1) % m]
        lo.append(min(a, b))
        hi.append(max(a, b))

    def below(s: int, t: int) -> bool:
        o = _orient(lo[t], hi[t], lo[s])
        if o == 0.0:  # s starts on t's line: the one turning below goes below
            o = _orient(lo[t], hi[t], hi[s])
        return o < 0.0 if o != 0.0 else s < t

    def meeting(a: _Node | None, b: _Node | None) -> tuple[int, int] | None:
        if a is None or b is None:
            return None
        i, j = sorted((a.edge, b.edge))
        if j - i in (1, m - 1):
            return None  # neighbours share their vertex
        if segments_meet(pts[i], pts[(i + 1) % m], pts[j], pts[(j + 1) % m], eps):
            return i, j
        return None

    events = sorted(
        [(lo[k], 0, k) for k in range(m)] + [(hi[k], 1, k) for k in range(m)],
    )
    status = _Status()
    nodes: list[_Node | None] = [None] * m
    for _, exit_, k in events:
        if not exit_:
            node = status.insert(k, below)
            nodes[k] = node
            hit = meeting(status.below_of(node), node) or meeting(node, status.above_of(node))
        else:
            node = nodes[k]
            hit = meeting(status.below_of(node), status.above_of(node))
            status.remove(node)
        if hit is not None:
            return hit
    return None
