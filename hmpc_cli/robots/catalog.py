"""Built-in robot descriptions: Kawasaki RS007N and RS020N.

Kinematics, masses and limits are the published facts (Kawasaki's public ROS description
khi_rs_description and the paper; see ``shared/robots``). The public description carries only
placeholder inertias, so this module *derives* them: every link is a solid cylinder of the link's
mass running from the link's origin to the origin of the next joint (the segment that the link
really spans), with a radius chosen per robot. A link whose next joint sits at its own origin
(RS007N link1) or that has no next joint (link6) is a short cylinder along its own joint axis,
centred on the axis. The derivation is deterministic; ``generate_urdf`` writes the URDFs shipped in
``hmpc_cli/robots/urdf/`` (regenerate with ``python -m hmpc_cli.robots.catalog``; a test checks the
shipped files are exactly what this module writes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

URDF_DIR = Path(__file__).parent / "urdf"


@dataclass(frozen=True)
class JointFact:
    name: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower_rad: float
    upper_rad: float
    velocity_rad_s: float
    acceleration_rad_s2: float
    effort_nm: float


@dataclass(frozen=True)
class RobotFact:
    name: str
    base_mass_kg: float
    link_masses_kg: tuple[float, ...]
    joints: tuple[JointFact, ...]
    link_radius_m: float
    short_link_length_m: float

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def acceleration_limits(self) -> np.ndarray:
        return np.array([j.acceleration_rad_s2 for j in self.joints])


def _deg(x: float) -> float:
    return math.radians(x)


_HALF_PI = math.pi / 2

RS007N = RobotFact(
    name="rs007n",
    base_mass_kg=11.0,
    link_masses_kg=(8.188, 5.842, 5.236, 4.461, 1.625, 0.625),
    link_radius_m=0.06,
    short_link_length_m=0.12,
    joints=(
        # effort: the torque limits used in the paper (Sec. IV-A)
        JointFact("joint1", (0, 0, 0.36), (0, 0, 0), (0, 0, -1), _deg(-180), _deg(180), 8.2030, 14.355, 239.0),
        JointFact("joint2", (0, 0, 0), (0, -_HALF_PI, 0), (0, 0, 1), _deg(-135), _deg(135), 6.6322, 4.4215, 239.0),
        JointFact("joint3", (0.355, 0, 0), (0, 0, 0), (0, 0, -1), _deg(-155), _deg(155), 9.0757, 6.8068, 124.5),
        JointFact("joint4", (0.0925, 0, 0), (0, _HALF_PI, 0), (0, 0, 1), _deg(-200), _deg(200), 9.5990, 47.997, 32.0),
        JointFact(
            "joint5", (0, 0, 0.2825), (0, -_HALF_PI, 0), (0, 0, -1), _deg(-125), _deg(125), 9.5990, 38.397, 40.96
        ),
        JointFact("joint6", (0.078, 0, 0), (0, _HALF_PI, 0), (0, 0, 1), _deg(-360), _deg(360), 17.4532, 13.090, 25.6),
    ),
)

_L0, _L1, _L2, _L3, _L4, _L5 = 0.465, 0.15, 0.77, 0.161, 0.644, 0.095

RS020N = RobotFact(
    name="rs020n",
    base_mass_kg=200.0,
    link_masses_kg=(105.819, 35.056, 24.361, 17.376, 2.699, 0.625),
    link_radius_m=0.1,
    short_link_length_m=0.2,
    joints=(
        # Velocity limits: the description's degree figures (190, 205, 210, 400, 360, 610 deg/s), not
        # its YAML's slightly lower J3/J4 figures. Effort: no published figure (the real robot is
        # position controlled); generous estimates, overridden by the scenario's torque_limits_nm.
        JointFact("joint1", (0, 0, _L0), (0, 0, 0), (0, 0, -1), _deg(-180), _deg(180), 3.3161, 4.1041, 2000.0),
        JointFact("joint2", (0, _L1, 0), (0, -_HALF_PI, 0), (0, 0, 1), _deg(-105), _deg(155), 3.5779, 2.5557, 2000.0),
        JointFact("joint3", (_L2, 0, 0), (0, 0, 0), (0, 0, -1), _deg(-163), _deg(150), 3.6652, 2.6432, 1000.0),
        JointFact("joint4", (_L3, 0, 0), (0, _HALF_PI, 0), (0, 0, 1), _deg(-270), _deg(270), 6.9813, 16.3115, 300.0),
        JointFact("joint5", (0, 0, _L4), (0, -_HALF_PI, 0), (0, 0, -1), _deg(-145), _deg(145), 6.2832, 10.8331, 300.0),
        JointFact("joint6", (_L5, 0, 0), (0, _HALF_PI, 0), (0, 0, 1), _deg(-360), _deg(360), 10.6465, 10.3164, 200.0),
    ),
)

BUILTIN: dict[str, RobotFact] = {RS007N.name: RS007N, RS020N.name: RS020N}


def cylinder_inertia(mass: float, radius: float, length: float, axis: np.ndarray) -> np.ndarray:
    """Inertia about the centre of mass of a solid cylinder whose axis is ``axis`` (unit vector)."""
    axial = 0.5 * mass * radius**2
    transverse = mass * (3 * radius**2 + length**2) / 12.0
    a = axis / np.linalg.norm(axis)
    return transverse * np.eye(3) + (axial - transverse) * np.outer(a, a)


def derive_link_inertial(fact: RobotFact, index: int) -> tuple[np.ndarray, np.ndarray]:
    """(centre of mass, inertia about it) of link ``index + 1`` in its own frame."""
    mass = fact.link_masses_kg[index]
    segment = np.array(fact.joints[index + 1].xyz) if index + 1 < len(fact.joints) else np.zeros(3)
    length = float(np.linalg.norm(segment))
    if length < 1e-9:
        axis = np.array(fact.joints[index].axis, dtype=float)
        length = fact.short_link_length_m
        com = np.zeros(3) if index + 1 < len(fact.joints) else 0.5 * length * np.abs(axis)
    else:
        axis = segment / length
        com = 0.5 * segment
    return com, cylinder_inertia(mass, fact.link_radius_m, length, axis)


def _fmt(values) -> str:
    return " ".join(f"{float(v):.10g}" for v in values)


def _inertial_xml(mass: float, com: np.ndarray, inertia: np.ndarray, indent: str = "    ") -> str:
    i = inertia
    return (
        f"{indent}<inertial>\n"
        f'{indent}  <origin xyz="{_fmt(com)}" rpy="0 0 0"/>\n'
        f'{indent}  <mass value="{mass:.10g}"/>\n'
        f'{indent}  <inertia ixx="{i[0, 0]:.10g}" ixy="{i[0, 1]:.10g}" ixz="{i[0, 2]:.10g}" '
        f'iyy="{i[1, 1]:.10g}" iyz="{i[1, 2]:.10g}" izz="{i[2, 2]:.10g}"/>\n'
        f"{indent}</inertial>\n"
    )


def generate_urdf(fact: RobotFact) -> str:
    """The URDF text of a built-in robot (kinematics and limits from the facts, derived inertias)."""
    base_inertia = cylinder_inertia(
        fact.base_mass_kg, 1.5 * fact.link_radius_m, fact.joints[0].xyz[2], np.array([0, 0, 1.0])
    )
    out = [
        '<?xml version="1.0"?>\n',
        f"<!-- {fact.name.upper()} for hmpc, generated by hmpc_cli/robots/catalog.py: do not edit by hand.\n",
        "     Kinematics, masses and limits: Kawasaki's public description and the paper.\n",
        "     Inertias: DERIVED, not published. Each link is a solid cylinder of its mass from its origin to\n",
        f"     the next joint's origin, radius {fact.link_radius_m} m (links with no such segment: a\n",
        f"     {fact.short_link_length_m} m cylinder along their joint axis). Joint effort = torque limit. -->\n",
        f'<robot name="{fact.name}">\n',
        '  <link name="base_link">\n',
        _inertial_xml(fact.base_mass_kg, np.array([0, 0, 0.5 * fact.joints[0].xyz[2]]), base_inertia),
        "  </link>\n",
    ]
    parent = "base_link"
    for k, joint in enumerate(fact.joints):
        child = f"link{k + 1}"
        com, inertia = derive_link_inertial(fact, k)
        out += [
            f'  <joint name="{joint.name}" type="revolute">\n',
            f'    <parent link="{parent}"/>\n',
            f'    <child link="{child}"/>\n',
            f'    <origin xyz="{_fmt(joint.xyz)}" rpy="{_fmt(joint.rpy)}"/>\n',
            f'    <axis xyz="{_fmt(joint.axis)}"/>\n',
            f'    <limit lower="{joint.lower_rad:.10g}" upper="{joint.upper_rad:.10g}" '
            f'effort="{joint.effort_nm:.10g}" velocity="{joint.velocity_rad_s:.10g}"/>\n',
            '    <dynamics damping="0" friction="0"/>\n',
            "  </joint>\n",
            f'  <link name="{child}">\n',
            _inertial_xml(fact.link_masses_kg[k], com, inertia),
            "  </link>\n",
        ]
        parent = child
    out.append("</robot>\n")
    return "".join(out)


def builtin_urdf_path(name: str) -> Path:
    return URDF_DIR / f"{name}.urdf"


def write_builtin_urdfs() -> list[Path]:
    URDF_DIR.mkdir(parents=True, exist_ok=True)
    paths = []
    for fact in BUILTIN.values():
        path = builtin_urdf_path(fact.name)
        path.write_text(generate_urdf(fact))
        paths.append(path)
    return paths


if __name__ == "__main__":
    for written in write_builtin_urdfs():
        print(written)
