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
    def __init__(self):
        self.endpoint = None
        self.sent = []

    def send(self, port, msg):
        self.sent.append((port, msg))
        return True


def _brute_next(relay):
    return min((e[1] for e in relay.pending.values()), default=math.inf)


def test_result_relay_cached_minimum_matches_the_scan():
    """Random submit / ack / poll sequences: next_due() equals the min over pending, and
    poll sends exactly what a full scan would (a reference relay with the cache disabled)."""
    rng = np.random.default_rng(11)
    for trial in range(30):
        a = ResultRelay(0.05, 0.8)
        b = ResultRelay(0.05, 0.8)  # reference: cache invalidated before every call
        ca, cb = _Ctx(), _Ctx()
        now = 0.0
        for _ in range(300):
            now += float(rng.choice([0.0, 0.01, 0.03, 0.2]))
            op = rng.integers(0, 3)
            cell = int(rng.integers(0, 12))
            msg = Report(
                cell, ReportKind.LOCALISATION, False, (cell, int(rng.integers(0, 2))), 0, (1, 0)
            )
            b._next = None
            if op == 0:
                a.submit(msg, now)
                b.submit(msg, now)
            elif op == 1:
                a.ack(msg)
                b.ack(msg)
            else:
                a.poll(ca, now, fallback=2)
                b._next = None
                b.poll(cb, now, fallback=2)
            assert a.next_due() == _brute_next(a)
            assert a.pending == b.pending
        assert ca.sent == cb.sent and a.forwarded == b.forwarded, trial
