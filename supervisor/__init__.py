"""The PC side of mdms: scenarios, the orchestrator, closed-loop control, sensing, analysis,
outputs and the ``mdms`` CLI.

The public names below are re-exported lazily (PEP 562): ``import supervisor`` stays cheap, so
``mdms validate`` never pays for trio, the firmware or matplotlib.
"""

from __future__ import annotations

from supervisor._lazy import lazy_exports

_EXPORTS = {
    "load_scenario": "supervisor.scenario",
    "validate_file": "supervisor.scenario",
    "Scenario": "supervisor.scenario",
    "ScenarioError": "supervisor.scenario",
    "run": "supervisor.orchestrator",
    "run_emulation": "supervisor.orchestrator",
    "RunResult": "supervisor.result",
    "write_outputs": "supervisor.outputs",
    "Controller": "supervisor.controller",
    "Camera": "supervisor.camera",
    "simulate_open_loop": "supervisor.openloop",
    "UserError": "supervisor.errors",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_exports(__name__, _EXPORTS)


def __dir__() -> list[str]:
    return __all__
