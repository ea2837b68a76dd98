"""pbvs_redundant: passivity-based dynamic visual feedback control of redundant arms.

The layout follows the data: robot -> extended task space -> camera/estimator ->
controller -> simulation -> result; ``load_config`` / ``simulate`` run one experiment
described by a YAML file (``docs/configuration.md``).
"""

from . import compiled  # noqa: F401 - offers the compiled step to control.adapter (optional: numba)
from .camera import PinholeCamera
from .control.estimator import ExactEstimator, ImageEstimator
from .control.extended_space import ExtendedTaskSpace, extended_task_space
from .control.passivity import ControlOutput, PassivityController
from .exceptions import (
    CameraError,
    ConfigError,
    DivergenceError,
    FeatureLossError,
    GainError,
    ModelError,
    NonFiniteError,
    PbvsError,
    ResultError,
    SimulationError,
    SingularityError,
    SingularityWarning,
    StateError,
)
from .experiments.build import build_experiment, simulate
from .experiments.config import dump_config, load_config
from .gains import Gains
from .obstacles import Wall
from .robot import AXIS_NAMES, Robot, RobotState
from .se3 import error_vector, make_pose
from .simulation.continuous import Simulation
from .simulation.result import Result
from .target import CallableMotion, CircleMotion, LineMotion, StaticMotion
from .tasks import CustomObjective, JointLimitObjective, ManipulabilityObjective, PostureObjective, SecondaryObjective
from .version import __version__  # noqa: F401 - the package version, pbvs_redundant.__version__

__all__ = [
    "AXIS_NAMES",
    "CallableMotion",
    "CameraError",
    "CircleMotion",
    "ConfigError",
    "ControlOutput",
    "CustomObjective",
    "DivergenceError",
    "FeatureLossError",
    "ExactEstimator",
    "ExtendedTaskSpace",
    "Gains",
    "GainError",
    "ImageEstimator",
    "JointLimitObjective",
    "LineMotion",
    "ManipulabilityObjective",
    "ModelError",
    "NonFiniteError",
    "PassivityController",
    "PbvsError",
    "PinholeCamera",
    "PostureObjective",
    "Result",
    "ResultError",
    "Robot",
    "RobotState",
    "SecondaryObjective",
    "Simulation",
    "SimulationError",
    "SingularityError",
    "SingularityWarning",
    "StateError",
    "StaticMotion",
    "Wall",
    "build_experiment",
    "dump_config",
    "error_vector",
    "extended_task_space",
    "load_config",
    "make_pose",
    "simulate",
]
