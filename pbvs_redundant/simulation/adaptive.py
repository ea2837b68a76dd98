"""The parameter estimate theta_hat of an adaptive controller along one run (both loops).

The loops integrate theta_hat with the state: in the continuous mode by the same RK4 stages
as (q, dq) (the controller leaves theta_hat_dot in ``adaptation.rate`` at each evaluation),
in the sampled mode once per control period (theta_hat held, as the torque). After each
update the projection keeps every adapted body physical (control/adaptation.py).

The storage the loops record is then the adaptive one,
V_a = 1/2 s^T M_plant(q) s + (the control and estimation terms of (27))
      + 1/2 theta_tilde^T Gamma^-1 theta_tilde,
with s = q_dot - q_d_dot, the plant's own M (the plant is what moves) and theta_tilde =
theta_hat - theta_true (the plant's parameters, known in simulation). Its balance
V_a(t) - V_a(0) + int nu^T K nu - int supply is zero to integration error when the plant
differs from the model only in the adapted bodies.
"""

from __future__ import annotations

import math

import numpy as np

from ..exceptions import DivergenceError

__all__ = ["ESTIMATE_LIMIT", "AdaptationRun"]

#: |theta_hat| past this factor of max(|theta_true|, 1) is a diverging estimate.
ESTIMATE_LIMIT = 1e6


class AdaptationRun:
    """theta_hat along one run of ``sim`` (None when its controller does not adapt)."""

    def __init__(self, sim):
        self.sim = sim
        self.adaptation = sim.controller.adaptation
        adaptation = self.adaptation
        adaptation.reset()
        self.theta = adaptation.estimate.copy()
        plant = sim.plant
        self.theta_true = plant.dynamic_parameters()[adaptation.columns]
        self._limit = ESTIMATE_LIMIT * max(float(np.max(np.abs(self.theta_true))), 1.0)
        self.rows: list[np.ndarray] = []
        self.parameter_storage: list[float] = []

    @classmethod
    def of(cls, sim) -> AdaptationRun | None:
        return cls(sim) if getattr(sim.controller, "adaptation", None) is not None else None

    def use(self, theta: np.ndarray) -> None:
        """The estimate the next evaluation of the law uses."""
        self.adaptation.estimate = theta

    def rate(self) -> np.ndarray:
        """theta_hat_dot of the last evaluation."""
        return self.adaptation.rate.copy()

    def storage(self, V: float, out, q: np.ndarray) -> float:
        """V_a from the controller's V (27) at q: its kinetic term with the plant's M, plus the
        parameter term at the current theta_hat."""
        s = out.joint_velocity_error
        M = self.sim.plant.inertia_matrix(q)
        return V - out.kinetic_storage + 0.5 * float(s @ M @ s) + self.adaptation.storage(self.theta, self.theta_true)

    def advance(self, theta: np.ndarray, t: float) -> None:
        """Take the integrated estimate, projected; a non-finite or runaway one stops the run."""
        theta = self.adaptation.project(theta)
        size = float(np.max(np.abs(theta)))
        if not math.isfinite(size) or size > self._limit:
            raise DivergenceError(
                f"simulation stopped at t = {t:.4f} s: the parameter estimate diverged (|theta_hat| = "
                f"{size:.3g}, the plant's parameters are at most {np.max(np.abs(self.theta_true)):.3g}); "
                "lower adaptation.gain"
            )
        self.theta = theta
        self.use(theta)

    def record(self) -> None:
        """Keep theta_hat for the sample just recorded."""
        self.rows.append(self.theta.copy())
        self.parameter_storage.append(self.adaptation.storage(self.theta, self.theta_true))

    def finish(self, result) -> None:
        """theta_hat (N, p) and its storage term (N,) into ``result``; what was adapted."""
        n = len(result["t"])
        p = self.adaptation.p
        result.arrays["theta_hat"] = np.array(self.rows[:n], float).reshape(n, p)
        result.arrays["parameter_storage"] = np.array(self.parameter_storage[:n], float)
        result.metadata.update(
            adapted_joints=list(self.adaptation.names),
            theta_true=self.theta_true.tolist(),
            theta_model=self.adaptation.nominal.tolist(),
            adaptation_gain=self.adaptation.gain.tolist(),
            projections=int(self.adaptation.projections),
        )
