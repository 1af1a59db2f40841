"""Orchestrator, core runner, scenarios and benchmarks."""
