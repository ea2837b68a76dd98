"""Posture objective: stay near a reference configuration (the paper's obstacle avoidance)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.linalg import expm

from ..robot import Robot, RobotState
from ..robot.model import VECTOR_SPACE_JOINTS
from .base import OBJECTIVE_POSTURE, CompiledForm, SecondaryObjective


def _ad_se3(d: np.ndarray) -> np.ndarray:
    """ad_d (6, 6) of d = [v; w] in se(3): ad_d x = [w x v' + v x w'; w x w']."""
    X = np.zeros((6, 6))
    X[:3, :3] = X[3:, 3:] = pin.skew(d[3:])
    X[:3, 3:] = pin.skew(d[:3])
    return X


def _ad_se2(d: np.ndarray) -> np.ndarray:
    """ad_d (3, 3) of d = [vx, vy, w] in se(2) (Pinocchio's planar joint)."""
    return np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [0.0, 0.0, 0.0]])


#: The joints whose configuration space is a non-commutative Lie group, and the adjoint
#: map ad of its algebra in Pinocchio's tangent coordinates.
_NON_ABELIAN = {"JointModelFreeFlyer": _ad_se3, "JointModelPlanar": _ad_se2, "JointModelSpherical": pin.skew}

#: The joints whose group is commutative (R^k, SO(2)): there q_ref (-) q has the rate -dq.
_ABELIAN = VECTOR_SPACE_JOINTS | frozenset(
    ["JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned"]
)


def _phi_derivative(X: np.ndarray, E: np.ndarray) -> np.ndarray:
    """D phi(X)[E] (k, k) for phi(X) = sum_i X^i / (i + 1)! (the left Jacobian of exp, ad_d = X).

    phi of the block matrix [[X, E], [0, X]] is [[phi(X), D phi(X)[E]], [0, phi(X)]], and
    phi(Y) is the upper right block of expm([[Y, I], [0, 0]]).
    """
    k = X.shape[0]
    B = np.zeros((4 * k, 4 * k))
    B[:k, :k] = B[k : 2 * k, k : 2 * k] = X
    B[:k, k : 2 * k] = E
    B[: 2 * k, 2 * k :] = np.eye(2 * k)
    return expm(B)[:k, 3 * k :]


class PostureObjective(SecondaryObjective):
    """H = -1/2 |d|^2 with d = q_ref (-) q = ``pin.difference(q, q_ref)``: stay near q_ref (Sim. I).

    grad H = -J0^T d with J0 = d d / d q = ``pin.dDifference(q, q_ref, ARG0)`` (the gradient
    in the tangent space at q, for perturbations q (+) dv). On commutative joints (revolute,
    prismatic, continuous) J0 = -I, so grad H = q_ref - q and dh/dt = -dq, as in the paper.
    On a planar (SE(2)), free-flyer (SE(3)) or spherical (SO(3)) joint J0 = -phi(ad_d)^-1,
    phi the left Jacobian of exp, and along q (+) t dq

        dd/dt = J0 dq,   dh/dt = -J0^T (J0 dq - D phi(ad_d)[ad_(dd/dt)]^T h),

    exact (D phi by the block-triangular matrix exponential, ``_phi_derivative``).

    Args:
        robot: The arm.
        reference: q_ref (nq,), or joint angles (nv,).
    """

    name = "posture"

    def __init__(self, robot: Robot, reference):
        super().__init__(robot)
        self.reference = robot.check_configuration(reference, "secondary.q_ref")
        #: (tangent slice, ad) of each joint on a non-commutative group.
        self._curved: list[tuple[slice, object]] = []
        #: Whether every joint is one of the kinds above (else dh/dt is a central difference).
        self._exact = True
        for joint in robot.model.joints[1:]:
            kind = joint.shortname()
            if kind in _NON_ABELIAN:
                self._curved.append((slice(joint.idx_v, joint.idx_v + joint.nv), _NON_ABELIAN[kind]))
            elif kind not in _ABELIAN:
                self._exact = False

    def _terms(self, q):
        """(d, J0 or None where J0 = -I, h)."""
        model = self.robot.model
        d = pin.difference(model, q, self.reference)
        if not self._curved and self._exact:
            return d, None, d
        J0 = pin.dDifference(model, q, self.reference, pin.ARG0)
        return d, J0, -(J0.T @ d)

    def value(self, state: RobotState) -> float:
        d = pin.difference(self.robot.model, state.q, self.reference)
        return -0.5 * float(d @ d)

    def gradient(self, state: RobotState) -> np.ndarray:
        return self._terms(state.q)[2]

    def gradient_at(self, q):
        return self._terms(q)[2]

    def _rate(self, state, d, J0, h):
        """dh/dt: exact on the joints above, else the central difference of the base class."""
        dq = state.dq
        if J0 is None:
            return -dq
        if not self._exact:
            return super().gradient_rate(state, h)
        rate = -dq
        for block, ad in self._curved:
            J0_b, h_b = J0[block, block], h[block]
            d_dot = J0_b @ dq[block]
            D_phi = _phi_derivative(ad(d[block]), ad(d_dot))
            rate[block] = -(J0_b.T @ (d_dot - D_phi.T @ h_b))
        return rate

    def gradient_rate(self, state, gradient):
        return self._rate(state, *self._terms(state.q))

    def evaluate(self, state):
        d, J0, h = self._terms(state.q)
        return -0.5 * float(d @ d), h, self._rate(state, d, J0, h)

    def compiled_form(self):
        """q_ref - q is q_ref (-) q only on vector-space joints (not on continuous ones)."""
        if not self.robot.vector_space:
            return None
        return CompiledForm(OBJECTIVE_POSTURE, {"posture": self.reference.copy()})
