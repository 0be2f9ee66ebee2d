"""Batch simulation: scenarios on the simulated gripper, traces, metrics and plots."""
