"""The estimation error e_e of (6) from image features, or from the true pose (for checks)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .camera import PinholeCamera
from .target import check_feature_points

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

    def measure(self, cMo: pin.SE3) -> np.ndarray:
        """The image features (k, 2) the camera sees for the true pose g_co."""
        return self.camera.project_pose(cMo, self.points)

    def error_pose(self, features: np.ndarray, cMo_est: pin.SE3) -> pin.SE3:
        """The estimated g_ee from features (k, 2) and the estimate g_bar_co."""
        target = np.asarray(features).reshape(-1)
        g = cMo_est
        total = pin.SE3.Identity()
        for it in range(self.iterations + 1):
            residual = target - self.camera.project_pose(g, self.points).reshape(-1)
            Jf = self.camera.image_jacobian(g, self.points)
            xi = np.linalg.solve(Jf.T @ Jf, Jf.T @ residual)
            step = pin.exp6(xi)
            total = total * step
            g = g * step
            if it > 0 and np.linalg.norm(xi) < self.tolerance:
                break
        return total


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
