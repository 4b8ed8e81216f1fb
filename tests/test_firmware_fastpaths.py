"""Shortcuts of the built-in firmware's hot paths against the plain computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cellnet.messages import LocResult, LocResultAck, LocResults, LocResultsAck
from firmware.pi import FixedPI
from firmware.relay import INFLIGHT_MAX, RESULTS_MAX, ResultRelay
from plant.motor import MotorParams

P = MotorParams()


@pytest.mark.parametrize(("kp", "ki"), [(0.0, 0.0), (1.0, 10.0), (2.0, 56.0), (5.0, 0.0)])
@pytest.mark.parametrize("anti_windup", [True, False])
@pytest.mark.parametrize("negative", [False, True])
def test_idle_wheel_shortcut_is_the_pi_update(kp, ki, anti_windup, negative):
    """on_tick skips FixedPI.update(0, 0) when the integrator is 0 and not saturated: the
    update must return duty 0 and leave the state as it was (what the shortcut assumes),
    on the fast path and off it (anti-windup off, negative gains)."""
    pi = FixedPI(kp, ki, 0.01, P.counts_per_metre, anti_windup=anti_windup)
    if negative:
        pi.kp_q, pi.ki_q = -pi.kp_q - 1, -pi.ki_q
    for _ in range(3):
        assert pi.update(0, 0) == 0
        assert pi.integrator == 0 and pi.saturated is False
        assert pi.update_reference(0, 0) == 0
        assert pi.integrator == 0 and pi.saturated is False


class _Ctx:
    """A CellContext stand-in whose transmit queue refuses the sends listed in ``refuse``
    (by call number) and reports a frame waiting for the line at the ``tx_pending`` calls
    listed in ``busy``."""

    def __init__(self, refuse=(), busy=()):
        self.endpoint = None
        self.sent = []
        self.calls = 0
        self.refuse = set(refuse)
        self.level_calls = 0
        self.busy = set(busy)

    def send(self, port, msg):
        self.calls += 1
        if self.calls in self.refuse:
            return False
        self.sent.append((port, msg))
        return True

    def tx_pending(self, port):
        self.level_calls += 1
        return 1 if self.level_calls in self.busy else 0


def _send_due(relay: ResultRelay, ctx, now, parent):
    """The firmware's I/O loop around the sans-io relay (BuiltinFirmware._send_results)."""
    while relay.due(now):
        if ctx.tx_pending(parent):
            relay.hold()
            return
        out = relay.take(now)
        if not ctx.send(parent, out.message):
            relay.rejected(out)
            return
        relay.accepted(out, now)


def _cells_of(msg):
    return [msg.cell] if type(msg) is LocResult else [c for c, _, _ in msg.results]


class _ScanRelay:
    """The relay's specification as a plain scan (no heap): due entries are taken in order
    of (due time, order of scheduling) and sent up to RESULTS_MAX to a LocResults frame
    (consecutive entries of one epoch; an entry with none to share its frame goes alone as
    a LocResult) until a frame is refused or one waits for the line; a sent entry is due
    again after its interval, which doubles up to the cap."""

    def __init__(self, base, cap):
        self.base, self.cap = base, cap
        self.pending = {}
        self.order = 0
        self.forwarded = 0
        self.seq = 0
        self.inflight = {}  # seq -> [(cell, key)], the last INFLIGHT_MAX batches
        self.rto, self.srtt, self.rttvar = base, None, 0.0

    def submit(self, cell, coord, heading, epoch, now):
        cur = self.pending.get(cell)
        if cur is not None and cur[0] == (coord, heading, epoch):
            return
        self.order += 1
        # key, due, interval, order, last send time, sends
        self.pending[cell] = [(coord, heading, epoch), now, None, self.order, None, 0]

    def ack(self, cell, coord, heading, epoch, now):
        cur = self.pending.get(cell)
        if cur is not None and cur[0] == (coord, heading, epoch):
            if cur[5] == 1:  # RFC 6298 estimator, Karn's rule
                r = now - cur[4]
                if self.srtt is None:
                    self.srtt, self.rttvar = r, r / 2
                else:
                    self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - r)
                    self.srtt = 0.875 * self.srtt + 0.125 * r
                self.rto = min(self.cap, max(self.base, 2 * self.srtt, self.srtt + 4 * self.rttvar))
            del self.pending[cell]

    def ack_batch(self, seq, now):
        for cell, key in self.inflight.pop(seq, ()):
            self.ack(cell, *key, now)

    def poll(self, ctx, now, parent):
        due = [
            c
            for _, _, c in sorted((e[1], e[3], c) for c, e in self.pending.items())
            if self.pending[c][1] <= now
        ]
        i = 0
        while i < len(due):
            if ctx.tx_pending(parent):  # a frame waits for the line: hold everything
                return
            coord, heading, epoch = self.pending[due[i]][0]
            group = [due[i]]
            for c in due[i + 1 :]:
                if len(group) == RESULTS_MAX or self.pending[c][0][2] != epoch:
                    break
                group.append(c)
            if len(group) == 1:
                msg = LocResult(due[i], coord, heading, epoch)
            else:
                entries = tuple((c, *self.pending[c][0][:2]) for c in group)
                msg = LocResults(self.seq + 1, epoch, entries)
            if not ctx.send(parent, msg):
                return
            if type(msg) is LocResults:
                self.seq += 1
                self.inflight[self.seq] = [(c, self.pending[c][0]) for c in group]
                while len(self.inflight) > INFLIGHT_MAX:
                    del self.inflight[min(self.inflight)]
            for c in group:
                e = self.pending[c]
                self.forwarded += 1
                if e[5]:  # a retransmission backs the timer off to its interval
                    iv = e[2]
                    self.rto = max(self.rto, iv)
                else:
                    iv = self.rto
                e[1] = now + iv
                e[2] = min(self.cap, 2.0 * iv)
                e[4] = now
                e[5] += 1
                self.order += 1
                e[3] = self.order
            i += len(group)

    def next_due(self):
        return min((e[1] for e in self.pending.values()), default=math.inf)


def test_result_relay_heap_matches_a_plain_scan():
    """Random submit / ack / poll sequences with a transmit queue that sometimes refuses
    and sometimes has a frame waiting, and two epochs: the heap-indexed relay sends
    exactly the frames the plain scan of its specification sends, in the same order, and
    agrees on every entry's due time and on next_due()."""
    rng = np.random.default_rng(11)
    batched = 0
    for trial in range(40):
        refuse = set(rng.choice(np.arange(1, 400), size=40, replace=False).tolist())
        busy = set(rng.choice(np.arange(1, 400), size=60, replace=False).tolist())
        a = ResultRelay(0.05, 0.8)
        b = _ScanRelay(0.05, 0.8)
        ca, cb = _Ctx(refuse, busy), _Ctx(refuse, busy)
        now = 0.0
        for _ in range(300):
            now += float(rng.choice([0.0, 0.01, 0.03, 0.2]))
            op = rng.integers(0, 5)
            cell = int(rng.integers(0, 24))
            args = (cell, (cell, int(rng.integers(-3, 3))), int(rng.integers(0, 4)))
            epoch = 1 if rng.random() < 0.85 else 2
            if op <= 1:
                a.submit(*args, epoch, now)
                b.submit(*args, epoch, now)
            elif op == 2:
                a.receive_ack(LocResultAck(*args, epoch), now)
                b.ack(*args, epoch, now)
            elif op == 3:
                seq = int(rng.integers(max(0, b.seq - 80), b.seq + 2))  # some forgotten
                a.receive_results_ack(LocResultsAck(seq), now)
                b.ack_batch(seq, now)
            else:
                _send_due(a, ca, now, parent=2)
                b.poll(cb, now, parent=2)
            assert a.next_due() == b.next_due()
            assert a.rto == pytest.approx(b.rto, rel=1e-12) and a.srtt == pytest.approx(b.srtt)
            assert {c: (e.result, e.due, e.sends) for c, e in a.pending.items()} == {
                c: (e[0], e[1], e[5]) for c, e in b.pending.items()
            }
        assert ca.sent == cb.sent and a.forwarded == b.forwarded, trial
        assert ca.calls == cb.calls and a.refused == len(refuse & set(range(1, ca.calls + 1)))
        assert a.batches == len(ca.sent) and ca.level_calls == cb.level_calls
        assert a.held == len(busy & set(range(1, ca.level_calls + 1)))
        batched += sum(type(m) is LocResults and len(m.results) > 2 for _, m in ca.sent)
    assert batched > 50  # the batching path was exercised


def test_result_relay_keeps_refused_entries_due():
    """A frame refused by a full queue is neither counted as forwarded nor backed off: its
    entries are due at the next poll with their intervals unchanged."""
    r = ResultRelay(0.05, 0.8)
    r.submit(3, (0, 3), 1, 1, 1.0)
    r.submit(4, (0, 4), 2, 1, 1.0)
    ctx = _Ctx(refuse={1})
    _send_due(r, ctx, 1.0, parent=0)
    assert ctx.sent == [] and r.forwarded == 0 and r.refused == 1
    assert r.next_due() == 1.0 and r.pending[3].sends == 0  # not sent, not backed off
    _send_due(r, ctx, 1.01, parent=0)
    ((port, msg),) = ctx.sent
    assert port == 0 and r.forwarded == 2 and r.batches == 1
    assert msg == LocResults(1, 1, ((3, (0, 3), 1), (4, (0, 4), 2)))  # the first batch
    assert r.next_due() == pytest.approx(1.06) and r.pending[3].interval == 0.1
    r.receive_results_ack(LocResultsAck(1), 1.03)
    assert r.pending == {} and r.next_due() == math.inf
    r.submit(5, (1, 0), 3, 1, 2.0)  # alone: the plain result, acknowledged as such
    _send_due(r, ctx, 2.0, parent=1)
    assert ctx.sent[-1] == (1, LocResult(5, (1, 0), 3, 1))
    r.receive_ack(LocResultAck(5, (1, 0), 2, 1), 2.01)  # another result's ack: no effect
    assert 5 in r.pending
    r.receive_ack(LocResultAck(5, (1, 0), 3, 1), 2.02)
    assert r.pending == {} and r.done[5] == ((1, 0), 3, 1)


def test_result_relay_acknowledges_what_it_receives():
    r = ResultRelay(0.05, 0.8)
    assert r.receive_result(LocResult(9, (2, 3), 1, 4), 0.5) == LocResultAck(9, (2, 3), 1, 4)
    batch = LocResults(77, 4, ((10, (2, 4), 0), (11, (3, 3), 2)))
    assert r.receive_results(batch, 0.5) == LocResultsAck(77)
    assert {c: e.result for c, e in r.pending.items()} == {
        9: ((2, 3), 1, 4),
        10: ((2, 4), 0, 4),
        11: ((3, 3), 2, 4),
    }
    out = r.take(0.5)  # all three, in the order they arrived, in one batch
    assert out.message == LocResults(1, 4, ((9, (2, 3), 1), *batch.results))


def test_result_relay_timeout_adapts_to_a_slow_link():
    """Acks that take 0.15 s (a batch on a slow link) with a 0.05 s base timeout: the
    first results are retransmitted and back the timer off; once a result is acknowledged
    after a single send, the estimator (RFC 6298) sets rto = max(2 srtt, srtt + 4 rttvar);
    from then on results are not retransmitted before their acknowledgement arrives."""
    r = ResultRelay(0.05, 1.0)
    ctx = _Ctx()
    t = 0.0
    in_flight = []  # (ack time, cell)
    retransmitted = []
    for k in range(60):
        t = round(t + 0.01, 10)
        if k % 3 == 0 and k < 45:
            r.submit(k, (0, k), 0, 1, t)
        for when, cell in [x for x in in_flight if x[0] <= t + 1e-12]:
            in_flight.remove((when, cell))
            r.receive_ack(LocResultAck(cell, (0, cell), 0, 1), t)
        before = len(ctx.sent)
        _send_due(r, ctx, t, parent=0)
        for _, msg in ctx.sent[before:]:
            for c in _cells_of(msg):
                if any(c == x[1] for x in in_flight) or c in r.done:
                    retransmitted.append((t, c))
                in_flight.append((round(t + 0.15, 10), c))
    assert r.srtt == pytest.approx(0.15)
    assert r.rto >= 2 * 0.15 - 1e-9
    assert retransmitted and max(t for t, _ in retransmitted) < 0.3  # only at the start


@pytest.mark.parametrize(
    "template",
    [
        {},
        {"spacing": 0.1, "pi_mode": "float", "v_max": None, "params": {"a": [1, {"b": 2}]}},
        {"extra": {"x": 1}, "debounce_ticks": 5, "kp": 0.0},
    ],
)
def test_config_for_a_cell_is_the_replaced_template(template):
    """CellConfig.for_cell (validation of ``cell`` only) is dataclasses.replace: equal
    fields, the same shared params and extra, the same refusal of a bad cell."""
    import dataclasses

    from firmware.api import CellConfig

    base = CellConfig(cell=0, **template)
    for cell in (0, 1, 9999):
        fast, plain = base.for_cell(cell), dataclasses.replace(base, cell=cell)
        assert type(fast) is CellConfig and fast == plain and fast.cell == cell
        assert fast.params is plain.params and fast.extra is plain.extra
        for f in dataclasses.fields(CellConfig):
            assert getattr(fast, f.name) == getattr(plain, f.name), f.name
        with pytest.raises(dataclasses.FrozenInstanceError):
            fast.cell = 3
    assert base.cell == 0
    for bad in (-1, 1.0, "2", None):
        with pytest.raises(ValueError) as plain_err:
            dataclasses.replace(base, cell=bad)
        with pytest.raises(ValueError) as fast_err:
            base.for_cell(bad)
        assert (
            str(fast_err.value) == str(plain_err.value) == f"cell must be an int >= 0, got {bad!r}"
        )
