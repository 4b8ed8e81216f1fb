"""Shortcuts of the built-in firmware's hot paths against the plain computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cellnet.messages import Report, ReportKind
from firmware.builtin import ResultRelay
from firmware.pi import FixedPI
from plant.motor import MotorParams

P = MotorParams()


@pytest.mark.parametrize(("kp", "ki"), [(0.0, 0.0), (1.0, 10.0), (2.0, 56.0), (5.0, 0.0)])
def test_idle_wheel_shortcut_is_the_pi_update(kp, ki):
    """on_tick skips FixedPI.update(0, 0) when the integrator is 0 and not saturated: the
    update must return duty 0 and leave the state as it was (what the shortcut assumes)."""
    pi = FixedPI(kp, ki, 0.01, P.counts_per_metre)
    assert pi._fast
    for _ in range(3):
        assert pi.update(0, 0) == 0
        assert pi.integrator == 0 and pi.saturated is False
        assert pi.update_reference(0, 0) == 0


class _Ctx:
    """A CellContext stand-in whose transmit queue refuses the sends listed in ``refuse``
    (by call number)."""

    def __init__(self, refuse=()):
        self.endpoint = None
        self.sent = []
        self.calls = 0
        self.refuse = set(refuse)

    def send(self, port, msg):
        self.calls += 1
        if self.calls in self.refuse:
            return False
        self.sent.append((port, msg))
        return True


class _ScanRelay:
    """The relay's specification as a plain scan (no heap): due entries are sent in order
    of (due time, order of scheduling) until a send is refused; a sent entry is due again
    after its interval, which doubles up to the cap."""

    def __init__(self, base, cap):
        self.base, self.cap = base, cap
        self.pending = {}
        self.order = 0
        self.forwarded = 0

    def submit(self, msg, now):
        cur = self.pending.get(msg.cell)
        if cur is not None and ResultRelay.key(cur[0]) == ResultRelay.key(msg):
            return
        self.order += 1
        self.pending[msg.cell] = [msg, now, self.base, self.order]

    def ack(self, msg):
        cur = self.pending.get(msg.cell)
        if cur is not None and ResultRelay.key(cur[0]) == ResultRelay.key(msg):
            del self.pending[msg.cell]

    def poll(self, ctx, now, fallback):
        due = sorted((e[1], e[3], c) for c, e in self.pending.items() if e[1] <= now)
        for _, _, c in due:
            e = self.pending[c]
            if not ctx.send(fallback, e[0]):
                return
            self.forwarded += 1
            e[1] = now + e[2]
            e[2] = min(self.cap, 2.0 * e[2])
            self.order += 1
            e[3] = self.order

    def next_due(self):
        return min((e[1] for e in self.pending.values()), default=math.inf)


def test_result_relay_heap_matches_a_plain_scan():
    """Random submit / ack / poll sequences with a transmit queue that sometimes refuses:
    the heap-indexed relay sends exactly what the plain scan of its specification sends, in
    the same order, and agrees on every entry's due time and on next_due()."""
    rng = np.random.default_rng(11)
    for trial in range(40):
        refuse = set(rng.choice(np.arange(1, 400), size=40, replace=False).tolist())
        a = ResultRelay(0.05, 0.8)
        b = _ScanRelay(0.05, 0.8)
        ca, cb = _Ctx(refuse), _Ctx(refuse)
        now = 0.0
        for _ in range(300):
            now += float(rng.choice([0.0, 0.01, 0.03, 0.2]))
            op = rng.integers(0, 3)
            cell = int(rng.integers(0, 12))
            msg = Report(
                cell, ReportKind.LOCALISATION, False, (cell, int(rng.integers(0, 2))), 0, (1, 0)
            )
            if op == 0:
                a.submit(msg, now)
                b.submit(msg, now)
            elif op == 1:
                a.ack(msg)
                b.ack(msg)
            else:
                a.poll(ca, now, fallback=2)
                b.poll(cb, now, fallback=2)
            assert a.next_due() == b.next_due()
            assert {c: e[:3] for c, e in a.pending.items()} == {
                c: e[:3] for c, e in b.pending.items()
            }
        assert ca.sent == cb.sent and a.forwarded == b.forwarded, trial
        assert ca.calls == cb.calls and a.refused == len(refuse & set(range(1, ca.calls + 1)))


def test_result_relay_keeps_refused_entries_due():
    """A send refused by a full queue is neither counted as forwarded nor backed off: the
    entry is due at the next poll with its interval unchanged."""
    r = ResultRelay(0.05, 0.8)
    msg = Report(3, ReportKind.LOCALISATION, False, (0, 3), 0, (1, 0))
    r.submit(msg, 1.0)
    ctx = _Ctx(refuse={1})
    r.poll(ctx, 1.0, fallback=0)
    assert ctx.sent == [] and r.forwarded == 0 and r.refused == 1
    assert r.next_due() == 1.0 and r.pending[3][2] == 0.05
    r.poll(ctx, 1.01, fallback=0)
    assert ctx.sent == [(0, msg)] and r.forwarded == 1
    assert r.next_due() == pytest.approx(1.06) and r.pending[3][2] == 0.1
