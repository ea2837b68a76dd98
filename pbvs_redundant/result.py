"""The recorded trajectory of a simulation, its metrics, and saving it to disk."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator

import numpy as np

from .exceptions import PbvsError

__all__ = ["Result"]

#: Status of a result: ran to the end, or stopped early with the recorded prefix kept
#: (``target_lost``: the sampled camera saw too few features for too long).
STATUSES = ("complete", "diverged", "singular", "interrupted", "failed", "target_lost")


class Result:
    """Arrays recorded along a run, reachable as ``result.q`` or ``result["q"]``.

    Arrays (N samples; n joints, r = n - m):
        t (N,) [s]; q (N, nq); dq, tau, xi_e (N, n); e_c, e_e, e_e_true (N, 6);
        xnd_dot, xi_n (N, r); V, dissipation, dissipated, supply, supplied,
        manipulability, condition_number, objective (N,); g_co, g_co_est (N, 4, 4);
        features, features_est (N, k, 2); min_obstacle_distance (N,) with obstacles.
        Sampled mode: visible_features, image_age [s] (N,); features_measured (N, k, 2),
        NaN for dropped points.

    Attributes:
        metadata: Free-form dict (robot, gains, wall time, ...), saved as JSON.
        status: One of ``STATUSES``.
        message: Why the run stopped early, if it did.
    """

    def __init__(self, arrays: dict[str, np.ndarray], metadata: dict | None = None,
                 status: str = "complete", message: str = ""):
        if status not in STATUSES:
            raise ValueError(f"status {status!r} is not one of {STATUSES}")
        self.arrays = dict(arrays)
        self.metadata = dict(metadata or {})
        self.status = status
        self.message = message

    # ------------------------------------------------------------------ access
    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self.arrays[key]
        except KeyError:
            raise KeyError(f"{key!r} is not a recorded array; arrays: {sorted(self.arrays)}") from None

    def __getattr__(self, key: str):
        arrays = self.__dict__.get("arrays")
        if arrays is not None and key in arrays:
            return arrays[key]
        raise AttributeError(key)

    def __contains__(self, key: str) -> bool:
        return key in self.arrays

    def __iter__(self) -> Iterator[str]:
        return iter(self.arrays)

    def keys(self):
        return self.arrays.keys()

    def __len__(self) -> int:
        return len(self.arrays["t"])

    @property
    def complete(self) -> bool:
        return self.status == "complete"

    # ------------------------------------------------------------------ derived
    @property
    def energy_residual(self) -> np.ndarray:
        """V(t) - V(0) + int nu^T K nu - int supply (N,): zero for the exact closed loop."""
        return self["V"] - self["V"][0] + self["dissipated"] - self["supplied"]

    def metrics(self, after: float | None = None) -> dict:
        """Summary numbers: final errors, energy balance, distances, timing."""
        t = self["t"]
        V = self["V"]
        out = {
            "status": self.status,
            "samples": int(len(t)),
            "final_time": float(t[-1]),
            "final_control_error": float(np.linalg.norm(self["e_c"][-1])),
            "final_estimation_error": float(np.linalg.norm(self["e_e"][-1])),
            "final_true_estimation_error": float(np.linalg.norm(self["e_e_true"][-1])),
            "final_null_space_velocity": float(np.linalg.norm(self["xnd_dot"][-1])) if self["xnd_dot"].size else 0.0,
            "final_null_space_error": float(np.linalg.norm(self["xi_n"][-1])) if self["xi_n"].size else 0.0,
            "final_velocity_error": float(np.linalg.norm(self["xi_e"][-1])),
            "max_control_error": float(np.max(np.linalg.norm(self["e_c"], axis=1))),
            "max_estimation_error": float(np.max(np.linalg.norm(self["e_e_true"], axis=1))),
            "V0": float(V[0]),
            "max_V_increase": float(np.max(np.diff(V), initial=0.0)),
            "energy_balance_residual": float(np.max(np.abs(self.energy_residual))),
            "relative_energy_balance_residual": float(
                np.max(np.abs(self.energy_residual)) / max(abs(V[0]), 1e-300)
            ),
            "min_manipulability": float(np.min(self["manipulability"])),
            "final_manipulability": float(self["manipulability"][-1]),
            "max_condition_number": float(np.max(self["condition_number"])),
            "max_torque": float(np.max(np.abs(self["tau"]))),
            "max_joint_speed": float(np.max(np.abs(self["dq"]))),
        }
        out.update(self._tracking_metrics())
        if "min_obstacle_distance" in self:
            out["min_obstacle_distance"] = float(np.min(self["min_obstacle_distance"]))
        if "joint_limit_distance" in self:
            out["min_joint_limit_distance"] = float(np.min(self["joint_limit_distance"]))
        if after is not None:
            sel = t >= after
            if np.any(sel):
                out[f"max_control_error_after_{after:g}s"] = float(np.max(np.linalg.norm(self["e_c"][sel], axis=1)))
        if "wall_time" in self.metadata:
            out["wall_time"] = float(self.metadata["wall_time"])
        if self.message:
            out["message"] = self.message
        return out

    def tracking_errors(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The true tracking error g_d^-1 g_co: position |p| (N,) [m] and angle (N,) [rad].

        Unlike e_c (which uses the estimate g_bar), this is where the target really is
        relative to where it should be. None without ``metadata["reference_pose"]``.
        """
        ref = self.metadata.get("reference_pose")
        if ref is None or "g_co" not in self.arrays:
            return None
        D = np.asarray(ref, dtype=float)
        G = self["g_co"]
        R_d, p_d = D[:3, :3], D[:3, 3]
        position = np.linalg.norm((G[:, :3, 3] - p_d) @ R_d, axis=1)
        R = np.einsum("ji,njk->nik", R_d, G[:, :3, :3])
        cos = np.clip(0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
        return position, np.arccos(cos)

    def _tracking_metrics(self) -> dict:
        errors = self.tracking_errors()
        if errors is None or not len(errors[0]):
            return {}
        position, angle = errors
        return {
            "max_tracking_error": float(np.max(position)),
            "rms_tracking_error": float(np.sqrt(np.mean(position**2))),
            "max_tracking_rotation_error": float(np.max(angle)),
            "rms_tracking_rotation_error": float(np.sqrt(np.mean(angle**2))),
            "final_tracking_error": float(position[-1]),
            "final_tracking_rotation_error": float(angle[-1]),
        }

    # ------------------------------------------------------------------ files
    def save(self, directory: str | os.PathLike) -> str:
        """Write ``result.npz`` and ``result.json`` (metadata, status) into ``directory``.

        Files are written under temporary names and renamed, so a crash never leaves a
        file that looks complete.
        """
        directory = os.fspath(directory)
        os.makedirs(directory, exist_ok=True)
        npz = os.path.join(directory, "result.npz")
        tmp = os.path.join(directory, ".result.npz.partial")
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **self.arrays)
        meta = {"status": self.status, "message": self.message, "metadata": self.metadata}
        tmp_json = os.path.join(directory, ".result.json.partial")
        with open(tmp_json, "w") as fh:
            json.dump(meta, fh, indent=2, default=_json_default)
        os.replace(tmp, npz)
        os.replace(tmp_json, os.path.join(directory, "result.json"))
        return directory

    def to_html(
        self,
        path: str | os.PathLike,
        robot,
        camera,
        points,
        reference_pose,
        obstacles=None,
        **options,
    ) -> str:
        """Write the run as a self-contained meshcat animation page (``animation.html``).

        A thin call of ``visualization.export_html`` (needs the ``viz`` extra).

        Args:
            path: The HTML file to write.
            robot, camera, points, reference_pose: The run's arm, camera, feature points
                (k, 3) [m] and g_d.
            obstacles: Walls; ``None`` takes those recorded in ``metadata``.
            **options: ``fps``, ``speed``, ``robot_color``, ``view_direction``.

        Returns:
            ``path``.
        """
        from .visualization import export_html

        return export_html(
            robot, self, camera, points, reference_pose, obstacles, path=path, **options
        )

    @classmethod
    def load(cls, directory: str | os.PathLike) -> Result:
        """Read a result written by ``save``."""
        directory = os.fspath(directory)
        npz = os.path.join(directory, "result.npz")
        if not os.path.isfile(npz):
            raise PbvsError(f"{directory!r} holds no result.npz")
        with np.load(npz) as data:
            arrays = {k: data[k] for k in data.files}
        meta_path = os.path.join(directory, "result.json")
        meta = {"status": "complete", "message": "", "metadata": {}}
        if os.path.isfile(meta_path):
            with open(meta_path) as fh:
                meta = json.load(fh)
        return cls(arrays, meta.get("metadata"), meta.get("status", "complete"), meta.get("message", ""))

    def __repr__(self) -> str:
        t = self.arrays.get("t")
        span = f"t = 0..{t[-1]:g} s, {len(t)} samples" if t is not None and len(t) else "empty"
        return f"Result({span}, status={self.status!r})"


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return str(obj)
