"""Arm control shared by both cells: differential IK on the arm alone, tracking the TCP frame."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator,
    DifferentialInverseKinematicsParameters,
)

from drake_grasp.core.station import ARM_LOWER, ARM_UPPER, ARM_VELOCITY_LIMITS, make_arm_control_plant


def make_diff_ik(time_step: float, q_nominal, control_plant=None, lower=ARM_LOWER, upper=ARM_UPPER,
                 velocity_limits=ARM_VELOCITY_LIMITS) -> tuple[DifferentialInverseKinematicsIntegrator, object]:
    """Differential IK on the arm alone, tracking the TCP frame; returns (system, control plant).
    Default: the Niryo One; pass another arm's control plant (with a 'tcp' frame) and limits."""
    control_plant = control_plant or make_arm_control_plant()
    params = DifferentialInverseKinematicsParameters(6, 6)
    params.set_time_step(time_step)
    margin = 0.02
    params.set_joint_position_limits((np.asarray(lower) + margin, np.asarray(upper) - margin))
    params.set_joint_velocity_limits((-np.asarray(velocity_limits), np.asarray(velocity_limits)))
    params.set_end_effector_angular_speed_limit(2.5)
    params.set_end_effector_translational_velocity_limits([-0.5] * 3, [0.5] * 3)
    params.set_nominal_joint_position(np.asarray(q_nominal, dtype=float))
    ik = DifferentialInverseKinematicsIntegrator(
        control_plant, control_plant.GetFrameByName("tcp"), time_step, params
    )
    return ik, control_plant
