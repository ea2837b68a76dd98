"""The packed arrays a controller step shares with its compiled twin, each described once by name.

Four arrays cross the border between the numpy code and the compiled code:

- the **output** of one evaluation (``ControlOutput.packed``): every vector and scalar of the
  law, then the extended task space (``OUTPUT_FIELDS``; the recorder copies the head);
- the **float plan** (``PLAN_FLOAT_FIELDS``): gains, g_d^-1, the feature points, the objective's
  data, the constants of the law for the current settings;
- the **int plan** (``PLAN_INT_FIELDS``): sizes, flags, the task axes, the limited joints, and,
  first, the **directory**: the start of every field of all four arrays;
- the **given** vector (``GIVEN_FIELDS``): what Python evaluates and hands in (e_e of another
  estimator, h, dh/dt and H of an objective the compiled code does not evaluate).

Each is a ``Layout``: name -> ``Slot(start, stop, shape)`` for given sizes (n joints, m task
axes, r = n - m, k feature points, l limited joints, p posture entries, c = n or 0 columns
of the manipulability objective's zero pairs). The compiled code
reads no offset of its own: it reads the directory, at the positions the slot enums below
name (``OutputSlot.torque`` ...). The enums are fixed when this module is imported, the
starts when a layout is built; so a field added to a layout (anywhere, even in a test) moves
the starts, and the compiled code follows. ``FINGERPRINT`` (of the enums) sits at the head of
every directory, naming the layout a plan was packed for; a numba cache older than a change of
the enums never runs (``compiled/`` drops it on import, this file being among its sources).
"""

from __future__ import annotations

import functools
import math
import zlib
from collections.abc import Mapping
from enum import IntEnum
from typing import NamedTuple

import numpy as np

__all__ = [
    "DIRECTORY_SIZE",
    "FINGERPRINT",
    "FINGERPRINT_AT",
    "GIVEN_FIELDS",
    "OUTPUT_EXTENDED",
    "OUTPUT_FIELDS",
    "OUTPUT_RECORDED",
    "OUTPUT_TAILS",
    "PLAN_FLOAT_FIELDS",
    "PLAN_INT_FIELDS",
    "Direction",
    "Field",
    "FloatSlot",
    "GivenSlot",
    "IntSlot",
    "Layout",
    "OutputSlot",
    "Slot",
    "directory",
    "given_layout",
    "output_layout",
    "plan_layouts",
]


class Field(NamedTuple):
    """One named quantity of a packed array.

    Attributes:
        name: Its name (the attribute of ``ControlOutput``, the key of the layout).
        shape: Its shape, each entry a number or a size name ("n", "m", "r", "k", "l", "p", "c");
            () for a float.
        fill: What ``Layout.pack`` stores when no value is given (None: a value is required).
    """

    name: str
    shape: tuple = ()
    fill: float | None = None


class Slot(NamedTuple):
    """Where a field sits: ``packed[start:stop]``, of ``shape`` (None for a float)."""

    start: int
    stop: int
    shape: tuple | None


class Layout(Mapping):
    """Fields packed one after the other into one array: name -> ``Slot``.

    ``tails`` are views into other fields (name -> (field, first entry as a size name)):
    they take no room of their own. ``size`` is the length of the array, ``head`` the end of
    the ``recorded`` fields, which come first.
    """

    def __init__(self, fields, sizes: Mapping[str, int], tails: Mapping | None = None, recorded: int | None = None):
        self.fields = tuple(fields)
        self.sizes = dict(sizes)
        slots, o = {}, 0
        for field in self.fields:
            shape = tuple(self.sizes[d] if isinstance(d, str) else int(d) for d in field.shape)
            size = math.prod(shape)
            slots[field.name] = Slot(o, o + size, shape if shape else None)
            o += size
        self.size = o
        for name, (of, first) in (tails or {}).items():
            start, stop, _ = slots[of]
            slots[name] = Slot(start + self.sizes[first], stop, (stop - start - self.sizes[first],))
        self._slots = slots
        count = len(self.fields) if recorded is None else recorded
        self.head = slots[self.fields[count - 1].name].stop if count else 0
        self._packing = None

    def __getitem__(self, name: str) -> Slot:
        if name == "size":  # the two extents, as ``(0, end, None)``
            return Slot(0, self.size, None)
        if name == "head":
            return Slot(0, self.head, None)
        return self._slots[name]

    def __iter__(self):
        return iter(self._slots)

    def __len__(self) -> int:
        return len(self._slots)

    def view(self, packed: np.ndarray, name: str):
        """The field ``name`` of ``packed``: a view (reshaped) for an array, a float for a scalar."""
        start, stop, shape = self._slots[name]
        return float(packed[start]) if shape is None else packed[start:stop].reshape(shape)

    def pack(self, values: Mapping, dtype=float) -> np.ndarray:
        """One array of every field from ``values`` (name -> value), ``fill`` where absent.

        Raises KeyError naming the first field that has neither.
        """
        if self._packing is None:
            # Runs of consecutive scalars are packed by one np.array call.
            order = []
            for field in self.fields:
                if not field.shape and field.fill is None:
                    if order and isinstance(order[-1], list):
                        order[-1].append(field.name)
                    else:
                        order.append([field.name])
                else:
                    order.append(field)
            self._packing = order
        parts = []
        for entry in self._packing:
            if isinstance(entry, list):
                parts.append(np.array([values[name] for name in entry], dtype=dtype))
                continue
            value = values.get(entry.name)
            if value is None:
                if entry.fill is None:
                    raise KeyError(entry.name)
                start, stop, _ = self._slots[entry.name]
                parts.append(np.full(stop - start, entry.fill, dtype=dtype))
            else:
                parts.append(np.asarray(value, dtype=dtype).reshape(-1))
        return np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)


# ---------------------------------------------------------------------- the output of one step
#: The vectors and scalars of one evaluation: what a recorder copies per sample (the head).
OUTPUT_RECORDED = (
    Field("torque", ("n",)),  # tau of (20), (23) [N m]
    Field("estimator_input", (6,)),  # u_e of (31)
    Field("estimate_velocity", (6,)),  # V_bar of (5)
    Field("control_error", (6,)),  # e_c of (8)
    Field("estimation_error", (6,)),  # e_e of (6)
    Field("velocity_error", ("n",)),  # xi_e
    Field("desired_velocity", ("n",)),  # x_ed_dot of (17)
    Field("desired_acceleration", ("n",)),  # x_ed_ddot
    Field("desired_joint_velocity", ("n",)),  # q_d_dot = J_e^-1 x_ed_dot
    Field("joint_velocity_error", ("n",)),  # dq - q_d_dot
    Field("dissipation"),  # nu^T K nu of (32)
    Field("kinetic_storage"),  # 1/2 xi_e^T M_e xi_e of (27)
    Field("control_storage"),  # 1/2 w_pc |p_ec|^2 + w_rc phi(R_ec) of (27)
    Field("objective_value"),  # H(q)
    Field("manipulability"),  # sqrt(det(J_b J_b^T))
    Field("condition_number"),  # cond(J_b)
)
#: The extended task space (without d/dt J_e^-1, which ``ControlOutput.extended`` forms on
#: demand), and M and C for the rows of J_n_dot the compiled step leaves out when
#: ``rate_pending`` is 1 (the dynamic J_n with r > 1).
OUTPUT_EXTENDED = (
    Field("singular_values", ("m",)),
    Field("jacobian", ("n", "n")),
    Field("jacobian_rate", ("n", "n")),
    Field("inverse", ("n", "n")),
    Field("basis", ("r", "n")),
    Field("basis_rate", ("r", "n")),
    Field("inertia", ("n", "n"), fill=math.nan),
    Field("coriolis", ("n", "n"), fill=math.nan),
    Field("desired_joint_acceleration", ("n",)),  # q_d_ddot = d/dt (J_e^-1 x_ed_dot), for the regressor
    Field("rate_pending", (), fill=0.0),
)
OUTPUT_FIELDS = OUTPUT_RECORDED + OUTPUT_EXTENDED
#: Views into other fields: xnd_dot of (18) and xi_n are the null-space tails of x_ed_dot and xi_e.
OUTPUT_TAILS = {"null_space_velocity": ("desired_velocity", "m"), "null_space_velocity_error": ("velocity_error", "m")}


@functools.lru_cache(maxsize=64)
def output_layout(n: int, m: int) -> Layout:
    """The packed output of one step for n joints and m task axes (cached: call
    ``output_layout.cache_clear()`` after changing ``OUTPUT_FIELDS``)."""
    return Layout(OUTPUT_FIELDS, {"n": n, "m": m, "r": n - m}, OUTPUT_TAILS, len(OUTPUT_RECORDED))


# ---------------------------------------------------------------------- the plans of the compiled step
#: The float constants of the law.
PLAN_FLOAT_FIELDS = (
    Field("w_pc"),  # the translational weight of W_c
    Field("w_rc"),  # the rotational weight of W_c
    Field("focal_length"),  # lambda of the camera
    Field("sign"),  # +1 for a camera looking along +z, -1 along -z
    Field("condition_limit"),  # the ceiling on cond(J_b)
    Field("secondary_gain"),  # K_2nd of (18)
    Field("reference_inverse", (4, 4)),  # g_d^-1
    Field("minus_adjoint_transpose", (6, 6)),  # -Ad(g_d^-1)^T: nu_c = -Ad^T W_c e_c
    Field("control_map", ("m", 6)),  # G: u_d = G e_c on the task axes
    Field("control_weight", (6,)),  # diag W_c
    Field("estimation_weight", (6,)),  # diag W_e
    Field("minus_estimation_gain", (6,)),  # -diag K_e
    Field("task_control_gain", ("m",)),  # diag K_c on the task axes
    Field("velocity_gain", ("n",)),  # diag K_xi
    Field("points", ("k", 4)),  # the feature points, homogeneous, in the object frame
    Field("minus_skew", ("k", 3, 3)),  # -[p]x of each point
    Field("posture", ("p",)),  # q_ref of the posture objective (p = n, else 0)
    Field("limit_lower", ("l",)),  # the joint-limit objective: lower limits of the limited joints
    Field("limit_upper", ("l",)),  # upper limits
    Field("limit_margin", ("l",)),  # delta
)
#: The integer plan: the directory, sizes and flags (0 or 1), then the index arrays.
PLAN_INT_FIELDS = (
    Field("directory", ("d",)),  # the start of every field of the four arrays (``directory``)
    Field("n"),
    Field("m"),
    Field("k"),
    Field("dynamic"),  # J_n = (Z M Z^T)^-1 Z M (else Z)
    Field("inertia_shaped"),  # K_xi acts through M (one scalar gain)
    Field("image"),  # e_e from the linearized image estimate (else given)
    Field("direction"),  # how h enters xnd_dot (``Direction``)
    Field("active"),  # a secondary objective acts
    Field("objective"),  # the objective's kind (tasks.OBJECTIVE_*)
    Field("limited"),  # l, the number of limited joints
    Field("axes", ("m",)),  # the task axes in [vx, vy, vz, wx, wy, wz]
    Field("q_index", ("l",)),  # the limited joints' entries in q
    Field("v_index", ("l",)),  # and in dq
    Field("zero_pairs", ("c", "c")),  # the manipulability objective: 1 where d J_j / d q_k = 0 (c = n, else 0)
)
#: What Python hands in: e_e (another estimator), and h, dh/dt, H of another objective.
GIVEN_FIELDS = (
    Field("estimation_error", (6,), fill=0.0),
    Field("gradient", ("n",), fill=0.0),
    Field("gradient_rate", ("n",), fill=0.0),
    Field("objective_value", (), fill=math.nan),
)


class Direction(IntEnum):
    """The ``direction`` of the int plan, ``PassivityController.secondary_direction``: xnd_dot =
    K_2nd Z h (projected), K_2nd J_n h (paper) or K_2nd (Z M Z^T)^-1 Z h (inertia)."""

    projected = 0
    paper = 1
    inertia = 2


def _slots(name: str, fields, start: int) -> type[IntEnum]:
    return IntEnum(name, [(field, start + i) for i, field in enumerate(fields)])


#: Where the directory keeps the fingerprint of the enums below.
FINGERPRINT_AT = 0
#: Positions in the directory of the starts of each array's fields.
OutputSlot = _slots("OutputSlot", [f.name for f in OUTPUT_FIELDS] + list(OUTPUT_TAILS), FINGERPRINT_AT + 1)
FloatSlot = _slots("FloatSlot", [f.name for f in PLAN_FLOAT_FIELDS], max(OutputSlot) + 1)
IntSlot = _slots("IntSlot", [f.name for f in PLAN_INT_FIELDS], max(FloatSlot) + 1)
GivenSlot = _slots("GivenSlot", [f.name for f in GIVEN_FIELDS], max(IntSlot) + 1)
DIRECTORY_SIZE = max(GivenSlot) + 1
#: Of the enums' names and positions: which layout a plan was packed for (its directory's head).
FINGERPRINT = zlib.crc32(
    "|".join(f"{e.__name__}.{s.name}={int(s)}" for e in (OutputSlot, FloatSlot, IntSlot, GivenSlot, Direction)
             for s in e).encode()
)


def directory(output: Layout, floats: Layout | None = None, ints: Layout | None = None,
              given: Layout | None = None) -> np.ndarray:
    """The start of every field at the position its slot names (int64, ``DIRECTORY_SIZE``),
    -1 for the arrays not given; the fingerprint first."""
    out = np.full(DIRECTORY_SIZE, -1, dtype=np.int64)
    out[FINGERPRINT_AT] = FINGERPRINT
    for enum, lay in ((OutputSlot, output), (FloatSlot, floats), (IntSlot, ints), (GivenSlot, given)):
        if lay is not None:
            for slot in enum:
                out[slot] = lay[slot.name].start
    return out


def plan_layouts(n: int, m: int, k: int, l: int, p: int, c: int = 0) -> tuple[Layout, Layout]:
    """(float plan, int plan) for n joints, m task axes, k feature points, l limited joints,
    a posture of p entries and c columns of zero pairs (the manipulability objective)."""
    sizes = {"n": n, "m": m, "r": n - m, "k": k, "l": l, "p": p, "c": c, "d": DIRECTORY_SIZE}
    return Layout(PLAN_FLOAT_FIELDS, sizes), Layout(PLAN_INT_FIELDS, sizes)


@functools.lru_cache(maxsize=64)
def given_layout(n: int) -> Layout:
    """The given vector for n joints."""
    return Layout(GIVEN_FIELDS, {"n": n})
