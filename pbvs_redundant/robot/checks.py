"""Checks of a robot model before it is simulated: locked and mimic joints, masses, inertias,
axes, limits, and the unit coordinates of q (quaternions, (cos, sin) pairs).

Each refusal is a ``ModelError`` that names the joint or link.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pinocchio as pin

from ..exceptions import ModelError, StateError

#: Tolerance on a link's inertia eigenvalues [kg m^2] below zero (rounding in URDF numbers).
INERTIA_TOLERANCE = 1e-12


def not_semi_definite(eigenvalues: np.ndarray) -> bool:
    """Whether ascending inertia eigenvalues go below zero by more than the rounding tolerance."""
    return bool(eigenvalues[0] < -INERTIA_TOLERANCE * max(1.0, eigenvalues[-1]))


def locked_joint_ids(model: pin.Model, locked_joints) -> list[int]:
    """Joint ids of ``locked_joints``: each a joint of the model, named once, not all of them."""
    ids: list[int] = []
    for name in locked_joints:
        if not model.existJointName(name):
            raise ModelError(f'locked joint "{name}" is not a joint of the robot; joints: {list(model.names)[1:]}')
        joint_id = model.getJointId(name)
        if joint_id in ids:
            raise ModelError(f'locked joints {list(locked_joints)} name "{name}" twice: name each joint once')
        ids.append(joint_id)
    if len(ids) == model.njoints - 1:
        raise ModelError(
            f"locked joints {list(locked_joints)} are every joint of the robot: no joint is left "
            "to move; lock only some of them"
        )
    return ids


def lock_joints(model: pin.Model, ids: list[int], locked_configuration):
    """(the model with joints ``ids`` locked at ``locked_configuration``, that configuration)."""
    if not ids:
        return model.copy(), None
    locked_joints = [model.names[i] for i in ids]
    q_ref = pin.neutral(model) if locked_configuration is None else np.asarray(locked_configuration, float)
    if q_ref.shape != (model.nq,):
        raise StateError(f"locked_configuration must have {model.nq} entries, got {q_ref.size}")
    # Bodies locked to the world keep their mass on the universe (index 0): count it too.
    mass_before = sum(model.inertias[i].mass for i in range(model.njoints))
    reduced = pin.buildReducedModel(model, ids, q_ref)
    mass_after = sum(reduced.inertias[i].mass for i in range(reduced.njoints))
    if abs(mass_after - mass_before) > 1e-9 * max(1.0, mass_before):
        raise ModelError(
            f"locking {list(locked_joints)} changed the total mass from {mass_before} to {mass_after} kg"
        )
    reduced.gravity = model.gravity
    return reduced, q_ref


def check_mimic_joints(model: pin.Model, mimic_joints: Mapping[str, str], locked_joints) -> None:
    """Refuse a mimic joint (URDF ``<mimic>``, or Pinocchio's mimic joint) unless it and the
    joint it follows are both locked: the dynamics here treat every joint as independent."""
    locked = set(locked_joints)
    pairs = dict(mimic_joints)
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.shortname() == "JointModelMimic" and model.names[j] not in pairs:
            followed = [
                model.names[k] for k in range(1, model.njoints)
                if model.joints[k].nq > 0 and model.joints[k].idx_q == joint.idx_q
            ]
            pairs[model.names[j]] = followed[0] if followed else "another joint"
    for joint, primary in pairs.items():
        if joint in locked and primary in locked:
            continue
        raise ModelError(
            f'joint "{joint}" mimics "{primary}" (URDF <mimic>), which is not simulated: without '
            f"the constraint it would move freely; lock both (locked_joints: [{primary}, {joint}]) "
            "or remove the <mimic> element"
        )


def check_joints(model: pin.Model, robot_name: str) -> None:
    """Refuse joints whose limits are inverted, that move nothing, or that carry impossible
    inertias (each message names the joint)."""
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    jacobian = np.asarray(data.J).reshape(6, model.nv)  # a (6, 1) matrix comes back flat
    for j in range(1, model.njoints):
        joint, name = model.joints[j], model.names[j]
        iq, iv = joint.idx_q, joint.idx_v
        bad = [k for k in range(joint.nq) if lower[iq + k] > upper[iq + k]]
        if bad:
            k = iq + bad[0]
            raise ModelError(
                f'joint "{name}" of {robot_name} has lower limit {lower[k]:g} > upper limit '
                f"{upper[k]:g}: give lower <= upper in its <limit>"
            )
        motion = np.linalg.norm(jacobian[:, iv : iv + joint.nv], axis=0)
        if joint.nv and not np.all(motion > 1e-9):
            raise ModelError(
                f'joint "{name}" of {robot_name} moves nothing (its motion axis is zero, e.g. '
                '<axis xyz="0 0 0">): give it a unit axis'
            )
        inertia = model.inertias[j]
        eigenvalues = np.linalg.eigvalsh(inertia.inertia)
        if inertia.mass < 0.0 or not_semi_definite(eigenvalues):
            raise ModelError(
                f'the bodies moved by joint "{name}" of {robot_name} have mass {inertia.mass:g} kg '
                f"and rotational inertia eigenvalues {np.round(eigenvalues, 6).tolist()} kg m^2: "
                "a mass must be >= 0 and an inertia positive semi-definite"
            )


def unit_coordinates(model: pin.Model) -> list[tuple[str, slice]]:
    out = []
    for j in range(1, model.njoints):
        joint = model.joints[j]
        part = UNIT_PARTS.get(joint.shortname())
        if part is not None:
            start, length = part
            out.append((model.names[j], slice(joint.idx_q + start, joint.idx_q + start + length)))
    return out


#: Joints with a unit-norm part of q: (offset in the joint's q, length); a quaternion is
#: (x, y, z, w), a unit complex number (cos, sin).
UNIT_PARTS = {
    "JointModelFreeFlyer": (3, 4),
    "JointModelSpherical": (0, 4),
    "JointModelPlanar": (2, 2),
    "JointModelRUBX": (0, 2),
    "JointModelRUBY": (0, 2),
    "JointModelRUBZ": (0, 2),
    "JointModelRevoluteUnboundedUnaligned": (0, 2),
}


