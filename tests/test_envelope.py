"""The gripper's envelope: one rule for a target in degrees (jog) and in tilt (scenario)."""

from __future__ import annotations

import math

import pytest

from gripperd import compose
from gripperd.control.gripper import TargetError
from gripperd.schema import GripperdConfig
from hal.model.kinematics import tilt_from_polar


def test_both_kinds_of_target_share_the_boundary_and_refuse_nan(
    sim_config: GripperdConfig,
) -> None:
    ctrl = compose.controller(sim_config)
    limit_deg = sim_config.reference.max_alpha_deg
    for alpha_deg in (limit_deg, limit_deg - 1.0, 0.0):  # inside, the boundary included
        ctrl.set_target_deg(1, alpha_deg, 30.0)
        ctrl.set_target_tilt(1, *tilt_from_polar(math.radians(alpha_deg), 0.5))
    for alpha_deg in (limit_deg + 0.01, 80.0):
        with pytest.raises(TargetError, match="outside the envelope"):
            ctrl.set_target_deg(1, alpha_deg, 30.0)
        with pytest.raises(TargetError, match="outside the envelope"):
            ctrl.set_target_tilt(1, *tilt_from_polar(math.radians(alpha_deg), 0.5))
    with pytest.raises(TargetError, match="finite"):
        ctrl.set_target_deg(1, math.nan, 0.0)
    with pytest.raises(TargetError, match="outside the envelope"):
        ctrl.set_target_tilt(1, math.nan, 0.0)  # an unknown tilt is no target
