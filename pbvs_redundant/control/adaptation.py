"""Passivity-based adaptation of the model's inertial parameters (beyond the paper).

The model part of (23), M q_d_ddot + C(q, q_dot) q_d_dot + N, is linear in the standard
inertial parameters theta (10 per joint body: m, m c, the rotational inertia about the joint
origin): it equals Y(q, q_dot, q_d_dot, q_d_ddot) theta (``Robot.mixed_regressor``, with the
Christoffel C the proof uses). With the adapted bodies' parameters estimated, the law uses

    M q_d_ddot + C q_d_dot + N + Y_a (theta_hat - theta_model)          (Y_a: their columns)

and the estimate moves by the gradient law theta_hat_dot = -Gamma Y_a^T (q_dot - q_d_dot).
The plant M_p s_dot + C_p s = Y_a theta_tilde + (the rest of (24)) (s = q_dot - q_d_dot,
theta_tilde = theta_hat - theta_true, the other bodies exact) then makes

    V_a = V(27, kinetic term with the plant's M) + 1/2 theta_tilde^T Gamma^-1 theta_tilde

satisfy V_a_dot = -nu^T K nu + supply exactly: the s^T Y_a theta_tilde of the kinetic term
cancels theta_tilde^T Gamma^-1 theta_hat_dot.

Projection: after each update every adapted body keeps a mass >= 0 and the diagonal of its
rotational inertia >= 0 (``project``: clipping, the Gamma^-1-weighted projection onto that
box for a diagonal Gamma). The box holds theta_true, and a projection onto a convex set that
holds theta_true is non-expansive towards it, |P(x) - theta_true|_{Gamma^-1} <=
|x - theta_true|_{Gamma^-1}: the parameter term can only drop where the projection acts.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import GainError, ModelError

__all__ = [
    "ADAPTED_LINKS",
    "DYNAMIC_PARAMETERS",
    "PARAMETERS_PER_BODY",
    "ParameterAdaptation",
    "default_gain_weights",
]

#: ``toDynamicParameters`` order of one body's parameters.
DYNAMIC_PARAMETERS = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")
PARAMETERS_PER_BODY = len(DYNAMIC_PARAMETERS)
MASS = DYNAMIC_PARAMETERS.index("m")
FIRST_MOMENTS = [DYNAMIC_PARAMETERS.index(k) for k in ("mc_x", "mc_y", "mc_z")]
INERTIA_DIAGONAL = [DYNAMIC_PARAMETERS.index(k) for k in ("I_xx", "I_yy", "I_zz")]
INERTIA_PRODUCTS = [DYNAMIC_PARAMETERS.index(k) for k in ("I_xy", "I_xz", "I_yz")]
#: ``adaptation.links`` words: the body that carries the camera (and a tool or payload), or all.
ADAPTED_LINKS = ("payload", "all")
#: The length scale of the default gain's weights [m] (links of the shipped arms: 0.1-0.5 m).
LEVER = 0.1


def default_gain_weights() -> np.ndarray:
    """Gamma's weights (10,) per body: 1 on the mass [kg], LEVER on the first moments [kg m],
    LEVER^2 on the inertias [kg m^2].

    A choice checked by measurement (configs/sweep_adaptive.yaml), not a units argument: the
    rate of theta_i is Gamma_i (Y^T s)_i with Y_i in torque / [theta_i], so equal relative
    rates would need Gamma_i ~ [theta_i]^2, i.e. weights (1, LEVER^2, LEVER^4). These weights
    adapt the first moments and inertias faster than that, which the payload and mass-error
    runs converge with; the other choice is not measured."""
    weights = np.empty(PARAMETERS_PER_BODY)
    weights[MASS] = 1.0
    weights[FIRST_MOMENTS] = LEVER
    weights[INERTIA_DIAGONAL] = LEVER**2
    weights[INERTIA_PRODUCTS] = LEVER**2
    return weights


class ParameterAdaptation:
    """theta_hat of the adapted bodies, its rate, projection and storage.

    Args:
        robot: The controller's arm; its model's parameters are theta_model and the start of
            theta_hat.
        joints: Indices (in ``robot.model``) of the joints whose bodies are adapted.
        gain: Gamma: a positive number (times ``default_gain_weights`` per body) or one positive
            number per adapted parameter (10 per body).

    Attributes:
        estimate: theta_hat (p,), set by the simulation before each evaluation of the law.
        rate: theta_hat_dot (p,) of the last evaluation.
        projections: How many updates the projection changed.
    """

    def __init__(self, robot, joints, gain):
        joints = [int(j) for j in joints]
        if not joints or any(not 1 <= j < robot.model.njoints for j in joints):
            raise ModelError(f"adapted joints must be joint indices 1..{robot.model.njoints - 1}, got {joints}")
        self.robot = robot
        self.joints = joints
        self.names = [robot.model.names[j] for j in joints]
        self.columns = np.concatenate(
            [np.arange(PARAMETERS_PER_BODY * (j - 1), PARAMETERS_PER_BODY * j) for j in joints]
        )
        self.p = len(self.columns)
        gain = np.asarray(gain, dtype=float).reshape(-1)
        if gain.size == 1:
            gain = gain[0] * np.tile(default_gain_weights(), len(joints))
        if gain.shape != (self.p,) or not np.all(np.isfinite(gain)) or np.any(gain <= 0):
            raise GainError(
                f"the adaptation gain Gamma must be a positive number or {self.p} positive numbers "
                f"(10 per adapted body), got {np.asarray(gain).tolist()}"
            )
        self.gain = gain
        self.nominal = robot.dynamic_parameters()[self.columns]
        lower = np.full(self.p, -np.inf)
        for i in range(len(joints)):
            lower[PARAMETERS_PER_BODY * i + MASS] = 0.0
            lower[[PARAMETERS_PER_BODY * i + k for k in INERTIA_DIAGONAL]] = 0.0
        #: The box the projection keeps theta_hat in: mass and the inertia diagonal >= 0.
        self.lower = lower
        self.reset()

    def reset(self) -> None:
        """Start from the model's parameters."""
        self.estimate = self.nominal.copy()
        self.rate = np.zeros(self.p)
        self.projections = 0

    def regressor(self, q, dq, qd_dot, qd_ddot) -> np.ndarray:
        """Y_a (n, p): the adapted columns of Y(q, dq, qd_dot, qd_ddot)."""
        return self.robot.mixed_regressor(q, dq, qd_dot, qd_ddot)[:, self.columns]

    def torque_and_rate(self, q, dq, qd_dot, qd_ddot, s) -> np.ndarray:
        """The torque correction Y_a (theta_hat - theta_model) (n,), keeping theta_hat_dot =
        -Gamma Y_a^T s in ``rate`` (s = q_dot - q_d_dot)."""
        Y = self.regressor(q, dq, qd_dot, qd_ddot)
        self.rate = -self.gain * (Y.T @ s)
        return Y @ (self.estimate - self.nominal)

    def project(self, theta: np.ndarray) -> np.ndarray:
        """theta with every adapted body's mass and inertia diagonal clipped at 0 (counted)."""
        clipped = np.maximum(theta, self.lower)
        if np.any(clipped != theta):
            self.projections += 1
        return clipped

    def storage(self, theta: np.ndarray, theta_true: np.ndarray) -> float:
        """1/2 theta_tilde^T Gamma^-1 theta_tilde [J]."""
        error = theta - theta_true
        return 0.5 * float(error @ (error / self.gain))
