"""Orchestration: scenario files, the `swarm` command, launching and benchmarks."""
