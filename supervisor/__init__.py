"""The PC side of mdms: scenarios, the orchestrator, closed-loop control, sensing, analysis, outputs, CLI."""
