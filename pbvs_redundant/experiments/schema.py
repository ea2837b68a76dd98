"""The experiment schema as typed models: ``ExperimentConfig`` and its sections.

Each section is a frozen pydantic model with ``extra="forbid"``; the valid choices of a key
are the constants of the module that implements them (``NULL_SPACE_METHODS``,
``SECONDARY_DIRECTIONS``, ...). The leaf checks (``number``, ``vector``, ``text``, ...) are
the package's own, so that a refused value reads ``controller.K_c: expected 6 numbers, got
5`` rather than pydantic's text; ``config_error`` turns a ``ValidationError`` into that one
line, with the key path built from the error's location.

Validated configs are read by attribute (``config.controller.K_c``). For code and
notebooks that index the plain dict the config used to be, every model also answers
``config["controller"]["K_c"]``, ``.get`` and ``in``, and compares equal to its plain data
(``to_dict()``, what ``config.resolved.yaml`` and ``result.metadata["config"]`` hold).
"""

from __future__ import annotations

import datetime
import functools
import math
import os
import re
import sys
import types
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import numpy as np
from annotated_types import Ge, Gt, Le, Len
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_serializer,
    model_validator,
)

from ..camera import OPTICAL_AXES
from ..control.adaptation import ADAPTED_LINKS
from ..control.estimator import ESTIMATOR_TYPES
from ..control.null_space import NULL_SPACE_METHODS
from ..control.passivity import SECONDARY_DIRECTIONS
from ..exceptions import ConfigError
from ..obstacles import Wall
from ..robot import AXIS_NAMES, BASE_JOINTS
from ..simulation.continuous import SIMULATION_MODES
from ..target import MOTION_TYPES
from ..tasks import JointLimitObjective, ManipulabilityObjective, PostureObjective

__all__ = [
    "CameraConfig",
    "ControllerConfig",
    "Doc",
    "EstimatorConfig",
    "ExperimentConfig",
    "Invalid",
    "ObstacleConfig",
    "Pose",
    "RobotConfig",
    "SimulationConfig",
    "TargetConfig",
    "config_error",
    "json_schema",
    "validate_part",
]

#: ``controller.type``: the passivity-based law of (23) + (31), or the classical baseline.
CONTROLLER_TYPES = ("passivity", "kinematic_pbvs")
#: ``secondary.type``: none, or the ``name`` of an objective of ``pbvs_redundant.tasks``.
SECONDARY_TYPES = (
    "none",
    PostureObjective.name,
    ManipulabilityObjective.name,
    JointLimitObjective.name,
)
#: ``disturbance.type``: tau_d(t) as ``build.build_disturbance`` makes it.
DISTURBANCE_TYPES = ("none", "constant", "sinusoid", "step")
OBSTACLE_TYPES = (Wall.kind,)
#: ``plant.engine``: what integrates the arm's motion (the controller always uses Pinocchio).
PLANT_ENGINES = ("pinocchio", "mujoco")
#: ``camera.model``: the pinhole projection of the points, or MuJoCo-rendered pixels and a detector.
CAMERA_MODELS = ("ideal", "rendered")
#: ``plant.torque_limits`` words: the URDF's effort limits, or none.
TORQUE_LIMIT_WORDS = ("model", "none")
#: ``plant.joint_damping`` / ``joint_friction``: the word for "the URDF's <dynamics> values".
URDF_VALUES = "urdf"
#: ``adaptation.gain`` when it is left out: k of Gamma = k diag(weights) per link (docs/configuration.md).
DEFAULT_ADAPTATION_GAIN = 1.0
#: ``camera.resolution`` when it is left out [px].
DEFAULT_RESOLUTION = [640, 480]

#: The feature points a ``target.marker`` gives: its four corners.
MARKER_CORNERS = 4
#: Feature points used when ``target.points`` is omitted: a 0.1 m square [m].
DEFAULT_POINTS = [[0.05, 0.05, 0.0], [-0.05, 0.05, 0.0], [-0.05, -0.05, 0.0], [0.05, -0.05, 0.0]]

# PyYAML follows YAML 1.1, where "1e-3" (no dot) is a string, not a float. Numbers written
# that way are accepted; anything else that is not a number is refused.
_FLOAT_TEXT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
_FLOAT_MAX = sys.float_info.max


# ---------------------------------------------------------------------------- leaf checks
class Invalid(ValueError):
    """A value refused by a check: ``message``, and the key path ``at`` below the value checked."""

    def __init__(self, message: str, at: tuple = ()):
        super().__init__(message)
        self.message = message
        self.at = tuple(at)


def describe(value) -> str:
    """``repr(value)``, cut to 60 characters."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def number(value, *, positive=False, nonnegative=False, integer=False) -> float | int:
    """A finite number (a float, or an int when ``integer``); YAML 1.1 ``"1e-3"`` text accepted."""
    if isinstance(value, bool) or value is None:
        raise Invalid(f"expected a number, got {describe(value)}")
    if isinstance(value, str):
        if not _FLOAT_TEXT.match(value.strip()):
            raise Invalid(f"expected a number, got {describe(value)}")
        value = float(value)
    if not isinstance(value, (int, float)):
        raise Invalid(f"expected a number, got {describe(value)}")
    value = float(value) if not isinstance(value, int) else value
    if isinstance(value, int) and not -_FLOAT_MAX <= value <= _FLOAT_MAX:
        # float() of such an integer is an OverflowError, and numpy makes it inf.
        raise Invalid(
            f"the integer {describe(value)} ({len(str(abs(value)))} digits) is beyond the "
            f"range of a float (magnitude up to {_FLOAT_MAX:.3g})"
        )
    if isinstance(value, float) and math.isnan(value):
        raise Invalid("expected a finite number, got NaN")
    if isinstance(value, float) and math.isinf(value):
        raise Invalid(f"expected a finite number, got {value}")
    if integer:
        if isinstance(value, float) and not value.is_integer():
            raise Invalid(f"expected an integer, got {value}")
        value = int(value)
    if positive and not value > 0:
        raise Invalid(f"expected a positive number, got {value}")
    if nonnegative and not value >= 0:
        raise Invalid(f"expected a number >= 0, got {value}")
    return value if integer else float(value)


def vector(
    value, *, size: int | None = None, scalar=False, positive=False, nonnegative=False, what="numbers"
) -> float | list[float]:
    """A list of ``size`` finite numbers (any length for None), or one number when ``scalar``."""
    if scalar and not isinstance(value, (list, tuple)):
        return number(value, positive=positive, nonnegative=nonnegative)
    if not isinstance(value, (list, tuple)):
        many = f"a list of {what}" if size is None else f"{size} {what}"
        expect = f"a number or a list of {size} {what}" if scalar else many
        raise Invalid(f"expected {expect}, got {describe(value)}")
    if size is not None and len(value) != size:
        raise Invalid(f"expected {size} {what}, got {len(value)}")
    out = []
    for i, v in enumerate(value):
        try:
            out.append(number(v, positive=positive, nonnegative=nonnegative))
        except Invalid as exc:
            raise Invalid(exc.message, (i, *exc.at)) from None
    return out


def nonzero(value) -> list[float]:
    """3 numbers, not all zero."""
    value = vector(value, size=3)
    if sum(a * a for a in value) == 0.0:
        raise Invalid("expected a nonzero vector")
    return value


def text(value, *, choices=None) -> str:
    """Text (one of ``choices`` if given); a date read from YAML elsewhere is refused."""
    if isinstance(value, (datetime.date, datetime.time)):
        raise Invalid(f"expected text, got the date {value}; quote it to make it text")
    if not isinstance(value, str):
        raise Invalid(f"expected text, got {describe(value)}")
    if choices is not None and value not in choices:
        raise Invalid(f"{value!r} is not one of {', '.join(choices)}")
    return value


def text_list(value) -> list[str]:
    if not isinstance(value, (list, tuple)):
        raise Invalid(f"expected a list of names, got {describe(value)}")
    out = []
    for i, v in enumerate(value):
        try:
            out.append(text(v))
        except Invalid as exc:
            raise Invalid(exc.message, (i,)) from None
    return out


def flag(value) -> bool:
    if not isinstance(value, bool):
        raise Invalid(f"expected true or false, got {describe(value)}")
    return value


def _task_axes(value) -> list[str]:
    axes = text_list(value)
    for i, axis in enumerate(axes):
        try:
            text(axis, choices=AXIS_NAMES)
        except Invalid as exc:
            raise Invalid(exc.message, (i,)) from None
    if len(set(axes)) != len(axes) or not axes:
        raise Invalid(f"expected distinct axes among {', '.join(AXIS_NAMES)}, got {axes}")
    return [a for a in AXIS_NAMES if a in axes]


def _points(value) -> list[list[float]]:
    if not isinstance(value, (list, tuple)) or len(value) < 4:
        n = len(value) if isinstance(value, (list, tuple)) else describe(value)
        raise Invalid(f"expected a list of at least 4 points [x, y, z], got {n}")
    out = []
    for i, p in enumerate(value):
        try:
            out.append(vector(p, size=3))
        except Invalid as exc:
            raise Invalid(exc.message, (i, *exc.at)) from None
    return out


def _margin(value) -> float:
    margin = number(value, positive=True)
    if margin > 0.5:
        raise Invalid(f"expected a fraction of the joint range in (0, 0.5], got {margin}")
    return margin


# ---------------------------------------------------------------------------- types
@dataclass(frozen=True)
class Doc:
    """How docs/configuration.md shows a key: its type and default, where the model's own
    would say less (``"n numbers"``, ``"the reference"``)."""

    type: str | None = None
    default: str | None = None


def _check(func, **kwargs) -> BeforeValidator:
    return BeforeValidator(functools.partial(func, **kwargs) if kwargs else func)


Number = Annotated[float, _check(number), Doc("number")]
Positive = Annotated[float, Gt(0), _check(number, positive=True), Doc("positive number")]
NonNegative = Annotated[float, Ge(0), _check(number, nonnegative=True), Doc("number >= 0")]
PositiveInt = Annotated[int, Gt(0), _check(number, integer=True, positive=True), Doc("positive integer")]
NonNegativeInt = Annotated[int, Ge(0), _check(number, integer=True, nonnegative=True), Doc("integer >= 0")]
Vector = Annotated[list[float], _check(vector), Doc("list of numbers")]
Vec3 = Annotated[list[float], Len(3, 3), _check(vector, size=3), Doc("3 numbers")]
NonzeroVec3 = Annotated[list[float], Len(3, 3), _check(nonzero), Doc("3 numbers, nonzero")]
Text = Annotated[str, _check(text), Doc("text")]
Flag = Annotated[bool, _check(flag), Doc("bool")]
Names = Annotated[list[str], _check(text_list), Doc("list of text")]
_PositiveFloat = Annotated[float, Gt(0)]


def Choice(choices: tuple[str, ...]):  # noqa: N802 (a type)
    """One of ``choices`` (a module's constant), refused with the list of them."""
    return Annotated[Literal[choices], _check(text, choices=choices)]


def Gain(size: int | None):  # noqa: N802 (a type)
    """A positive scalar (times the identity) or ``size`` positive numbers (the diagonal)."""
    many = list[_PositiveFloat] if size is None else Annotated[list[_PositiveFloat], Len(size, size)]
    doc = "number or n numbers" if size is None else f"number or {size} numbers"
    return Annotated[
        _PositiveFloat | many, _check(vector, size=size, scalar=True, positive=True), Doc(doc)
    ]


# ---------------------------------------------------------------------------- sections
class Section(BaseModel):
    """A mapping of the config: unknown keys refused, frozen, readable as a mapping too.

    ``null`` counts as absent (the key takes its default); keys must be text.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _prepare(cls, data):
        if isinstance(data, BaseModel):
            return data
        if not isinstance(data, Mapping):
            raise Invalid(f"expected a mapping of keys to values, got {describe(data)}")
        for key in data:
            if not isinstance(key, str):
                raise Invalid(f"keys must be text, got {describe(key)}")
        cls._check_raw(data)
        fields = cls.model_fields
        # An unknown key stays, null or not, to be refused by name.
        return cls._fill({k: v for k, v in data.items() if v is not None or k not in fields})

    @classmethod
    def _check_raw(cls, data: Mapping) -> None:
        """Checks of the raw mapping that come before its keys are checked."""

    @classmethod
    def _fill(cls, data: dict) -> dict:
        """The mapping (nulls left out) with defaults that depend on other keys filled in."""
        return data

    def to_dict(self) -> dict:
        """The plain data (lists, numbers, text), as dumped to ``config.resolved.yaml``."""
        return self.model_dump(mode="json")

    # The mapping interface of the dict a validated config used to be.
    def __getitem__(self, key: str):
        if isinstance(key, str) and key in self.keys():
            return getattr(self, key)
        raise KeyError(key)

    def get(self, key: str, default=None):
        return getattr(self, key) if key in self.keys() else default

    def keys(self) -> list[str]:
        return list(type(self).model_fields)

    def __contains__(self, key) -> bool:
        return key in self.keys()

    def __eq__(self, other) -> bool:
        if isinstance(other, Mapping):
            return self.to_dict() == dict(other)
        return super().__eq__(other)

    __hash__ = None  # type: ignore[assignment]


class Pose(Section):
    """A pose {position, rpy} [m, rad]; rpy as ``pinocchio.rpy.rpyToMatrix``."""

    position: Annotated[Vec3, Field(description="position [m]")]
    rpy: Annotated[Vec3, Field(description="roll, pitch, yaw [rad]")] = [0.0, 0.0, 0.0]


class RobotConfig(Section):
    """The arm: a URDF file or an example-robot-data name (exactly one), and its start."""

    urdf: Annotated[
        Text | None,
        Doc("path", "—"),
        Field(description="URDF file, relative to the YAML file's folder (`~` expanded)"),
    ] = None
    example_robot_data: Annotated[
        Text | None,
        Doc("text", "—"),
        Field(description="a robot name from example-robot-data (`panda`, `ur5`, ...)"),
    ] = None
    camera_frame: Annotated[
        Text,
        Field(description="the frame the camera is fixed to (e.g. `camera`, `panda_hand_tcp`)"),
    ]
    base_joint: Annotated[
        Choice(BASE_JOINTS) | None,
        Field(
            description="an extra root joint (`px`, `py`, `pz`: a prismatic rail along x, y, z; "
            "`rx`, `ry`, `rz`: a revolute base)"
        ),
    ] = None
    locked_joints: Annotated[
        Names,
        Field(
            description="joints locked at their neutral value "
            "(e.g. `[panda_finger_joint1, panda_finger_joint2]`)"
        ),
    ] = []
    task_axes: Annotated[
        list[Literal[AXIS_NAMES]],
        _check(_task_axes),
        Doc("list of `vx vy vz wx wy wz`", "all six"),
        Field(
            description="camera twist components the task controls; the others must be "
            "unreachable for the arm (the planar arm: `[vx, vy, wz]`, m = 3)"
        ),
    ] = list(AXIS_NAMES)
    gravity: Annotated[Vec3, Field(description="world gravity [m/s^2]")] = [0.0, 0.0, -9.81]
    q0: Annotated[
        Vector,
        Doc("n (or nq) numbers"),
        Field(
            description="initial configuration [rad, m]; for continuous joints joint angles (nv) "
            "or configuration entries (nq)"
        ),
    ]
    dq0: Annotated[
        Vector | None,
        Doc("n numbers", "zeros"),
        Field(description="initial joint velocity [rad/s, m/s]"),
    ] = None
    # The plant's inertias (mass, first and second moments) times this; the controller
    # keeps the nominal model: 1.2 is a plant 20 % heavier than the controller believes.
    plant_mass_scale: Annotated[
        Positive,
        Field(
            description="every link inertia of the *simulated* arm (mass, centre-of-mass moment, "
            "rotational inertia) times this; the controller keeps the nominal model, so M, C, N "
            "of the plant are the nominal ones times the scale (`1.2`: the arm is 20 % heavier "
            "than the controller believes)"
        ),
    ] = 1.0

    @classmethod
    def _fill(cls, data: dict) -> dict:
        # After the keys: unknown and missing ones are reported first.
        keys_right = set(data) <= set(cls.model_fields) and {"camera_frame", "q0"} <= set(data)
        if keys_right and ("urdf" in data) == ("example_robot_data" in data):
            raise Invalid("give exactly one of urdf (a file) or example_robot_data (a robot name)")
        return data

    @field_validator("urdf")
    @classmethod
    def _urdf_file(cls, urdf: str | None, info: ValidationInfo) -> str | None:
        if urdf is None:
            return None
        base_dir = (info.context or {}).get("base_dir") or os.getcwd()
        urdf = os.path.normpath(os.path.join(base_dir, os.path.expanduser(urdf)))
        if not os.path.isfile(urdf):
            raise Invalid(f"file {urdf!r} does not exist")
        return urdf

    @model_serializer(mode="wrap")
    def _one_source(self, handler):
        data = handler(self)
        data.pop("urdf" if self.urdf is None else "example_robot_data", None)
        return data

    def keys(self) -> list[str]:
        drop = "urdf" if self.urdf is None else "example_robot_data"
        return [k for k in type(self).model_fields if k != drop]


#: The rendered camera's pixel side when neither ``pixel_size`` nor ``image_size`` is given [m]:
#: 640 of them make the 8.8 mm width of a 2/3" sensor.
DEFAULT_PIXEL_SIZE = 1.375e-5


class LightingChange(Section):
    """From ``time`` on, the rendered image's pixel values times ``scale``."""

    time: Annotated[NonNegative, Field(description="[s]")]
    scale: Annotated[Positive, Field(description="factor on every pixel value")]


class CameraConfig(Section):
    """The pinhole camera; ``rate``, ``latency``, ``pixel_noise`` and ``latency_compensation``
    act only in the sampled mode."""

    focal_length: Annotated[Positive, Field(description="lambda [m]")] = 0.01
    optical_axis: Annotated[
        Choice(OPTICAL_AXES),
        Field(description="the camera frame axis it looks along (the planar arm looks down: `-z`)"),
    ] = "+z"
    image_size: Annotated[
        Annotated[list[_PositiveFloat], Len(2, 2), _check(vector, size=2, positive=True)] | None,
        Doc("2 positive numbers or null"),
        Field(
            description="sensor width and height [m]; with it, features outside the image are "
            "refused at t = 0 (and, in the sampled mode, dropped when they leave it)"
        ),
    ] = None
    rate: Annotated[
        Positive | None,
        Field(description="sampled mode: images per second [Hz]; `null`: one image per control period"),
    ] = None
    latency: Annotated[
        NonNegative, Field(description="sampled mode: delay from capture to delivery [s]")
    ] = 0.0
    pixel_noise: Annotated[
        NonNegative,
        Field(
            description="sampled mode: standard deviation of Gaussian noise on each image "
            "coordinate [m] (with 6.9 um pixels, `7e-6` is one pixel), seeded by "
            "`simulation.seed`; needs `estimator.type: image`; with the rendered camera it is added "
            "to the detected corners"
        ),
    ] = 0.0
    latency_compensation: Annotated[
        Flag,
        Field(
            description="sampled mode: anchor each image with the camera pose at its capture time "
            "(timestamped images); `false`: an image counts as current when it arrives"
        ),
    ] = False
    model: Annotated[
        Choice(CAMERA_MODELS),
        Field(
            description="`ideal`: the pinhole projection of `target.points`; `rendered`: images "
            "rendered offscreen by MuJoCo (EGL, OSMesa as fallback; `MUJOCO_GL` honoured) and the "
            "corners of `target.marker` found in them by OpenCV (sampled mode only)"
        ),
    ] = "ideal"
    resolution: Annotated[
        Annotated[list[int], Len(2, 2), _check(vector, size=2, positive=True)],
        Doc("2 positive integers", "`[640, 480]`"),
        Field(description="rendered camera: width and height [px]"),
    ] = DEFAULT_RESOLUTION
    pixel_size: Annotated[
        Positive | None,
        Doc("positive number", "`image_size` / `resolution`, else 1.375e-5"),
        Field(
            description="rendered camera: the side of one pixel on the sensor [m]; with "
            "`focal_length` it fixes the intrinsics (f / pixel_size pixels)"
        ),
    ] = None
    exposure_noise: Annotated[
        NonNegative,
        Field(
            description="rendered camera: standard deviation of Gaussian noise on each pixel "
            "value [grey levels of 255], seeded by `simulation.seed`"
        ),
    ] = 0.0
    lighting: Annotated[
        list[LightingChange],
        Doc("list of `{time, scale}`"),
        Field(
            description="rendered camera: exposure changes; from `time` [s] on, every pixel value "
            "is multiplied by `scale` (clipped to 255)"
        ),
    ] = []

    @field_validator("resolution", mode="before")
    @classmethod
    def _whole_pixels(cls, value):
        value = vector(value, size=2, positive=True, what="positive integers")
        for i, v in enumerate(value):
            if not float(v).is_integer():
                raise Invalid(f"expected a whole number of pixels, got {v}", (i,))
        return [int(v) for v in value]

    @field_validator("lighting")
    @classmethod
    def _in_time_order(cls, changes):
        times = [c.time for c in changes]
        if times != sorted(times):
            raise Invalid(f"expected the changes in time order, got times {times}")
        return changes

    def sensor_pixel_size(self) -> float:
        """The pixel side [m] of the rendered camera: given, or the sensor over the resolution."""
        if self.pixel_size is not None:
            return self.pixel_size
        if self.image_size is not None:
            return self.image_size[0] / self.resolution[0]
        return DEFAULT_PIXEL_SIZE


def _duration_field():
    return Field(description="[s]; `null`: never stops")


def _time_scale_field():
    return Field(
        description="the same path played that many times faster (velocities times it, "
        "`duration` divided by it)"
    )


class StaticMotion(Section):
    """The target stays where it starts."""

    type: Literal["static"] = "static"


class LineMotion(Section):
    """A straight line at constant world velocity while turning at a constant world angular
    velocity, then rest (Section IV)."""

    type: Literal["line"]
    velocity: Annotated[Vec3, Field(description="world velocity [m/s]")]
    angular_velocity: Annotated[Vec3, Field(description="world angular velocity [rad/s]")] = [0.0, 0.0, 0.0]
    duration: Annotated[Positive | None, _duration_field()] = None
    time_scale: Annotated[Positive, _time_scale_field()] = 1.0


class CircleMotion(Section):
    """The target origin runs on a circle through its start point, optionally spinning."""

    type: Literal["circle"]
    radius: Annotated[Positive, Field(description="[m]")]
    angular_rate: Annotated[Number, Field(description="[rad/s]")]
    axis: Annotated[NonzeroVec3, Field(description="axis of the circle, world frame")] = [0.0, 0.0, 1.0]
    start_direction: Annotated[
        Vec3 | None, Doc(default="perpendicular to the axis"), Field(description="from the centre to the start")
    ] = None
    spin: Annotated[Vec3, Field(description="world angular velocity of the target [rad/s]")] = [0.0, 0.0, 0.0]
    duration: Annotated[Positive | None, _duration_field()] = None
    time_scale: Annotated[Positive, _time_scale_field()] = 1.0


def _tagged(types: tuple[str, ...], classes: tuple, default: str, what: str):
    """A mapping whose ``type`` (default ``default``, one of ``types``) picks its model."""
    assert tuple(c.model_fields["type"].annotation.__args__[0] for c in classes) == types

    def kind(value):
        return value.get("type", default) if isinstance(value, Mapping) else getattr(value, "type", None)

    def check(value):
        if isinstance(value, Mapping):
            try:
                text(value.get("type", default), choices=types)
            except Invalid as exc:
                raise Invalid(exc.message, ("type",)) from None
        elif not isinstance(value, BaseModel):
            raise Invalid(f"expected a mapping of keys to values, got {describe(value)}")
        return value

    union = Union[tuple(Annotated[c, Tag(t)] for c, t in zip(classes, types, strict=True))]  # noqa: UP007
    return Annotated[union, Discriminator(kind), BeforeValidator(check), Doc(what)]


Motion = _tagged(MOTION_TYPES, (StaticMotion, LineMotion, CircleMotion), "static", "mapping")


class MarkerConfig(Section):
    """A square fiducial printed on the target's z = 0 plane, centred on its origin."""

    family: Annotated[
        Text,
        Field(
            description="`tag36h11` (AprilTag) or an ArUco dictionary such as `aruco_4x4_50`; "
            "the valid names are listed when one is refused"
        ),
    ]
    id: Annotated[NonNegativeInt, Field(description="the marker's id in its family")] = 0
    size: Annotated[Positive, Field(description="side of the black square [m]")] = 0.1


class TargetConfig(Section):
    """The target object: feature points (or a fiducial marker), pose at t = 0, motion."""

    points: Annotated[
        list[Annotated[list[float], Len(3, 3)]] | None,
        Len(4),
        _check(_points),
        Doc(
            "list of >= 4 `[x, y, z]`",
            "a 0.1 m square `[[0.05, 0.05, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0], [0.05, -0.05, 0]]`; "
            "with `marker`, its four corners",
        ),
        Field(description="feature points in the object frame [m]; distinct, not collinear"),
    ] = None
    marker: Annotated[
        MarkerConfig | None,
        Doc("mapping or null"),
        Field(
            description="a fiducial on the target: its four corners are the feature points (needed "
            "by `camera.model: rendered`)"
        ),
    ] = None
    # None only until ExperimentConfig fills it in: the reference pose.
    initial_pose: Annotated[
        Pose,
        Doc("pose", "`reference`"),
        Field(
            description="g_co at t = 0, in the camera frame at q0 (so the target is placed in "
            "front of the camera whatever the arm)",
            json_schema_extra=lambda schema: schema.pop("default", None),
        ),
    ] = None  # type: ignore[assignment]
    motion: Annotated[
        Motion,
        Doc(default="`{type: static}`"),
        Field(description="how the target moves in the world, below"),
    ] = StaticMotion()

    @classmethod
    def _fill(cls, data: dict) -> dict:
        if data.get("marker") is not None and "points" in data:
            raise Invalid(
                "the marker's four corners are the feature points; give target.points or "
                "target.marker, not both",
                ("points",),
            )
        if data.get("marker") is None and "points" not in data:
            data["points"] = DEFAULT_POINTS
        return data


class EstimatorConfig(Section):
    """How e_e is obtained, and g_bar_co(0)."""

    type: Annotated[
        Choice(ESTIMATOR_TYPES),
        Field(
            description="`image`: e_e from the image features by the linearized estimate of [4]; "
            "`exact`: the true g_ee (for checking the theory)"
        ),
    ] = "image"
    iterations: Annotated[
        NonNegativeInt,
        Field(description="Gauss-Newton refinements of the image estimate (0: the paper's linear step)"),
    ] = 0
    # None only until ExperimentConfig fills it in: the target's initial pose.
    initial_pose: Annotated[
        Pose,
        Doc("pose", "`target.initial_pose`"),
        Field(
            description="g_bar_co at t = 0. With dropped task axes the initial error must have no "
            "component along them",
            json_schema_extra=lambda schema: schema.pop("default", None),
        ),
    ] = None  # type: ignore[assignment]


class ControllerConfig(Section):
    """Gains of (23), (26), (31): a scalar (times the identity) or the full diagonal."""

    type: Annotated[
        Choice(CONTROLLER_TYPES),
        Field(
            description="`passivity`: the law of (23) + (31); `kinematic_pbvs`: the classical "
            "baseline, below"
        ),
    ] = "passivity"
    nullspace: Annotated[
        Choice(NULL_SPACE_METHODS),
        Field(
            description="J_n: `dynamic` = (Z M Z^T)^-1 Z M, the paper's decoupled choice; "
            "`svd` = the orthonormal basis Z"
        ),
    ] = "dynamic"
    # K_xi's and K_d's lengths are checked against the robot (config._check_against_robot).
    K_xi: Annotated[Gain(None), Field(description="K_xi of (31) on xi_e")] = 20.0
    K_c: Annotated[Gain(6), Field(description="K_c of (31) on the control-error output")] = 100.0
    K_e: Annotated[Gain(6), Field(description="K_e of (31) on the estimation-error output")] = 50.0
    W_c: Annotated[
        Gain(2), Doc("number or `[w_pc, w_rc]`"), Field(description="W_c = diag(w_pc I3, w_rc I3)")
    ] = 0.1
    W_e: Annotated[
        Gain(2), Doc("number or `[w_pe, w_re]`"), Field(description="W_e = diag(w_pe I3, w_re I3)")
    ] = 1.0
    inertia_shaped_damping: Annotated[
        Flag,
        Field(
            description="K_xi(q) = k M_e(q) with the scalar `K_xi` = k: the same damping bandwidth "
            "in every direction (for stiff arms such as the Panda)"
        ),
    ] = False
    condition_limit: Annotated[
        Positive,
        Field(
            description="stop with a singularity error once cond(J_b) exceeds it (J_e is singular "
            "exactly when J_b loses rank; cond(J_b) is recorded every step as `condition_number`, "
            "and a `SingularityWarning` is issued once, with the time and the value, when it first "
            "exceeds 1e3)"
        ),
    ] = 1e6
    K_d: Annotated[
        Gain(None),
        Field(
            description="`kinematic_pbvs` only: joint velocity-servo bandwidth k [1/s]; "
            "K_d = k diag(M(q0))"
        ),
    ] = 50.0

    @model_validator(mode="after")
    def _scalar_for_inertia_shaping(self):
        if self.inertia_shaped_damping and isinstance(self.K_xi, list):
            raise Invalid("inertia_shaped_damping takes one scalar k (K_xi = k M_e)", ("K_xi",))
        return self


# K_2nd = 0 is allowed: it is the paper's run without null-space motion.
_GAIN = "K_2nd of (18); 0 runs without null-space motion"
_DIRECTION = (
    "how h = grad H enters: `projected` xnd_dot = K_2nd Z h (climbs H locally); `paper` "
    "xnd_dot = K_2nd J_n h, literally (18) — the paper's configs use it; `inertia` xnd_dot = "
    "K_2nd (Z M Z^T)^-1 Z h (docs/null_space_directions.md)"
)


class NoSecondary(Section):
    """No secondary objective."""

    type: Literal["none"] = "none"
    gain: Annotated[NonNegative, Field(description=_GAIN)] = 0.0


class PostureSecondary(Section):
    """H = -1/2 |q - q_ref|^2 (Sim. I)."""

    type: Literal["posture"]
    gain: Annotated[NonNegative, Field(description=_GAIN)]
    direction: Annotated[Choice(SECONDARY_DIRECTIONS), Field(description=_DIRECTION)] = "projected"
    q_ref: Annotated[Vector, Doc("n numbers"), Field(description="the reference configuration [rad]")]


class ManipulabilitySecondary(Section):
    """H = sqrt(det(J_b J_b^T)) (Sim. II)."""

    type: Literal["manipulability"]
    gain: Annotated[NonNegative, Field(description=_GAIN)]
    direction: Annotated[Choice(SECONDARY_DIRECTIONS), Field(description=_DIRECTION)] = "projected"


class JointLimitSecondary(Section):
    """A potential near the URDF joint limits."""

    type: Literal["joint_limits"]
    gain: Annotated[NonNegative, Field(description=_GAIN)]
    direction: Annotated[Choice(SECONDARY_DIRECTIONS), Field(description=_DIRECTION)] = "projected"
    margin: Annotated[
        float,
        Gt(0),
        Le(0.5),
        _check(_margin),
        Doc("number in (0, 0.5]"),
        Field(description="fraction of each joint range where the potential acts"),
    ] = 0.1


Secondary = _tagged(
    SECONDARY_TYPES,
    (NoSecondary, PostureSecondary, ManipulabilitySecondary, JointLimitSecondary),
    "none",
    "mapping",
)


class ObstacleConfig(Section):
    """A wall: a plane whose signed distance to the arm is recorded."""

    type: Annotated[Choice(OBSTACLE_TYPES), Field(description="a plane")] = "wall"
    point: Annotated[Vec3, Field(description="a point of the plane, world frame [m]")]
    normal: Annotated[NonzeroVec3, Field(description="points to the free side")]
    name: Annotated[
        Text, Doc(default="`wall` (`wall<i>` with several)"), Field(description="label; names must be distinct")
    ] = "wall"
    size: Annotated[
        list[_PositiveFloat],
        Len(2, 2),
        _check(vector, size=2, positive=True),
        Doc("2 positive numbers"),
        Field(description="width and height [m], for drawing only"),
    ] = [2.0, 2.0]

    @classmethod
    def _check_raw(cls, data: Mapping) -> None:
        # The type first, as for the other sections with a type: another one has other keys.
        try:
            text(data.get("type", "wall"), choices=OBSTACLE_TYPES)
        except Invalid as exc:
            raise Invalid(exc.message, ("type",)) from None


def _obstacle_list(value) -> list:
    if not isinstance(value, (list, tuple)):
        raise Invalid(f"expected a list of obstacles, got {describe(value)}")
    default = (lambda i: f"wall{i}") if len(value) > 1 else (lambda i: "wall")
    return [
        {**item, "name": default(i)} if isinstance(item, Mapping) and item.get("name") is None else item
        for i, item in enumerate(value)
    ]


def _distinct_names(obstacles: list[ObstacleConfig]) -> list[ObstacleConfig]:
    names = [o.name for o in obstacles]
    if len(set(names)) != len(names):
        raise Invalid(f"obstacle names must be distinct, got {names}")
    return obstacles


class NoDisturbance(Section):
    """tau_d = 0."""

    type: Literal["none"] = "none"


_AMPLITUDE = Field(description="a number (every joint) or n numbers [N m]")
_END = Field(description="`null` = never [s]")
_Amplitude = Annotated[
    Union[float, list[float]], _check(vector, scalar=True), Doc("number or n numbers")  # noqa: UP007
]


class _Window(Section):
    @model_validator(mode="after")
    def _end_after_start(self):
        if self.end is not None and self.end <= self.start:
            raise Invalid(f"expected a time after start = {self.start} s, got {self.end}", ("end",))
        return self


class ConstantDisturbance(_Window):
    """amplitude for start <= t < end."""

    type: Literal["constant"]
    # Its length n is checked against the robot (config._check_against_robot).
    amplitude: Annotated[_Amplitude, _AMPLITUDE]
    start: Annotated[NonNegative, Field(description="switched on at this time [s]")] = 0.0
    end: Annotated[Positive | None, _END] = None


class StepDisturbance(_Window):
    """As constant, switched on at start."""

    type: Literal["step"]
    amplitude: Annotated[_Amplitude, _AMPLITUDE]
    start: Annotated[NonNegative, Field(description="switched on at this time [s]")]
    end: Annotated[Positive | None, _END] = None


class SinusoidDisturbance(_Window):
    """amplitude sin(2 pi f (t - start) + phase) for start <= t < end."""

    type: Literal["sinusoid"]
    amplitude: Annotated[_Amplitude, _AMPLITUDE]
    start: Annotated[NonNegative, Field(description="switched on at this time [s]")] = 0.0
    end: Annotated[Positive | None, _END] = None
    frequency: Annotated[Positive, Field(description="f [Hz]")]
    phase: Annotated[Number, Field(description="[rad]")] = 0.0


Disturbance = _tagged(
    DISTURBANCE_TYPES,
    (NoDisturbance, ConstantDisturbance, SinusoidDisturbance, StepDisturbance),
    "none",
    "mapping",
)


def _whole_steps(duration: float, step: float, step_key: str, at: tuple) -> int:
    """round(duration / step), refused unless the duration is that many steps.

    The run takes that many steps (``Simulation.steps``): another duration would end it
    at another time than the one written, without a word.
    """
    steps = round(duration / step)
    if abs(steps * step - duration) > 1e-9 * duration:
        below, above = max(1, math.floor(duration / step)), math.floor(duration / step) + 1
        raise Invalid(
            f"{duration:.12g} s is not a whole number of steps of {step_key} = {step:.12g} s "
            f"(the run would end at {steps * step:.12g} s); give a multiple of it, "
            f"e.g. {below * step:.12g} or {above * step:.12g}",
            at,
        )
    return steps


class SimulationConfig(Section):
    """Duration, step, recording, and the continuous or sampled loop."""

    duration: Annotated[
        Positive,
        Doc("positive number, a whole number of `dt` (of `control_period` in the sampled mode)"),
        Field(description="simulated time [s]; `0.0105` with `dt: 0.001` is refused (the run would end at 0.01 s)"),
    ] = 1.0
    dt: Annotated[
        Positive,
        Doc("positive number <= duration"),
        Field(description="RK4 step [s]; stiff gains need a small step (see the divergence message)"),
    ] = 1e-3
    record_every: Annotated[
        PositiveInt,
        Field(
            description="keep one sample every this many steps (the last state is always kept); "
            "in the sampled mode, control periods"
        ),
    ] = 1
    mode: Annotated[
        Choice(SIMULATION_MODES),
        Field(
            description="`continuous`: the law at every RK4 stage (the paper's setting, with its "
            "exact energy balance); `sampled`: below"
        ),
    ] = "continuous"
    control_period: Annotated[
        Positive | None,
        Doc("positive number, a whole multiple of `dt`", "`dt`"),
        Field(description="sampled mode: the controller's period [s]"),
    ] = None
    seed: Annotated[
        NonNegativeInt, Field(description="seed of the pixel noise (a sweep's `seeds:` sets it)")
    ] = 0
    feature_loss_timeout: Annotated[
        NonNegative,
        Field(
            description="sampled mode: stop (status `target_lost`, the recorded prefix kept) once "
            "the estimator has had no usable image for longer than this [s]: fewer than 4 features "
            "visible, no image arrived yet (`camera.latency`), or a pose fit that failed all count"
        ),
    ] = 0.1

    @model_validator(mode="after")
    def _steps(self):
        if self.dt > self.duration:
            raise Invalid(f"the step {self.dt} s is longer than the duration {self.duration} s", ("dt",))
        _whole_steps(self.duration, self.dt, "simulation.dt", ("duration",))
        return self


class OccluderConfig(Section):
    """A box that crosses the camera's line of sight: in the camera frame, at ``depth`` along
    the optical axis, its centre moves from ``start_offset`` to ``end_offset`` (lateral x, y)
    between ``start`` and ``end``; outside that window it is out of sight."""

    size: Annotated[
        list[_PositiveFloat],
        Len(3, 3),
        _check(vector, size=3, positive=True),
        Doc("3 positive numbers"),
        Field(description="full side lengths of the box [m], camera frame"),
    ] = [0.1, 0.1, 0.01]
    depth: Annotated[Positive, Field(description="distance along the optical axis [m]")] = 0.25
    start: Annotated[NonNegative, Field(description="it enters the sweep at this time [s]")]
    end: Annotated[Positive, Field(description="it leaves the sweep at this time [s]")]
    start_offset: Annotated[
        list[float], Len(2, 2), _check(vector, size=2), Doc("2 numbers"),
        Field(description="lateral camera-frame position (x, y) at `start` [m]"),
    ] = [-0.2, 0.0]
    end_offset: Annotated[
        list[float], Len(2, 2), _check(vector, size=2), Doc("2 numbers"),
        Field(description="lateral camera-frame position (x, y) at `end` [m]"),
    ] = [0.2, 0.0]

    @model_validator(mode="after")
    def _end_after_start(self):
        if self.end <= self.start:
            raise Invalid(f"expected a time after start = {self.start} s, got {self.end}", ("end",))
        return self


def _per_joint(value, *, words=()):
    """A number >= 0 (every joint), n numbers >= 0, or one of ``words``."""
    if isinstance(value, str) and value in words:
        return value
    if isinstance(value, str) and words:
        try:
            return vector(value, scalar=True, nonnegative=True)
        except Invalid:
            raise Invalid(
                f"expected a number >= 0, a list of them or {' or '.join(words)}, got {describe(value)}"
            ) from None
    return vector(value, scalar=True, nonnegative=True)


_PerJoint = Annotated[
    Union[float, list[float]], _check(_per_joint), Doc("number or n numbers")  # noqa: UP007
]
_PerJointOrUrdf = Annotated[
    Union[Literal["urdf"], float, list[float]],  # noqa: UP007
    _check(_per_joint, words=(URDF_VALUES,)),
    Doc("number, n numbers or `urdf`"),
]


def _torque_limits(value):
    if isinstance(value, str):
        return text(value, choices=TORQUE_LIMIT_WORDS)
    return vector(value, positive=True)


class PayloadConfig(Section):
    """A point-like mass the simulated arm carries and the controller's model does not."""

    mass: Annotated[Positive, Field(description="[kg]")]
    position: Annotated[
        Vec3, Field(description="its centre in the camera frame [m] (the camera frame is the tool's)")
    ] = [0.0, 0.0, 0.0]
    radius: Annotated[
        Positive, Field(description="it is a solid sphere of this radius, for its rotational inertia [m]")
    ] = 0.03


class PlantConfig(Section):
    """The simulated arm: which engine moves it, and what the controller's model leaves out."""

    engine: Annotated[
        Choice(PLANT_ENGINES),
        Field(
            description="`pinocchio`: the controller's own dynamics (19) by RK4; `mujoco`: MuJoCo "
            "compiles the same URDF and integrates it (RK4 at `simulation.dt`, contact with the "
            "walls, joint limits), the controller running at `simulation.control_period` with a "
            "zero-order hold (the sampled loop)"
        ),
    ] = "pinocchio"
    joint_damping: Annotated[
        _PerJointOrUrdf,
        Field(description="viscous joint damping [N m s/rad]; `urdf`: the URDF's `<dynamics damping>`"),
    ] = 0.0
    joint_friction: Annotated[
        _PerJointOrUrdf,
        Field(
            description="Coulomb joint friction (MuJoCo's frictionloss) [N m]; `urdf`: the URDF's "
            "`<dynamics friction>`"
        ),
    ] = 0.0
    armature: Annotated[
        _PerJoint, Field(description="rotor inertia added on each joint [kg m^2]")
    ] = 0.0
    torque_limits: Annotated[
        Union[Literal[TORQUE_LIMIT_WORDS], list[float]],  # noqa: UP007
        _check(_torque_limits),
        Doc("`model`, `none` or n positive numbers"),
        Field(
            description="saturation of the commanded torque [N m]: `model` the URDF's effort "
            "limits; the commanded and the applied torque are both recorded"
        ),
    ] = "none"
    mass_scale: Annotated[
        Positive,
        Field(
            description="every link inertia of the simulated arm times this (the controller keeps "
            "the nominal model); `robot.plant_mass_scale` is the same key, kept for old configs"
        ),
    ] = 1.0
    payload: Annotated[
        PayloadConfig | None,
        Doc("mapping or null"),
        Field(description="a mass the simulated arm carries at its camera/tool link, unknown to the model"),
    ] = None

    def needs_mujoco(self) -> list[str]:
        """The keys set here (not zero) that only the MuJoCo engine models."""
        values = {key: getattr(self, key) for key in ("joint_damping", "joint_friction", "armature")}
        return [key for key, v in values.items() if isinstance(v, str) or np.any(np.asarray(v) != 0.0)]


def _adapted_links(value):
    if isinstance(value, str):
        return text(value, choices=ADAPTED_LINKS)
    names = text_list(value)
    if not names:
        raise Invalid(f"expected {' or '.join(ADAPTED_LINKS)} or a list of link names, got []")
    return names


class AdaptationConfig(Section):
    """Adaptive dynamics: the model term of (23) with estimated inertial parameters."""

    links: Annotated[
        Union[Literal[ADAPTED_LINKS], list[str]],  # noqa: UP007
        _check(_adapted_links),
        Doc("`payload`, `all` or a list of link names"),
        Field(
            description="whose 10 inertial parameters are estimated: `payload` the link that "
            "carries the camera (and the tool), `all` every link, or links by name (the others "
            "keep the model's values)"
        ),
    ]
    gain: Annotated[
        Union[float, list[float]],  # noqa: UP007
        _check(vector, scalar=True, positive=True),
        Doc("positive number or 10 per adapted link"),
        Field(
            description="Gamma of theta_hat_dot = -Gamma Y^T (q_dot - q_d_dot): a number k gives "
            "k diag(1, 0.1 (x3), 0.01 (x6)) per link (mass [kg], first moments [kg m], inertias "
            "[kg m^2]), or 10 positive numbers per adapted link"
        ),
    ] = DEFAULT_ADAPTATION_GAIN


#: Camera keys that act only in the sampled mode, with the value that means "not used".
SAMPLED_CAMERA_KEYS = {
    "rate": None,
    "latency": 0.0,
    "pixel_noise": 0.0,
    "latency_compensation": False,
    "model": "ideal",
    "exposure_noise": 0.0,
    "lighting": [],
}
#: Camera keys that act only with ``camera.model: rendered``, with the value that means "not used".
RENDERED_CAMERA_KEYS = {"exposure_noise": 0.0, "lighting": [], "pixel_size": None, "resolution": DEFAULT_RESOLUTION}

#: Sections that may be left out (or given empty): each takes its defaults.
_OPTIONAL_SECTIONS = ("camera", "target", "estimator", "controller", "secondary", "obstacles",
                      "disturbance", "plant", "occluders", "simulation")


class ExperimentConfig(Section):
    """One experiment: a validated config, defaults filled in and paths absolute.

    Made by ``config.validate_config`` / ``load_config``; ``to_dict()`` is its plain data,
    which validates to the same config again.
    """

    name: Annotated[
        Text,
        Doc(default="the file name without `.yaml`"),
        Field(
            description="name of the run; `run` writes `DIR/<name>/`. Characters other than "
            "letters, digits, `_ . -` become `_`, so a name cannot leave the output folder"
        ),
    ] = "experiment"
    description: Annotated[Text, Field(description="free text, kept in the result")] = ""
    robot: Annotated[RobotConfig, Field(description="the arm, below")]
    camera: Annotated[
        CameraConfig, Doc(default="see below"), Field(default_factory=CameraConfig, description="the pinhole camera")
    ]
    reference: Annotated[
        Pose,
        Field(description="g_d: desired pose of the target in the camera frame (Section II)"),
    ]
    target: Annotated[
        TargetConfig,
        Doc(default="see below"),
        Field(default_factory=TargetConfig, description="feature points, initial pose, motion"),
    ]
    estimator: Annotated[
        EstimatorConfig,
        Doc(default="see below"),
        Field(default_factory=EstimatorConfig, description="how e_e is obtained, and g_bar_co(0)"),
    ]
    controller: Annotated[
        ControllerConfig,
        Doc(default="see below"),
        Field(default_factory=ControllerConfig, description="gains of (23), (26), (31)"),
    ]
    secondary: Annotated[
        Secondary, Doc(default="`{type: none}`"), Field(description="secondary objective of (18)")
    ] = NoSecondary()
    obstacles: Annotated[
        list[ObstacleConfig],
        BeforeValidator(_obstacle_list),
        # After the items are checked: their names are then filled in.
        Field(description="walls whose signed distance to the arm is recorded"),
        Doc("list"),
    ] = []
    disturbance: Annotated[
        Disturbance,
        Doc(default="`{type: none}`"),
        Field(description="joint torque disturbance tau_d of (19)"),
    ] = NoDisturbance()
    plant: Annotated[
        PlantConfig,
        Doc(default="see below"),
        Field(default_factory=PlantConfig, description="the simulated arm: engine, friction, limits"),
    ]
    adaptation: Annotated[
        AdaptationConfig | None,
        Doc("mapping or null", "`null`: off"),
        Field(description="adaptive dynamics (beyond the paper), below"),
    ] = None
    occluders: Annotated[
        list[OccluderConfig],
        Doc("list"),
        Field(description="boxes that cross the rendered camera's line of sight"),
    ] = []
    simulation: Annotated[
        SimulationConfig,
        Doc(default="see below"),
        Field(default_factory=SimulationConfig, description="duration, step, recording"),
    ]

    @field_validator("obstacles")
    @classmethod
    def _obstacle_names(cls, obstacles):
        return _distinct_names(obstacles)

    @classmethod
    def _fill(cls, data: dict) -> dict:
        for key in _OPTIONAL_SECTIONS:  # `camera:` left empty, `obstacles: []`
            if key in data and not data[key]:
                del data[key]
        # g_co(0) defaults to g_d, and the estimate g_bar_co(0) to g_co(0).
        pose = data.get("reference")
        for key in ("target", "estimator"):
            section = data.get(key, {})
            if not isinstance(section, Mapping):
                break
            if section.get("initial_pose") is None and pose is not None:
                data[key] = {**section, "initial_pose": pose}
            pose = data[key].get("initial_pose") if key in data else pose
        return data

    def _plant_and_pixels(self):
        """The checks of ``plant``, the rendered camera, the marker and the occluders."""
        plant, cam, sim = self.plant, self.camera, self.simulation
        if self.adaptation is not None and self.controller.type != "passivity":
            raise Invalid(
                "adapts the model term of the passivity-based law (23): needs controller.type: passivity",
                ("adaptation",),
            )

        if plant.engine == "pinocchio":
            for key in plant.needs_mujoco():
                raise Invalid("needs plant.engine: mujoco (the Pinocchio plant has no such term)", ("plant", key))
        if plant.mass_scale != 1.0 and self.robot.plant_mass_scale != 1.0:
            raise Invalid(
                "give the plant's mass scale once: plant.mass_scale (robot.plant_mass_scale is its old name)",
                ("plant", "mass_scale"),
            )
        if cam.model != "rendered":
            for key, unused in RENDERED_CAMERA_KEYS.items():
                if getattr(cam, key) != unused:  # (a resolved config writes the defaults back)
                    raise Invalid("acts only with camera.model: rendered", ("camera", key))
            if self.occluders:
                raise Invalid("occluders are drawn only by camera.model: rendered", ("occluders",))
        else:
            if self.target.marker is None:
                raise Invalid(
                    "the rendered camera finds a fiducial marker: give target.marker "
                    "(e.g. {family: tag36h11, id: 0, size: 0.1})",
                    ("target", "marker"),
                )
            if cam.image_size is not None:
                width, height = (cam.sensor_pixel_size() * r for r in cam.resolution)
                consistent = math.isclose(width, cam.image_size[0], rel_tol=1e-6) and math.isclose(
                    height, cam.image_size[1], rel_tol=1e-6
                )
                if not consistent:
                    raise Invalid(
                        f"camera.resolution {cam.resolution} px of {cam.sensor_pixel_size():g} m make a "
                        f"{width:.6g} x {height:.6g} m sensor, not {cam.image_size}; give image_size "
                        "with the resolution's aspect, or pixel_size instead",
                        ("camera", "image_size"),
                    )
        needs = [key for key, on in (("plant.engine: mujoco", plant.engine == "mujoco"),
                                     ("camera.model: rendered", cam.model == "rendered"),
                                     ("plant.torque_limits", plant.torque_limits != "none")) if on]
        if needs and sim.mode == "continuous":
            if "mode" in sim.model_fields_set:
                raise Invalid(
                    f"{needs[0]} runs the sampled loop (the law every control_period, its torque "
                    "held); give simulation.mode: sampled or leave mode out",
                    ("simulation", "mode"),
                )
            sim = sim.model_copy(update={"mode": "sampled"})
            return self.model_copy(update={"simulation": sim})
        return self

    @model_validator(mode="after")
    def _modes(self):
        """Keys that act only in the sampled mode are refused in the continuous one; the MuJoCo
        plant and the rendered camera run the sampled loop (its default then)."""
        self = self._plant_and_pixels()
        sim, cam = self.simulation, self.camera
        if sim.mode == "continuous":
            for key, unused in SAMPLED_CAMERA_KEYS.items():
                if getattr(cam, key) != unused:
                    raise Invalid("acts only with simulation.mode: sampled", ("camera", key))
            if sim.control_period is not None:
                raise Invalid(
                    "acts only with simulation.mode: sampled (continuous: the law at every RK4 stage)",
                    ("simulation", "control_period"),
                )
            return self
        at = ("simulation", "control_period")
        dt = sim.dt
        period = sim.control_period if sim.control_period is not None else dt
        steps = round(period / dt)
        if steps < 1 or abs(steps * dt - period) > 1e-9 * period:
            raise Invalid(f"expected a whole multiple of simulation.dt = {dt:g} s, got {period:g} s", at)
        if period > sim.duration:
            raise Invalid(f"the period {period:g} s is longer than the duration {sim.duration:g} s", at)
        _whole_steps(sim.duration, period, "simulation.control_period", ("simulation", "duration"))
        if cam.pixel_noise > 0 and self.estimator.type != "image":
            raise Invalid("needs estimator.type: image (features to add it to)", ("camera", "pixel_noise"))
        if sim.control_period == period:
            return self
        return self.model_copy(update={"simulation": sim.model_copy(update={"control_period": period})})


# ---------------------------------------------------------------------------- errors
def strip_annotation(annotation):
    """``annotation`` without ``Annotated[...]`` and without a ``| None``."""
    while True:
        if get_origin(annotation) is Annotated:
            annotation = get_args(annotation)[0]
            continue
        args = get_args(annotation)
        if is_union(annotation) and type(None) in args and len(args) == 2:
            annotation = next(a for a in args if a is not type(None))
            continue
        return annotation


def is_union(annotation) -> bool:
    """``Union[...]`` or ``X | Y``."""
    return get_origin(annotation) in (Union, types.UnionType)


def is_model(annotation) -> bool:
    """A pydantic model class."""
    return isinstance(annotation, type) and issubclass(annotation, BaseModel)


def tagged_variants(annotation) -> dict[str, type]:
    """Tag -> model of a tagged union (``_tagged``); empty for any other annotation."""
    out = {}
    for arg in get_args(annotation):
        if get_origin(arg) is Annotated:
            model, *meta = get_args(arg)
            out.update({m.tag: model for m in meta if isinstance(m, Tag)})
    return out


def _walk(loc: tuple, root: Any = None) -> tuple[list, type | None]:
    """The key path of a pydantic error location (union tags left out) below ``root``
    (default ``ExperimentConfig``), and the model that holds its last key (None when the
    last key is not a model's)."""
    parts: list = []
    node: Any = ExperimentConfig if root is None else root
    owner = None
    for item in loc:
        node = strip_annotation(node)
        if is_union(node):  # the location names a union member: not a key
            node = strip_annotation(tagged_variants(node).get(item))
            continue
        owner = node if is_model(node) else None
        parts.append(item)
        if owner is not None:
            field = owner.model_fields.get(item)
            node = field.annotation if field is not None else None
        elif get_origin(node) is list:
            node = get_args(node)[0]
        else:
            node = None
    return parts, owner


def key_path(parts) -> str:
    """``["obstacles", 0, "normal"]`` as ``obstacles[0].normal``."""
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out = f"{out}.{part}" if out else str(part)
    return out


_ORDER = {"extra_forbidden": 0, "missing": 1}


def _first(errors: list[dict]) -> dict:
    """The error to report: the first, unless a mapping on its way has an unknown or a
    missing key (the shallowest such mapping's; unknown keys first, as a misspelt key
    explains a missing one)."""
    first = errors[0]
    loc = first["loc"]
    keys = [
        e
        for e in errors
        if e["type"] in _ORDER and e["loc"][:-1] == loc[: len(e["loc"]) - 1]
    ]
    if not keys:
        return first
    return min(keys, key=lambda e: (len(e["loc"]), _ORDER[e["type"]]))


def config_error(exc: ValidationError, root: Any = None, path: str = "") -> ConfigError:
    """The first error of ``exc`` as the package's one-line ``ConfigError``.

    As the sections are checked in order, and in each mapping the keys before the values
    (``_first``). ``root`` is what was validated (default ``ExperimentConfig``), at the key
    path ``path``.
    """
    error = _first(exc.errors(include_url=False))
    parts, owner = _walk(error["loc"], root)
    parts = [path, *parts] if path else parts
    cause = (error.get("ctx") or {}).get("error")
    kind = error["type"]
    if isinstance(cause, Invalid):
        parts += cause.at
        message = cause.message
    elif kind == "extra_forbidden":
        keys = ", ".join(owner.model_fields) if owner is not None else ""
        where = "valid top-level keys" if owner is ExperimentConfig else "valid keys here"
        message = f"unknown key; {where}: {keys}"
    elif kind == "missing":
        message = "required key is missing"
    else:  # not reached by the checks above; pydantic's own words then
        message = f"{error['msg'][:1].lower()}{error['msg'][1:]}, got {describe(error.get('input'))}"
    return ConfigError(f"{key_path(parts) or 'config'}: {message}")


_ADAPTERS: dict[int, TypeAdapter] = {}


def validate_part(annotation, data, path: str):
    """``data`` validated as one part of a config (``Pose``, ``Motion``) found at ``path``."""
    adapter = _ADAPTERS.get(id(annotation))
    if adapter is None:
        adapter = _ADAPTERS[id(annotation)] = TypeAdapter(annotation)
    try:
        return adapter.validate_python(data)
    except ValidationError as exc:
        raise config_error(exc, annotation, path) from None


def json_schema() -> dict:
    """The JSON Schema of an experiment file (what ``pbvs-redundant schema`` prints)."""
    schema = ExperimentConfig.model_json_schema()
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "pbvs_redundant experiment",
        **{k: v for k, v in schema.items() if k != "title"},
    }
