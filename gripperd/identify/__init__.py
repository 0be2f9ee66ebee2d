"""Identification of the finger plant from a recording of an open-loop excitation.

``recording`` reads a recording (the columns of ``gripperd.protocol.record_format``),
``model`` replays it through the simulated gripper's own plant (``hal.sim.plant``) and
LVDT geometry, ``fit`` fits per finger the stiffness, the damping, the coil gains and the
lag by bounded least squares (scipy, the ``identify`` extra) and searches the dead time,
``report`` prints the figures and writes the configuration fragment, the JSON and the
plot.  ``gripperd identify`` (``gripperd.commands.identify``) runs them; docs/identify.md.
"""
