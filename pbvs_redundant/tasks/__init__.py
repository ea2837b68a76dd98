"""Secondary objectives H(q) optimised in the null space by (18)."""

from .base import SecondaryObjective
from .custom import CustomObjective
from .joint_limits import JointLimitObjective
from .manipulability import ManipulabilityObjective, manipulability, manipulability_gradient
from .posture import PostureObjective

__all__ = [
    "CustomObjective",
    "JointLimitObjective",
    "ManipulabilityObjective",
    "PostureObjective",
    "SecondaryObjective",
    "manipulability",
    "manipulability_gradient",
]
