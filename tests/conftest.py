"""Test-session setup: the mdms pytest plugin (supervisor.pytest_plugin).

Once the project is installed with its ``pytest11`` entry point (``mdms =
"supervisor.pytest_plugin"``) pytest loads the plugin itself; until then (a plain checkout)
it is loaded here. Never both: pluggy refuses to register the same module twice.
"""

from importlib.metadata import entry_points

if not any(ep.value == "supervisor.pytest_plugin" for ep in entry_points(group="pytest11")):
    pytest_plugins = ["supervisor.pytest_plugin"]
