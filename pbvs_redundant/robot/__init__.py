"""The arm: a Pinocchio model with a camera frame, task axes and the single update point.

``model.py`` holds ``Robot`` and ``RobotState``; ``urdf.py`` turns URDF files into models (cached
per content, geometry on demand); ``checks.py`` refuses models that cannot be simulated.
"""

from .model import AXIS_NAMES, Robot, RobotState
from .urdf import BASE_JOINTS, file_digest

__all__ = ["AXIS_NAMES", "BASE_JOINTS", "Robot", "RobotState", "file_digest"]
