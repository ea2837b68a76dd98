"""The recorded trajectory of a simulation, its metrics, and saving it to disk."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator

import numpy as np

from ..exceptions import ResultError

__all__ = ["Result"]

#: Status of a result: ran to the end, or stopped early with the recorded prefix kept
#: (``target_lost``: the sampled camera saw too few features for too long).
STATUSES = ("complete", "diverged", "singular", "interrupted", "failed", "target_lost")
#: Arrays named ``frame_*`` have one row per camera image (the rendered camera), not per sample;
#: ``frame_time`` holds the capture times.
FRAME_PREFIX = "frame_"
FRAME_TIME = "frame_time"


class Result:
    """Arrays recorded along a run, reachable as ``result.q`` or ``result["q"]``.

    Arrays (N samples; n joints, r = n - m):
        t (N,) [s]; q (N, nq); dq, tau, xi_e (N, n); e_c, e_e, e_e_true (N, 6);
        xnd_dot, xi_n (N, r); V, dissipation, dissipated, supply, supplied,
        manipulability, condition_number, objective (N,); g_co, g_co_est (N, 4, 4);
        features, features_est (N, k, 2); min_obstacle_distance (N,) with obstacles.
        Sampled mode: visible_features, image_age [s] (N,); features_measured (N, k, 2),
        NaN for dropped points; tau_applied (N, n) (tau after the torque limits),
        contact_force (N,) [N].
        Rendered camera, one row per image (I images): frame_time (I,) [s], frame_detected
        (I,), frame_features (I, k, 2) (NaN where not detected), frame_ideal_features
        (I, k, 2) (the pinhole projection) [m].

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
        V = self["V"]
        if not len(V):
            return np.zeros(0)
        return V - V[0] + self["dissipated"] - self["supplied"]

    def run_extrema(self) -> dict:
        """The run-wide extrema over every integration step, whatever was recorded.

        Keys (NaN where nothing was seen): ``evaluations`` (of the law), ``time`` (of the last
        one) [s], ``max_joint_speed``, ``max_control_error``, ``max_estimation_error`` (true
        |e(g_bar^-1 g_co)|), ``min_manipulability``, ``max_condition_number``,
        ``max_V_increase`` (from one evaluation to the next) [J], ``energy_balance_residual``
        [J], ``min_joint_limit_distance``, ``max_tracking_error`` [m],
        ``max_tracking_rotation_error`` [rad], ``min_obstacle_distance`` [m],
        ``max_joint_torques`` (n,). The simulation loops track them (``metadata["extrema"]``);
        a result without them (built by hand, or saved by an older version) gets them from its
        samples.
        """
        stored = self.metadata.get("extrema")
        if stored is None:
            return self._sample_extrema()
        # Stored JSON-safe: None for NaN, "inf" / "-inf" for the infinities.
        out = {}
        for key, value in stored.items():
            if isinstance(value, list):
                out[key] = [_float(v) for v in value]
            else:
                out[key] = int(value) if key == "evaluations" else _float(value)
        return out

    def _sample_extrema(self) -> dict:
        n = len(self)
        if n == 0:
            return {"evaluations": 0, "time": float("nan")}

        def top(x):
            return float(np.max(x))

        V = self["V"]
        out = {
            "evaluations": n,
            "time": float(self["t"][-1]),
            "max_joint_speed": top(np.abs(self["dq"])),
            "max_control_error": top(np.linalg.norm(self["e_c"], axis=1)),
            "max_estimation_error": top(np.linalg.norm(self["e_e_true"], axis=1)),
            "min_manipulability": float(np.min(self["manipulability"])),
            "max_condition_number": top(self["condition_number"]),
            "max_V_increase": float(np.max(np.diff(V), initial=0.0)),
            "energy_balance_residual": top(np.abs(self.energy_residual)),
            "max_joint_torques": [float(v) for v in np.max(np.abs(self["tau"]), axis=0)],
        }
        errors = self.tracking_errors()
        if errors is not None:
            out["max_tracking_error"], out["max_tracking_rotation_error"] = top(errors[0]), top(errors[1])
        if "min_obstacle_distance" in self:
            out["min_obstacle_distance"] = float(np.min(self["min_obstacle_distance"]))
        if "joint_limit_distance" in self:
            out["min_joint_limit_distance"] = float(np.min(self["joint_limit_distance"]))
        return out

    @property
    def no_motion(self) -> bool:
        """True when the run stopped before its first integration step (nothing moved)."""
        return _no_motion(self.run_extrema())

    def metrics(self, after: float | None = None) -> dict:
        """Summary numbers: final errors, energy balance, distances, timing.

        Maxima and minima are over every integration step (``run_extrema``), so they do not
        depend on ``record_every``; "final" values are those of the last sample. A run that
        stopped before any sample (a singular start, say) has NaN for what it never computed
        and ``no_motion`` True; ``simulated_time`` [s] is how far the run got.
        """
        t = self["t"]
        n = int(len(t))
        nan = float("nan")
        ext = self.run_extrema()

        def last(name):
            x = self[name]
            if not n:
                return nan
            return float(np.linalg.norm(x[-1])) if x[-1].size else 0.0

        def extreme(name):
            value = ext.get(name)
            return nan if value is None else float(value)

        V0 = float(self["V"][0]) if n else nan
        residual = extreme("energy_balance_residual")
        # The residual relative to the largest energy in the balance V(t) - V(0) + int nu^T K nu
        # - int supply: V(0) for a run that starts with errors (the paper's), the energy that
        # flowed for one that starts at rest on the reference (where V(0) is about 0).
        scale = (
            max(abs(V0), *(float(np.max(np.abs(self[k]))) for k in ("V", "dissipated", "supplied")))
            if n
            else nan
        )
        torques = ext.get("max_joint_torques") or []
        out = {
            "status": self.status,
            "samples": n,
            "simulated_time": extreme("time") if ext.get("evaluations") else 0.0,
            "no_motion": _no_motion(ext),
            "final_time": float(t[-1]) if n else 0.0,
            "final_control_error": last("e_c"),
            "final_estimation_error": last("e_e"),
            "final_true_estimation_error": last("e_e_true"),
            "final_null_space_velocity": last("xnd_dot"),
            "final_null_space_error": last("xi_n"),
            "final_velocity_error": last("xi_e"),
            "max_control_error": extreme("max_control_error"),
            "max_estimation_error": extreme("max_estimation_error"),
            "V0": V0,
            "max_V_increase": extreme("max_V_increase"),
            "energy_balance_residual": residual,
            "relative_energy_balance_residual": residual / max(scale, 1e-300) if n else nan,
            "min_manipulability": extreme("min_manipulability"),
            "final_manipulability": float(self["manipulability"][-1]) if n else nan,
            "max_condition_number": extreme("max_condition_number"),
            "max_torque": float(np.nanmax(torques)) if not np.isnan(torques).all() else nan,
            "max_joint_speed": extreme("max_joint_speed"),
        }
        out.update(self._tracking_metrics(ext))
        if "min_obstacle_distance" in self:
            out["min_obstacle_distance"] = extreme("min_obstacle_distance")
        if "joint_limit_distance" in self:
            out["min_joint_limit_distance"] = extreme("min_joint_limit_distance")
        if after is not None:
            sel = t >= after
            if np.any(sel):
                out[f"max_control_error_after_{after:g}s"] = float(np.max(np.linalg.norm(self["e_c"][sel], axis=1)))
        if "usable_images" in self.metadata:  # the sampled mode's camera
            out["images"] = int(self.metadata.get("images", 0))
            out["usable_images"] = int(self.metadata["usable_images"])
            out["longest_image_gap"] = float(self.metadata.get("longest_image_gap", nan))
        for key in SAMPLED_METRICS:  # the plant's and the rendered camera's
            if key in self.metadata:
                out[key] = _float(self.metadata[key])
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
        # The angle as atan2(sin, cos): exact near 0, where arccos of the trace loses half the digits.
        axis = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
        sin = 0.5 * np.linalg.norm(axis, axis=1)
        cos = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
        return position, np.arctan2(sin, cos)

    def _tracking_metrics(self, ext: dict) -> dict:
        """Maxima over every step (``ext``), RMS and final values over the samples."""
        errors = self.tracking_errors()
        if errors is None or not len(errors[0]):
            return {}
        position, angle = errors
        return {
            "max_tracking_error": float(ext.get("max_tracking_error", np.max(position))),
            "rms_tracking_error": float(np.sqrt(np.mean(position**2))),
            "max_tracking_rotation_error": float(ext.get("max_tracking_rotation_error", np.max(angle))),
            "rms_tracking_rotation_error": float(np.sqrt(np.mean(angle**2))),
            "final_tracking_error": float(position[-1]),
            "final_tracking_rotation_error": float(angle[-1]),
        }

    # ------------------------------------------------------------------ files
    def save(self, directory: str | os.PathLike) -> str:
        """Write ``result.npz`` and ``result.json`` (metadata, status) into ``directory``.

        Files are written under temporary names and renamed, so a crash never leaves a
        file that looks complete; an older result.json goes first and the new one comes
        last, so a crash between the renames leaves a folder that ``load`` calls not
        completely written, never a new result.npz beside an old result.json.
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
        final_json = os.path.join(directory, "result.json")
        if os.path.lexists(final_json):
            os.remove(final_json)
        os.replace(tmp, npz)
        os.replace(tmp_json, final_json)
        return directory

    @classmethod
    def load(cls, directory: str | os.PathLike) -> Result:
        """Read a result written by ``save``.

        Raises:
            ResultError: ``directory`` is not a folder, or its ``result.npz`` or
                ``result.json`` is missing, truncated, corrupt or not what ``save``
                writes; the message names the file and what is wrong. (A folder without
                ``result.json`` was not completely written: its status is unknown.)
        """
        directory = os.fspath(directory)
        if not os.path.isdir(directory):
            raise ResultError(f"{directory}: no such result folder")
        arrays = _load_arrays(os.path.join(directory, "result.npz"))
        status, message, metadata = _load_meta(os.path.join(directory, "result.json"))
        return cls(arrays, metadata, status, message)

    def __repr__(self) -> str:
        t = self.arrays.get("t")
        span = f"t = 0..{t[-1]:g} s, {len(t)} samples" if t is not None and len(t) else "empty"
        return f"Result({span}, status={self.status!r})"


#: Metrics the sampled loop stores in the metadata: the plant's (torque saturation, contact)
#: and the rendered camera's (detection, corner error against the pinhole projection).
SAMPLED_METRICS = (
    "saturated_fraction",
    "max_contact_force",
    "detection_rate",
    "median_feature_error_px",
    "max_feature_error_px",
)


def _no_motion(ext: dict) -> bool:
    """Whether the run-wide extrema ``ext`` saw no integration step."""
    return not ext.get("evaluations") or not ext.get("time", 0.0) > 0.0


def _float(value) -> float:
    """A stored number back as a float: None is NaN, "inf" is inf."""
    return float("nan") if value is None else float(value)


def json_number(value: float):
    """A float as JSON has it: None for NaN, "inf" / "-inf" for the infinities."""
    value = float(value)
    if value != value:
        return None
    if value in (float("inf"), float("-inf")):
        return "inf" if value > 0 else "-inf"
    return value


def _missing(path: str) -> ResultError:
    return ResultError(
        f"{path}: missing; a result folder holds result.npz and result.json "
        "(Result.save writes both), so this one was not completely written"
    )


def _load_arrays(path: str) -> dict[str, np.ndarray]:
    """The arrays of a ``result.npz``, all read (so a damaged member is found now)."""
    if not os.path.isfile(path):
        raise _missing(path)
    try:
        data = np.load(path)
        if not isinstance(data, np.lib.npyio.NpzFile):  # a lone .npy array
            raise ResultError(f"{path}: not an .npz archive of arrays")
        with data:
            arrays = {k: data[k] for k in data.files}
    except ResultError:
        raise
    # Whatever numpy, zipfile or zlib raise on a damaged file (BadZipFile, zlib.error,
    # EOFError, ValueError on a bad header, MemoryError on an absurd shape, ...).
    except Exception as exc:  # noqa: BLE001
        raise ResultError(
            f"{path}: cannot be read, the file is truncated or corrupt "
            f"({type(exc).__name__}: {' '.join(str(exc).split())})"
        ) from None
    t = arrays.get("t")
    if t is None or t.ndim != 1:
        got = "no array t" if t is None else f"t of shape {t.shape}"
        raise ResultError(f"{path}: expected the sample times t (N,), found {got}")
    images = arrays.get(FRAME_TIME)
    for key, value in arrays.items():
        if key.startswith(FRAME_PREFIX):  # one row per camera image, not per sample
            if images is None or value.ndim == 0 or value.shape[0] != len(images):
                raise ResultError(
                    f"{path}: array {key!r} has shape {value.shape}, expected one row per camera "
                    f"image (as {FRAME_TIME})"
                )
            continue
        if value.ndim == 0 or value.shape[0] != len(t):
            raise ResultError(
                f"{path}: array {key!r} has shape {value.shape}, expected {len(t)} samples "
                "(as t) along its first axis"
            )
    return arrays


def _load_meta(path: str) -> tuple[str, str, dict]:
    """Status, message and metadata from a ``result.json``."""
    if not os.path.isfile(path):
        raise _missing(path)
    try:
        with open(path, encoding="utf-8") as fh:
            meta = json.load(fh)
    except (OSError, ValueError) as exc:  # JSONDecodeError, UnicodeDecodeError
        raise ResultError(
            f"{path}: not valid JSON, the file is truncated or corrupt ({exc})"
        ) from None
    if not isinstance(meta, dict):
        raise ResultError(
            f"{path}: expected an object with status, message and metadata, "
            f"got {type(meta).__name__}"
        )
    status = meta.get("status")
    if status not in STATUSES:
        raise ResultError(f"{path}: status {status!r} is not one of {', '.join(STATUSES)}")
    message = meta.get("message", "")
    if not isinstance(message, str):
        raise ResultError(f"{path}: message must be text, got {type(message).__name__}")
    metadata = meta.get("metadata") or {}
    if not isinstance(metadata, dict):
        raise ResultError(f"{path}: metadata must be an object, got {type(metadata).__name__}")
    return status, message, metadata


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return str(obj)
