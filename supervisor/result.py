"""What one emulation run produced: the object the orchestrator fills and the outputs read.

Theory of operation: the orchestrator (full emulation or ideal actuators) records the
plant state at every trace sample and snapshots of every cell's wheel speeds at a slower
rate; when the run ends — at its duration, at its targets, on an object leaving the array or
tipping off, or on Ctrl-C — it hands one :class:`RunResult` to ``supervisor.outputs``, which
writes ``trace.csv``, ``summary.json`` and, on request, the plots and the animation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class RunResult:
    scenario: str  # scenario name (file stem, or "mdms18_closed_loop" for the demo)
    seed: int
    layout: Any  # plant.ArrayLayout
    objects: list[Any]  # plant.RigidObject, in scenario order
    t: np.ndarray  # (T,) sample times, s
    states: np.ndarray  # (T, k, 6): x, y, theta, vx, vy, omega of each object's CM
    n_supports: np.ndarray  # (T, k) int
    wheel_t: np.ndarray  # (S,) times of the wheel-speed snapshots, s
    wheel_v: np.ndarray  # (S, n_cells, 2) wheel surface velocities (world axes), m/s
    sim_time_s: float
    wall_time_s: float
    stop_reason: str  # "duration" | "at_target" | "left_array" | "tipped_off" |
    # "firmware_error" | "interrupted"
    object_status: list[str] = field(default_factory=list)  # per object, plant status
    targets: list[Any] = field(default_factory=list)  # per object: (x, y, theta) or waypoints
    network: dict[str, int] = field(default_factory=dict)  # docs/architecture.md counters
    localisation: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)  # merged into summary.json
    # what the run observed (full emulation): firmware.cell_log.HandlerError records,
    # frames.csv rows (cellnet.FrameLog.rows) and cell_events.csv rows (None: no event log),
    # and the windows the plots mark: [(kind, start, end, cells)] of the faults
    firmware_errors: list[Any] = field(default_factory=list)
    frames: list[tuple] | None = None
    cell_events: list[tuple] | None = None
    fault_windows: list[tuple] = field(default_factory=list)
    # per cell (commands applied, mean age s, max age s) (network.png; None: no command)
    cell_command_age: list[tuple] = field(default_factory=list)
    # [sensing] source = "cells": the estimator's poses, (times (E,), poses (E, k, 3)), for
    # the plot of estimate and truth (supervisor.sensing.plots); None for other sensing
    estimates: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def interrupted(self) -> bool:
        return self.stop_reason == "interrupted"
