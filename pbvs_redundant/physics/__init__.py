"""Physics engines for the plant: a MuJoCo model of any arm the package loads from a URDF.

``mujoco_model.py`` compiles the Robot's URDF with MuJoCo's importer (``build_mujoco_arm`` ->
``MujocoArm``, with the maps between Pinocchio's and MuJoCo's coordinates); ``plant.py`` steps
it under joint torques (``MujocoPlant``).
"""

from .mujoco_model import MujocoArm, build_mujoco_arm
from .plant import MujocoPlant

__all__ = ["MujocoArm", "MujocoPlant", "build_mujoco_arm"]
