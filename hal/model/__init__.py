"""The finger model, defined once and shared by the simulated plant and the controller.

Everything here is in SI units (metres, radians, seconds, newtons); degrees appear only at
the user's edges (configuration, traces, CLI).
"""
