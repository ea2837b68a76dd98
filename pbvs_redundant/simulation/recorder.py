"""The recorder of a run: one preallocated row per sample, the run-wide extrema, the result.

Shared by the continuous loop (continuous.py, its compiled twin compiled.py) and the
sampled-data loop (sampled.py); ``Recorder.result`` turns the rows into a ``Result``.
"""

from __future__ import annotations

import numpy as np

from ..camera import PinholeCamera
from ..compiled import loop as loop_kernel
from ..control.layout import directory
from ..control.output import ControlOutput
from ..tasks import JointLimitObjective
from .result import Result, json_number

__all__ = ["Recorder", "progress_bar", "record_columns", "wall_distances"]


def progress_bar(progress, steps):
    if callable(progress):

        def report(i):
            if i is not None:
                progress(i, steps)

        return report
    if not progress:
        return None
    from tqdm import tqdm

    bar = tqdm(total=steps, delay=1.0, unit="step", leave=False, mininterval=0.25)
    state = {"last": 0}

    def report(i):
        if i is None:
            bar.close()
            return
        if i - state["last"] >= 100 or i == steps:
            bar.update(i - state["last"])
            state["last"] = i

    return report


#: The per-sample columns of the recorder, in row order (the compiled loop writes rows too).
def record_columns(nq: int, nv: int, head: int) -> dict[str, tuple[int, int, tuple[int, ...]]]:
    """name -> (start, stop, shape of one sample) in a recorder row."""
    items = [("t", ()), ("q", (nq,)), ("dq", (nv,)), ("V", ()), ("dissipated", ()), ("supply", ()),
             ("supplied", ()), ("g_co", (4, 4)), ("g_co_est", (4, 4)), ("camera_position", (3,)), ("head", (head,))]
    out, o = {}, 0
    for name, shape in items:
        size = int(np.prod(shape)) if shape else 1
        out[name] = (o, o + size, shape)
        o += size
    return out


class Recorder:
    """Preallocated rows for the samples of one run.

    A sample is one row: t, q, dq, the energy terms, g_co, g_bar_co, the camera position and
    the head of the controller's packed output (every vector and scalar, in one copy). What
    derives from those (image features, the true e_e, obstacle and joint-limit distances) is
    computed for all samples at once in ``result``.
    """

    def __init__(self, sim, capacity: int):
        self.warnings: list[str] = []
        r = sim.robot
        self.sim = sim
        self.i = 0
        self.layout = ControlOutput.layout(r.n, r.m)
        self._width = self.layout.head
        #: The starts of the output's fields where the compiled trackers read them.
        self._index = directory(self.layout)
        self.columns = record_columns(r.nq, r.nv, self._width)
        self.rows = np.zeros((capacity, self.columns["head"][1]))
        #: Column views by name (a sample of q is a["q"][i]).
        self.a = {
            name: self.rows[:, a] if not shape else self.rows[:, a:b].reshape((capacity, *shape))
            for name, (a, b, shape) in self.columns.items()
            if name != "head"
        }
        self.head = self.rows[:, self.columns["head"][0] : self.columns["head"][1]]
        # With obstacles, the joint origins of every sample (read from the sample's own pass).
        self.joints = np.zeros((capacity, r.model.njoints - 1, 3)) if sim.obstacles else None
        #: The run-wide extrema (loop_kernel.EXTREMA) over every step, recorded or not.
        self.extrema = loop_kernel.new_extrema(r.nv)
        self.limits = _limit_table(sim.joint_limits)
        self.reference_inverse = sim.controller.reference_pose.inverse().homogeneous
        # The walls as planes {x : n . x = c}: unit normals (walls, 3) and offsets c (walls,).
        self._wall_planes = None
        if sim.obstacles:
            points = np.array([w.point for w in sim.obstacles], float)
            normals = np.array([w.normal for w in sim.obstacles], float)
            self._wall_planes = (normals, np.sum(points * normals, axis=1))

    def track(self, t, q, dq, out: ControlOutput, V, residual, g_co, g_bar, camera_pose) -> None:
        """Take one evaluation of the law at time t into the run-wide extrema (every step)."""
        loop_kernel.track_state(self.extrema, q, dq, self.limits)
        loop_kernel.track_output(self.extrema, t, out.packed, self._index, self.sim.robot.nv, g_co.homogeneous,
                                 g_bar.homogeneous, self.reference_inverse, V, residual)
        if self._wall_planes is not None:
            self.track_walls(self._joint_origins(q, dq), camera_pose.translation)

    def track_state(self, q, dq, joints=None, camera_position=None) -> None:
        """Take the plant's state at one integration step into the extrema (the sampled mode's
        substeps, where the law is not evaluated); ``joints`` and the camera position are needed
        with obstacles."""
        loop_kernel.track_state(self.extrema, q, dq, self.limits)
        if self._wall_planes is not None:
            self.track_walls(joints, camera_position)

    def track_walls(self, joints: np.ndarray, camera_position: np.ndarray) -> None:
        """The smallest signed distance of the joint origins (j, 3) and the camera to a wall."""
        loop_kernel.track_walls(self.extrema, joints, camera_position, *self._wall_planes)

    def _joint_origins(self, q, dq) -> np.ndarray:
        robot = self.sim.robot
        if robot.views_are_for(q, dq):
            return robot.joint_origins()
        return robot.joint_positions(q)[:-1]  # another pass ran since (a custom objective)

    def record_joints(self, i: int, q, dq) -> None:
        """The joint origins of sample i, from the robot's last pass when it was at (q, dq)."""
        self.joints[i] = self._joint_origins(q, dq)

    def record(self, t, q, dq, out: ControlOutput, V, supply, dissipated, supplied, g_co, g_bar, camera_pose):
        a, i = self.a, self.i
        self.head[i] = out.packed[: self._width]
        a["t"][i] = t
        a["q"][i] = q
        a["dq"][i] = dq
        a["V"][i] = V
        a["dissipated"][i] = dissipated
        a["supply"][i] = supply
        a["supplied"][i] = supplied
        a["g_co"][i] = g_co.homogeneous
        a["g_co_est"][i] = g_bar.homogeneous
        a["camera_position"][i] = camera_pose.translation
        if self.joints is not None:
            self.record_joints(i, q, dq)
        self.i += 1

    def _derived(self, a: dict, full: bool) -> dict:
        """The recorded series that follow from the controller outputs, the poses and q
        (views of the rows when ``full``, as in ``result``)."""
        sim, lay, head = self.sim, self.layout, self.head[: self.i]

        def column(name):
            start, stop, shape = lay[name]
            x = head[:, start] if shape is None else head[:, start:stop]
            return x if full else x.copy()

        out = {
            "tau": column("torque"),
            "e_c": column("control_error"),
            "e_e": column("estimation_error"),
            "xi_e": column("velocity_error"),
            "xnd_dot": column("null_space_velocity"),
            "xi_n": column("null_space_velocity_error"),
            "dissipation": column("dissipation"),
            "manipulability": column("manipulability"),
            "condition_number": column("condition_number"),
            "objective": column("objective_value"),
        }
        H_co, H_bar = a["g_co"], a["g_co_est"]
        # g_ee = g_bar^-1 g_co and its error vector [p; vee(R - R^T) / 2].
        R_bar_T = np.swapaxes(H_bar[:, :3, :3], 1, 2)
        R_ee = R_bar_T @ H_co[:, :3, :3]
        p_ee = np.einsum("kij,kj->ki", R_bar_T, H_co[:, :3, 3] - H_bar[:, :3, 3])
        e_R = 0.5 * np.stack(
            [R_ee[:, 2, 1] - R_ee[:, 1, 2], R_ee[:, 0, 2] - R_ee[:, 2, 0], R_ee[:, 1, 0] - R_ee[:, 0, 1]], axis=1
        )
        out["e_e_true"] = np.concatenate([p_ee, e_R], axis=1)
        out["features"] = _project_all(sim.camera, H_co, sim.points)
        out["features_est"] = _project_all(sim.camera, H_bar, sim.points)
        if sim.obstacles:
            # Joint origins and the camera (samples, joints + 1, 3); each wall's signed distance.
            pts = np.concatenate([self.joints[: self.i], a["camera_position"][:, None, :]], axis=1)
            d = wall_distances(pts, *self._wall_planes)
            out["obstacle_distance"] = d
            out["min_obstacle_distance"] = d.min(axis=1)
        if sim.joint_limits is not None:
            out["joint_limit_distance"] = sim.joint_limits.limit_distance(a["q"])
        return out

    def result(self, status: str, message: str, wall_time: float) -> Result:
        # A run that filled (almost) the whole buffer keeps views of its rows (no second copy of
        # every sample); a shorter prefix is copied out so that the buffer can be freed.
        full = self.i >= len(self.rows) - 2
        arrays = {k: v[: self.i] if full else np.ascontiguousarray(v[: self.i]) for k, v in self.a.items()}
        arrays.update(self._derived(arrays, full))
        self.rows = self.head = self.a = None
        sim = self.sim
        meta = {
            "robot": sim.robot.name,
            "n": sim.robot.n,
            "m": sim.robot.m,
            "r": sim.robot.r,
            "task_axes": list(sim.robot.task_axes),
            "null_space": sim.controller.null_space,
            "dt": sim.dt,
            "duration": sim.duration,
            "wall_time": wall_time,
            "warnings": list(self.warnings),
            "joint_names": sim.robot.joint_velocity_names(),
            # g_d, for the true tracking error g_d^-1 g_co of Result.metrics.
            "reference_pose": sim.controller.reference_pose.homogeneous.tolist(),
            "mode": sim.mode,
            # Over every step, whatever was recorded (Result.run_extrema reads them).
            "extrema": _extrema_dict(self.extrema, sim),
            "obstacles": [
                {"point": w.point.tolist(), "normal": w.normal.tolist(), "name": w.name, "size": list(w.size)}
                for w in sim.obstacles
            ],
        }
        return Result(arrays, meta, status, message)


def wall_distances(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Signed distance (samples, walls) of the nearest of the points (samples, p, 3) to each
    wall {x : n . x = c} (unit normals (walls, 3) on the free side, offsets c (walls,))."""
    return np.min(np.einsum("spk,wk->swp", points, normals) - offsets[:, None], axis=2)


def _limit_table(limits: JointLimitObjective | None) -> np.ndarray:
    """(limited joints, 3): index in q, lower, upper (for loop_kernel.track_state)."""
    if limits is None:
        return np.zeros((0, 3))
    return np.column_stack([limits.q_index.astype(float), limits.lower, limits.upper])


def _extrema_dict(ext: np.ndarray, sim) -> dict:
    """The extrema as a JSON-friendly dict: name -> float, ``max_joint_torques`` a list (n,);
    without obstacles or joint limits, no distance to them."""
    names, nv = loop_kernel.EXTREMA, sim.robot.nv
    absent = {"last_V"}
    if not sim.obstacles:
        absent.add("min_obstacle_distance")
    if sim.joint_limits is None:
        absent.add("min_joint_limit_distance")
    out = {name: json_number(ext[i]) for i, name in enumerate(names) if name not in absent}
    out["evaluations"] = int(ext[0])
    out["max_joint_torques"] = [json_number(x) for x in ext[len(names) : len(names) + nv]]
    return out


def _project_all(camera: PinholeCamera, H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Image features (samples, k, 2) of the object points for each pose H (samples, 4, 4)."""
    pc = np.einsum("sij,kj->ski", H[:, :3, :3], points) + H[:, None, :3, 3]
    return camera.project(pc.reshape(-1, 3)).reshape(pc.shape[0], pc.shape[1], 2)
