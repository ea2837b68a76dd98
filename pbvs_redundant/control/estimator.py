"""The estimation error e_e of (6) from image features, or from the true pose (for checks)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..camera import FeaturePoints, PinholeCamera
from ..se3 import error_vector
from ..target import check_feature_points
from .null_space import solve_spd

__all__ = ["ESTIMATOR_TYPES", "ExactEstimator", "ImageEstimator"]

ESTIMATOR_TYPES = ("image", "exact")


class ImageEstimator:
    """g_ee = g_bar^-1 g_co recovered from the image features f of k >= 4 points.

    The linearized form of [4]: xi = pinv(J_f(g_bar)) (f - f_bar), g_ee = exp(xi^), exact to
    first order in the error. With ``iterations`` > 0, Gauss-Newton steps on the same residual
    refine it to the exact g_ee (to ``tolerance``).

    Args:
        camera: The pinhole camera.
        points: Feature points in the object frame (k, 3) [m].
        iterations: Gauss-Newton refinements after the linear step (0: the paper's estimate).
        tolerance: Stop refining once the step is below this.
    """

    kind = "image"

    def __init__(self, camera: PinholeCamera, points, iterations: int = 0, tolerance: float = 1e-12):
        self.camera = camera
        self.points = check_feature_points(points)
        self.iterations = int(iterations)
        self.tolerance = float(tolerance)
        self._features = FeaturePoints(self.points)
        # [J_f | residual] (2k, 7): one product gives J_f^T J_f and J_f^T residual.
        self._augmented = np.empty((2 * self._features.k, 7))

    @property
    def feature_points(self) -> FeaturePoints:
        """The feature points with what the image Jacobian reads of them (homogeneous, -[p]x)."""
        return self._features

    def measure(self, cMo: pin.SE3) -> np.ndarray:
        """The image features (k, 2) the camera sees for the true pose g_co."""
        H = cMo.homogeneous
        return self.camera.project(self._features.homogeneous @ H[:3].T)

    def _step(self, target: np.ndarray, H: np.ndarray) -> np.ndarray:
        """One Gauss-Newton step xi (6,) at the estimate H: solves J_f^T J_f xi = J_f^T r."""
        cam, pts, aug = self.camera, self._features, self._augmented
        pc = pts.homogeneous @ H[:3].T
        aug[:, 6] = target - cam.project(pc).reshape(-1)
        cam.jacobian_into(H, pts, pc, aug)
        normal = aug[:, :6].T @ aug
        return solve_spd(normal[:, :6], normal[:, 6])

    def error_pose(self, features: np.ndarray, cMo_est: pin.SE3) -> pin.SE3:
        """The estimated g_ee from features (k, 2) and the estimate g_bar_co."""
        target = np.asarray(features, dtype=float).reshape(-1)
        total = pin.exp6(self._step(target, cMo_est.homogeneous))
        if self.iterations == 0:
            return total
        g = cMo_est * total
        for _ in range(self.iterations):
            xi = self._step(target, g.homogeneous)
            step = pin.exp6(xi)
            total = total * step
            g = g * step
            if np.linalg.norm(xi) < self.tolerance:
                break
        return total

    def estimation_error(self, features: np.ndarray, cMo_est: pin.SE3) -> np.ndarray:
        """e_e = e(g_ee) (6,) of (6), as ``error_vector(error_pose(features, cMo_est))``."""
        return error_vector(self.error_pose(features, cMo_est))


class ExactEstimator:
    """The true estimation error g_ee = g_bar^-1 g_co: for verifying the theory."""

    kind = "exact"

    def __init__(self, camera: PinholeCamera | None = None, points=None):
        self.camera = camera
        self.points = None if points is None else check_feature_points(points)

    def measure(self, cMo: pin.SE3) -> pin.SE3:
        return cMo

    def error_pose(self, cMo: pin.SE3, cMo_est: pin.SE3) -> pin.SE3:
        return cMo_est.inverse() * cMo

    def estimation_error(self, cMo: pin.SE3, cMo_est: pin.SE3) -> np.ndarray:
        """e_e = e(g_bar^-1 g_co) (6,)."""
        return error_vector(cMo_est.inverse() * cMo)
