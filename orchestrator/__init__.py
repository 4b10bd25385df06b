"""Scenario loading, process launch and supervision, the clock, recording, metrics, figures, the CLI."""
