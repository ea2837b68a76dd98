"""Generated serial arms (URDF text) for tests, examples and the scaling benchmark."""

from __future__ import annotations

import numpy as np

__all__ = ["planar_chain_urdf", "spatial_chain_urdf"]


def _link(name: str, length: float, mass: float, axis_along: str = "x") -> str:
    c = 0.5 * length
    rod = mass * length**2 / 12.0 + 1e-3
    com = f"{c} 0 0" if axis_along == "x" else f"0 0 {c}"
    inertia = (
        f'ixx="1e-3" iyy="{rod}" izz="{rod}"' if axis_along == "x" else f'ixx="{rod}" iyy="{rod}" izz="1e-3"'
    )
    return (
        f'  <link name="{name}">\n'
        f'    <inertial><origin xyz="{com}"/><mass value="{mass}"/>'
        f'<inertia {inertia} ixy="0" ixz="0" iyz="0"/></inertial>\n'
        f"  </link>\n"
    )


def _joint(name: str, parent: str, child: str, offset: str, axis: str, kind: str = "revolute") -> str:
    limit = '<limit lower="-3.14159" upper="3.14159" effort="1000" velocity="10"/>' if kind != "continuous" else ""
    return (
        f'  <joint name="{name}" type="{kind}">\n'
        f'    <parent link="{parent}"/><child link="{child}"/>\n'
        f'    <origin xyz="{offset}" rpy="0 0 0"/><axis xyz="{axis}"/>{limit}\n'
        f"  </joint>\n"
    )


def planar_chain_urdf(n_links: int, length: float = 0.5, mass: float = 2.0, continuous: bool = False) -> str:
    """A planar arm of ``n_links`` revolute joints about z, with a ``camera`` frame at the tip.

    The camera's task axes are [vx, vy, wz]; r = n_links - 3.
    """
    kind = "continuous" if continuous else "revolute"
    parts = [f'<?xml version="1.0"?>\n<robot name="planar{n_links}">\n', _link("base", 0.1, 1.0)]
    parent, offset = "base", "0 0 0"
    for i in range(1, n_links + 1):
        parts.append(_joint(f"joint{i}", parent, f"link{i}", offset, "0 0 1", kind))
        parts.append(_link(f"link{i}", length, mass))
        parent, offset = f"link{i}", f"{length} 0 0"
    parts.append(_joint("camera_joint", parent, "camera", offset, "0 0 1", "fixed"))
    parts.append(
        '  <link name="camera"><inertial><origin xyz="0 0 0"/><mass value="0.5"/>'
        '<inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial></link>\n'
    )
    parts.append("</robot>\n")
    return "".join(parts)


def spatial_chain_urdf(n_joints: int, length: float = 0.25, mass: float = 1.5) -> str:
    """A 3D serial arm of ``n_joints`` revolute joints cycling through z, y, x axes.

    Links run along z; a ``camera`` frame sits at the tip with its z axis along the last link.
    Use all six task axes; r = n_joints - 6.
    """
    axes = ["0 0 1", "0 1 0", "1 0 0"]
    parts = [f'<?xml version="1.0"?>\n<robot name="chain{n_joints}">\n', _link("base", 0.1, 1.0, "z")]
    parent, offset = "base", "0 0 0"
    masses = np.linspace(mass, 0.3 * mass, n_joints)
    for i in range(1, n_joints + 1):
        parts.append(_joint(f"joint{i}", parent, f"link{i}", offset, axes[(i - 1) % 3]))
        parts.append(_link(f"link{i}", length, float(masses[i - 1]), "z"))
        parent, offset = f"link{i}", f"0 0 {length}"
    parts.append(_joint("camera_joint", parent, "camera", offset, "0 0 1", "fixed"))
    parts.append(
        '  <link name="camera"><inertial><origin xyz="0 0 0"/><mass value="0.3"/>'
        '<inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial></link>\n'
    )
    parts.append("</robot>\n")
    return "".join(parts)
