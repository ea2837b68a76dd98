"""URDF files to Pinocchio models: parsed once per process per content, geometry on demand.

``file_digest`` is the one content digest of a file (the model cache and the batch hash use it).
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..exceptions import ModelError
from .checks import not_semi_definite

_BASE_JOINTS = {
    "px": pin.JointModelPX,
    "py": pin.JointModelPY,
    "pz": pin.JointModelPZ,
    "rx": pin.JointModelRX,
    "ry": pin.JointModelRY,
    "rz": pin.JointModelRZ,
    "planar": pin.JointModelPlanar,
    "free_flyer": pin.JointModelFreeFlyer,
}


#: The root joints a config may put under the arm (``robot.base_joint``).
BASE_JOINTS = tuple(_BASE_JOINTS)


def _base_joint_model(base_joint: str | None):
    if base_joint is None:
        return None
    if base_joint not in _BASE_JOINTS:
        raise ModelError(
            f"base joint {base_joint!r} is not one of {sorted(_BASE_JOINTS)} "
            "(px/py/pz: prismatic rail along x/y/z; rx/ry/rz: revolute base)"
        )
    return _BASE_JOINTS[base_joint]()


# ---------------------------------------------------------------------------- URDF parsing
@dataclass(frozen=True)
class UrdfSource:
    """Where a Robot's model came from, so that another engine can compile the same URDF.

    Attributes:
        text: The URDF text Pinocchio parsed.
        package_dirs: Folders that ``package://`` and relative mesh paths are resolved against
            (as Pinocchio's geometry builder is given them).
        base_joint: The root joint Pinocchio put under the URDF's root link (one of
            ``BASE_JOINTS``: ``robot.base_joint``, or ``"free_flyer"`` where an
            example-robot-data loader adds one), or None.
    """

    text: str
    package_dirs: tuple[str, ...]
    base_joint: str | None


@dataclass(frozen=True)
class ParsedUrdf:
    """One URDF, parsed: the model (shared by the process cache: a Robot copies it), the
    text the model came from (for its geometry) and its mimic joints (joint -> followed)."""

    model: pin.Model
    text: str
    mimic_joints: dict[str, str]


#: Parsed URDFs by (content digest, root joint, SRDF digest): a batch worker or a sweep builds
#: each distinct robot once.
_PARSED: dict[tuple, ParsedUrdf] = {}
PARSED_SIZE = 16


def file_digest(path: str | os.PathLike) -> str:
    """SHA-1 of a file's bytes: the key under which its parsed model is cached."""
    with open(os.fspath(path), "rb") as fh:
        return hashlib.sha1(fh.read()).hexdigest()


def parse_urdf_file(
    path: str, base_joint: str | None, srdf: str | None = None, rotor_parameters: bool = False,
    bounded_free_flyer: bool = False,
) -> ParsedUrdf:
    """``_parse_urdf`` of a file, and what an example-robot-data loader adds: its SRDF's
    parameters, and bounds [-1, 1] on a free-flyer root's position and quaternion."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"URDF file {path!r} cannot be read: {exc}") from exc
    srdf_key = (file_digest(srdf), rotor_parameters) if srdf else None
    key = (hashlib.sha1(raw).hexdigest(), base_joint, srdf_key, bounded_free_flyer)
    parsed = _PARSED.get(key)
    if parsed is None:
        parsed = parse_urdf(text, base_joint, f"URDF file {path!r}", cache=False)
        model = parsed.model
        if srdf:
            read_srdf(model, srdf, rotor_parameters)
        if bounded_free_flyer:
            lower, upper = model.lowerPositionLimit, model.upperPositionLimit
            lower[:7], upper[:7] = -1.0, 1.0
            model.lowerPositionLimit, model.upperPositionLimit = lower, upper
        remember(key, parsed)
    return parsed


def parse_urdf(text: str, base_joint: str | None, where: str, cache: bool = True) -> ParsedUrdf:
    """``text`` parsed, from the process cache unless ``cache`` is False (``parse_urdf_file``
    caches under its own key)."""
    key = (hashlib.sha1(text.encode("utf-8")).hexdigest(), base_joint, None, False) if cache else None
    if cache and key in _PARSED:
        return _PARSED[key]
    root = _base_joint_model(base_joint)
    try:
        model = pin.buildModelFromXML(text, root) if root else pin.buildModelFromXML(text)
        tree = ET.fromstring(text.encode("utf-8"))
    except Exception as exc:  # Pinocchio raises ValueError/RuntimeError on bad XML
        raise ModelError(f"{where} does not parse: {exc}") from exc
    parsed = ParsedUrdf(model, text, check_urdf_elements(tree, where))
    if cache:
        remember(key, parsed)
    return parsed


def remember(key: tuple, parsed: ParsedUrdf) -> None:
    if len(_PARSED) >= PARSED_SIZE:
        _PARSED.pop(next(iter(_PARSED)))
    _PARSED[key] = parsed


def read_srdf(model: pin.Model, srdf: str, rotor_parameters: bool) -> None:
    """What example-robot-data's loaders take from the SRDF into the model."""
    if rotor_parameters:
        pin.loadRotorParameters(model, srdf, False)
    model.armature = np.multiply(model.rotorInertia.flat, np.square(model.rotorGearRatio.flat))
    pin.loadReferenceConfigurations(model, srdf, False)


def check_urdf_elements(tree: ET.Element, where: str) -> dict[str, str]:
    """Refuse links with a negative mass or an inertia that is not positive semi-definite;
    return the mimic joints (joint -> the joint it follows)."""
    for link in tree.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        name = link.get("name")
        mass = inertial.find("mass")
        if mass is not None and float(mass.get("value", 0.0)) < 0.0:
            raise ModelError(
                f'link "{name}" of {where} has mass {float(mass.get("value")):g} kg: a mass must be >= 0'
            )
        tensor = inertial.find("inertia")
        if tensor is not None:
            i = {k: float(tensor.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
            matrix = np.array(
                [[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [i["ixz"], i["iyz"], i["izz"]]]
            )
            eigenvalues = np.linalg.eigvalsh(matrix)
            if not_semi_definite(eigenvalues):
                raise ModelError(
                    f'link "{name}" of {where} has an inertia tensor with eigenvalues '
                    f"{np.round(eigenvalues, 9).tolist()} kg m^2: an inertia must be positive "
                    "semi-definite (every eigenvalue >= 0)"
                )
    mimic = {}
    for joint in tree.iter("joint"):
        element = joint.find("mimic")
        if element is not None:
            mimic[joint.get("name")] = element.get("joint")
    return mimic


def geometry_builder(text: str, package_dirs: Sequence[str]) -> Callable[[pin.Model], pin.GeometryModel]:
    """The visual GeometryModel of this URDF text for a model of it, built when called."""

    def build(model: pin.Model) -> pin.GeometryModel:
        return pin.buildGeomFromUrdfString(model, text, pin.GeometryType.VISUAL, package_dirs=list(package_dirs))

    return build
