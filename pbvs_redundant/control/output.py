"""What one evaluation of a control law returns: every quantity in one packed array."""

from __future__ import annotations

import math

import numpy as np

from .extended_space import ExtendedTaskSpace
from .layout import Layout, output_layout
from .null_space import dynamically_consistent_jacobian

__all__ = ["ControlOutput"]


class _Field:
    """An attribute read from the packed array: a view for arrays, a float for scalars."""

    __slots__ = ("key",)

    def __set_name__(self, owner, name):
        self.key = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        a, b, shape = obj._layout[self.key]
        if shape is None:
            return float(obj.packed[a])
        x = obj.packed[a:b]
        return x if len(shape) == 1 else x.reshape(shape)


class ControlOutput:
    """One evaluation of the control law.

    The step writes everything into one array, ``packed``; each attribute below is a view
    into it (or a float), made when it is read. So a step costs two small objects instead of
    twenty arrays, and a recorder copies ``packed[:head]`` (every vector and scalar) at once.

    Attributes:
        torque: tau = J_e^T F_e of (20), (23) (n,) [N m].
        estimator_input: u_e of (31) (6,).
        estimate_velocity: Body velocity of g_bar_co from (5) (6,).
        control_error: e_c of (8) (6,).
        estimation_error: e_e of (6) as the controller sees it (6,).
        velocity_error: xi_e = x_e_dot - x_ed_dot (n,).
        desired_velocity: x_ed_dot = [u_d; xnd_dot] of (17) (n,).
        desired_acceleration: x_ed_ddot, its exact time derivative (n,).
        desired_joint_velocity: q_d_dot = J_e^-1 x_ed_dot (n,).
        desired_joint_acceleration: q_d_ddot = J_e^-1 x_ed_ddot + d/dt(J_e^-1) x_ed_dot (n,).
        joint_velocity_error: J_e^-1 xi_e = dq - q_d_dot (n,).
        null_space_velocity: xnd_dot of (18) (r,).
        null_space_velocity_error: xi_n = x_n_dot - xnd_dot (r,).
        dissipation: nu^T K nu of (32), counting only the applied task axes of u_d.
        kinetic_storage: 1/2 xi_e^T M_e xi_e, the first term of (27).
        control_storage: 1/2 w_pc |p_ec|^2 + w_rc phi(R_ec) of (27).
        objective_value: H(q) of the secondary objective (NaN without one).
        manipulability: sqrt(det(J_b J_b^T)).
        condition_number: cond(J_b), which bounds how close J_e is to singular.
        extended: The extended task space of this step. Its ``inverse_rate`` is formed when
            first read (the step needs only its product with x_ed_dot), and so are the J_n_dot
            rows of ``jacobian_rate`` for the dynamic J_n with r > 1 (from M and C stored in
            ``packed``; the step needs only J_n_dot times vectors).
    """

    __slots__ = ("packed", "n", "m", "_layout", "_extended")

    _fields = (
        "torque", "estimator_input", "estimate_velocity", "control_error", "estimation_error", "velocity_error",
        "desired_velocity", "desired_acceleration", "desired_joint_velocity", "desired_joint_acceleration",
        "joint_velocity_error",
        "null_space_velocity", "null_space_velocity_error", "dissipation", "kinetic_storage", "control_storage",
        "objective_value", "manipulability", "condition_number", "extended",
    )

    torque = _Field()
    estimator_input = _Field()
    estimate_velocity = _Field()
    control_error = _Field()
    estimation_error = _Field()
    velocity_error = _Field()
    desired_velocity = _Field()
    desired_acceleration = _Field()
    desired_joint_velocity = _Field()
    desired_joint_acceleration = _Field()
    joint_velocity_error = _Field()
    null_space_velocity = _Field()
    null_space_velocity_error = _Field()
    dissipation = _Field()
    kinetic_storage = _Field()
    control_storage = _Field()
    objective_value = _Field()
    manipulability = _Field()
    condition_number = _Field()

    def __init__(self, packed: np.ndarray, n: int, m: int):
        self.packed = packed
        self.n, self.m = n, m
        self._layout = output_layout(n, m)
        self._extended = None

    @classmethod
    def wrap(cls, packed: np.ndarray, n: int, m: int, lay: Layout) -> ControlOutput:
        """``ControlOutput(packed, n, m)`` with its layout already at hand (the real-time path)."""
        out = cls.__new__(cls)
        out.packed = packed
        out._layout = lay
        out.n = n
        out.m = m
        out._extended = None
        return out

    @staticmethod
    def layout(n: int, m: int) -> Layout:
        """name -> (start, stop, shape) of every quantity in ``packed`` (control/layout.py)."""
        return output_layout(n, m)

    @staticmethod
    def size(n: int, m: int) -> int:
        """Length of the packed array for n joints and m task axes."""
        return output_layout(n, m).size

    @classmethod
    def from_fields(cls, **fields) -> ControlOutput:
        """Pack named quantities (every attribute of the class, ``extended`` included).

        ``null_space_velocity`` and its error are the tails of ``desired_velocity`` and
        ``velocity_error`` by definition; values given for them are not stored.
        ``manipulability`` and ``condition_number`` follow from the singular values of
        ``extended`` unless given.
        """
        ext: ExtendedTaskSpace = fields.pop("extended")
        n, m = ext.jacobian.shape[0], ext.m
        values = dict(fields, **{name: getattr(ext, name) for name in ExtendedTaskSpace._fields if name != "m"})
        s = ext.singular_values
        values.setdefault("manipulability", math.prod(s.tolist()))
        values.setdefault("condition_number", float(s[0] / s[-1]) if s[-1] > 0.0 else math.inf)
        # M and C are stored only by the compiled step, when it leaves the rows of J_n_dot out.
        for name in ("inertia", "coriolis", "rate_pending"):
            values.pop(name, None)
        try:
            packed = output_layout(n, m).pack(values)
        except KeyError as exc:
            raise TypeError(f"ControlOutput.from_fields is missing {exc.args[0]!r}") from None
        out = cls(packed, n, m)
        out._extended = ext
        return out

    @property
    def extended(self) -> ExtendedTaskSpace:
        ext = self._extended
        if ext is None:
            get = self._get
            J_e_inv, J_e_dot = get("inverse"), get("jacobian_rate")
            Z, Z_dot = get("basis"), get("basis_rate")
            if self.packed[self._layout["rate_pending"].start] == 1.0:
                # The step left the rows of J_n_dot out (dynamic J_n, r > 1): form them here.
                C = get("coriolis")
                J_e_dot = J_e_dot.copy()
                J_e_dot[self.m :] = dynamically_consistent_jacobian(Z, Z_dot, get("inertia"), C + C.T)[1]
            ext = self._extended = ExtendedTaskSpace(
                get("jacobian"), J_e_dot, J_e_inv, -(J_e_inv @ J_e_dot @ J_e_inv),  # (16)
                Z, Z_dot, get("singular_values"), self.m,
            )
        return ext

    def _get(self, key: str) -> np.ndarray:
        a, b, shape = self._layout[key]
        return self.packed[a:b].reshape(shape)

    def _asdict(self) -> dict:
        return {name: getattr(self, name) for name in self._fields}

    def __repr__(self) -> str:
        return (
            f"ControlOutput(n={self.n}, m={self.m}, torque={np.array2string(self.torque, precision=4)}, "
            f"dissipation={self.dissipation:.6g}, condition_number={self.condition_number:.4g})"
        )
