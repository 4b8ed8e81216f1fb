"""Ctrl-C stops a run cleanly: a complete trace up to that moment and a summary marked
interrupted — for a KeyboardInterrupt raised inside the run (as trio delivers it) and for a
real SIGINT (caught by the orchestrator's signal receiver and turned into a clean stop)."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import signal
import threading

import numpy as np
import pytest

from supervisor import orchestrator, run_cmd
from supervisor.outputs import write_outputs
from supervisor.scenario import SCENARIO_DIR, load_scenario


def interrupt_at(t_stop: float):
    def hook(t: float) -> None:
        if t >= t_stop:
            raise KeyboardInterrupt

    return hook


def assert_complete_trace(res, t_stop: float, trace_rate: float = 100.0) -> None:
    t = res.t
    assert res.stop_reason == "interrupted" and res.interrupted
    assert t[0] == 0.0
    assert np.all(np.diff(t) > 0)
    assert np.all(np.diff(t) <= 1.0 / trace_rate + 1e-9)  # no gap: every sample is there
    assert t_stop - 1.0 / trace_rate - 1e-9 <= t[-1] <= t_stop + 1e-9  # up to that moment
    assert res.states.shape == (len(t), len(res.objects), 6)
    assert np.all(np.isfinite(res.states))
    assert res.sim_time_s == pytest.approx(t[-1])


def test_keyboard_interrupt_in_an_ideal_run(tmp_path):
    sc = load_scenario(SCENARIO_DIR / "closed_loop_kinematic.toml")
    res = orchestrator.run(sc, progress=False, hook=interrupt_at(1.2345))
    assert_complete_trace(res, 1.2345)
    written = write_outputs(res, tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["stop_reason"] == "interrupted"
    data = written["trace.csv"].read_bytes()
    assert hashlib.sha256(data).hexdigest() == summary["trace_sha256"]
    assert data.count(b"\n") == len(res.t) + 1  # header + one row per sample, no partial row
    assert summary["sim_time_s"] == pytest.approx(res.t[-1])


def test_keyboard_interrupt_in_an_emulated_run():
    sc = load_scenario(None)
    res = orchestrator.run(sc, progress=False, hook=interrupt_at(1.5))
    assert_complete_trace(res, 1.5)
    assert res.network["sent"] > 0  # the counters of the interrupted run are still there
    assert res.localisation["cells_total"] == 18


@pytest.mark.skipif(
    threading.current_thread() is not threading.main_thread(), reason="needs the main thread"
)
def test_sigint_stops_cleanly_at_the_next_step():
    sc = load_scenario(SCENARIO_DIR / "closed_loop_kinematic.toml")
    sent = []

    def hook(t: float) -> None:
        if t >= 0.5 and not sent:
            sent.append(t)
            os.kill(os.getpid(), signal.SIGINT)

    res = orchestrator.run(sc, progress=False, hook=hook)
    assert sent
    assert res.stop_reason == "interrupted"
    # a clean stop at a step boundary shortly after the signal, with the final state sampled
    assert 0.5 <= res.t[-1] <= 0.52
    assert np.all(np.diff(res.t) <= 0.01 + 1e-9)


def test_mdms_run_writes_outputs_and_exits_130_when_interrupted(tmp_path, monkeypatch):
    real_run = orchestrator.run

    def run_and_interrupt(*args, **kw):
        return real_run(*args, hook=interrupt_at(0.3), **kw)

    monkeypatch.setattr(orchestrator, "run", run_and_interrupt)
    args = argparse.Namespace(
        scenario=str(SCENARIO_DIR / "closed_loop_kinematic.toml"),
        out=str(tmp_path / "o"),
        seed=None,
        duration=None,
        realtime=False,
        plot=False,
        animate=False,
        quiet=True,
    )
    assert run_cmd.main(args) == 130
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert (tmp_path / "o" / "trace.csv").read_bytes().startswith(b"t,object,x,y,theta")
