"""Exceptions of pbvs_redundant: every error the package raises derives from PbvsError."""

from __future__ import annotations


class PbvsError(Exception):
    """Base class of every exception raised by pbvs_redundant."""


class ModelError(PbvsError, ValueError):
    """A robot model, frame, joint or task-axis choice that cannot be used."""


class StateError(PbvsError, ValueError):
    """A joint configuration or velocity of the wrong size or with non-finite entries."""


class NonFiniteError(StateError, FloatingPointError):
    """NaN or inf in a controller input (q, dq, the features or g_bar); a simulation that meets
    one stops as diverged."""


class GainError(PbvsError, ValueError):
    """A gain or weight that is not positive definite or has the wrong shape."""


class CameraError(PbvsError, ValueError):
    """Feature points or a camera setup that cannot give a pose estimate."""


class ConfigError(PbvsError, ValueError):
    """An experiment configuration that does not validate (the message names the key path)."""


class ResultError(PbvsError, ValueError):
    """A result folder or file that cannot be read: missing, truncated, corrupt or inconsistent."""


class SimulationError(PbvsError, RuntimeError):
    """A simulation that had to stop; ``result`` holds the recorded prefix when there is one."""

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class DivergenceError(SimulationError):
    """The closed loop blew up: non-finite state or runaway energy."""


class SingularityError(SimulationError):
    """The extended Jacobian became too ill-conditioned to invert safely."""


class FeatureLossError(SimulationError):
    """The camera lost the target: fewer than 4 features for longer than the allowed time."""


class SingularityWarning(UserWarning):
    """The arm came near a singular posture (cond(J_b) above the warning level)."""
