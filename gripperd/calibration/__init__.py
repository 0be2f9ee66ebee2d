"""Commissioning a gripper: the calibration file and the analyses of ``gripperctl
calibrate`` (docs/commissioning.md)."""
