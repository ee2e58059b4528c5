"""The old home of the hand kinematics, kept for the old import path: see ``hands.kinematics``."""

from .hands.kinematics import (  # noqa: F401
    FingerJacobians,
    HandKinematics,
    IkError,
    contact_jacobian_derivative,
    finger_position_indices,
    manipulability,
    set_finger_positions,
)
