"""Scenarios: timed targets and faults for a run (docs/scenario-format.md)."""
