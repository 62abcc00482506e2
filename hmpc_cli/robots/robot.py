"""Robot models: URDF resolution, the payload as a rigid body on the flange, limits, and the
Pinocchio model the controllers use.

One URDF text feeds both the controller model (Pinocchio) and the plant (PyBullet). The payload is
added to the text as a link fixed to the end-effector link, so both engines see the same rigid body;
the controller's copy can carry only a fraction of it (``payload.known_fraction``) to study model
mismatch. Limits are resolved once here: the URDF's, then the scenario's overrides.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hmpc_cli.errors import ModelError
from hmpc_cli.robots.catalog import BUILTIN

if TYPE_CHECKING:  # the schema's types, for annotations only
    from hmpc_cli.config import PayloadConfig, ScenarioConfig

log = logging.getLogger("hmpc")

from hmpc_cli.robots.urdf import (  # noqa: E402, F401 - re-exported: the URDF reading
    ACTUATED,
    MESH_SUFFIXES,
    _check_locked,
    _fix_joint,
    _parse,
    count_actuated_joints,
    find_mesh,
    package_roots,
    resolve_meshes,
    select_chain,
    urdf_joints,
    urdf_links,
    urdf_path,
    urdf_text,
)

PAYLOAD_LINK = "hmpc_payload"
TOOL_FRAME = "hmpc_tool"


INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def check_inertias(root: ET.Element, source: Path) -> None:
    """Make both engines see the same masses. A link without ``<inertial>`` is massless to
    Pinocchio but 1 kg with unit inertia to PyBullet: it gets an explicit zero inertial (a warning
    names it when it has geometry, as a body part rather than a frame would). An inertia tensor whose
    principal moments break the triangle inequality is not a rigid body's; PyBullet zeroes it (keeping
    the mass), so it is zeroed for the model too, with a warning naming the link."""
    children = {joint.find("child").get("link") for joint in urdf_joints(root) if joint.find("child") is not None}
    without, unphysical = [], []
    for link in urdf_links(root):
        name = link.get("name")
        inertial = link.find("inertial")
        if inertial is None:
            if name not in children:
                continue  # the fixed base: its mass does not move
            if link.find("visual") is not None or link.find("collision") is not None:
                without.append(name)
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "mass", value="0")
            ET.SubElement(inertial, "inertia", **{key: "0" for key in INERTIA_KEYS})
            continue
        mass = inertial.find("mass")
        if mass is not None and float(mass.get("value", 0.0) or 0.0) < 0:
            raise ModelError(f"robot.urdf: link {name} has a negative mass ({mass.get('value')} kg)")
        tensor = inertial.find("inertia")
        if tensor is None:
            continue
        v = {key: float(tensor.get(key, 0.0) or 0.0) for key in INERTIA_KEYS}
        matrix = np.array(
            [[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]]
        )
        moments = np.linalg.eigvalsh(matrix)
        if np.any(moments < 0) or np.any(moments > moments.sum() - moments):
            unphysical.append(f"{name} ({', '.join(f'{m:.3g}' for m in moments)})")
            for key in INERTIA_KEYS:
                tensor.set(key, "0")
    if without:
        log.warning("%s: links with geometry but no <inertial>, simulated as massless: %s", source, ", ".join(without))
    if unphysical:
        log.warning(
            "%s: inertia tensors whose principal moments break the triangle inequality, zeroed in plant and "
            "model as PyBullet does: %s",
            source,
            ", ".join(unphysical),
        )


def joint_dynamics(root: ET.Element, mode: str, source: Path) -> None:
    """One joint dynamics for plant and model. PyBullet applies a URDF's viscous damping
    (τ = −d q̇, measured: exact in one step) but not its Coulomb friction once the velocity motors are
    off; Pinocchio reads both and applies neither. So ``urdf`` keeps the damping (the model adds it,
    RobotModel.damping) and ``none`` strips it; friction is dropped in both with a warning naming it."""
    rubbing = []
    for joint in urdf_joints(root):
        dynamics = joint.find("dynamics")
        if dynamics is None:
            continue
        if float(dynamics.get("friction", 0.0) or 0.0) != 0.0:
            rubbing.append(f"{joint.get('name')} ({dynamics.get('friction')})")
        if mode == "none" or float(dynamics.get("damping", 0.0) or 0.0) == 0.0:
            joint.remove(dynamics)
        else:
            joint.remove(dynamics)
            ET.SubElement(joint, "dynamics", damping=dynamics.get("damping"))
    if rubbing:
        log.warning(
            "%s: the URDF's Coulomb friction is not simulated (%s); its viscous damping %s",
            source,
            ", ".join(rubbing),
            "acts in plant and model" if mode == "urdf" else "is removed too (robot.joint_dynamics: none)",
        )


def prepare_joints(root: ET.Element, locked: dict[str, float]) -> list[str]:
    """In place: locked joints and mimic joints become fixed joints at their positions; continuous
    joints become revolute joints without position limits in practice (Pinocchio would give them
    two coordinates, cos and sin; here every moving joint has one, unwrapped, in plant and model
    alike). Returns the continuous joints' names."""
    joints = {j.get("name"): j for j in urdf_joints(root)}
    actuated = [name for name, j in joints.items() if j.get("type") in ACTUATED]
    _check_locked(actuated, locked)
    continuous = []
    for name in actuated:
        joint = joints[name]
        mimic = joint.find("mimic")
        if name in locked:
            _fix_joint(joint, locked[name])
        elif mimic is not None:
            parent = mimic.get("joint")
            position = float(mimic.get("multiplier", 1.0)) * locked.get(parent, 0.0) + float(mimic.get("offset", 0.0))
            if parent not in locked:
                log.warning(
                    "joint %s mimics %s, which moves: %s is locked at %g (set robot.locked_joints to choose)",
                    name,
                    parent,
                    name,
                    position,
                )
            _fix_joint(joint, position)
        elif joint.get("type") == "continuous":
            continuous.append(name)
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit")
            limit.set("lower", "-1e6")
            limit.set("upper", "1e6")
    return continuous


def box_inertia(mass: float, size: list[float]) -> np.ndarray:
    x, y, z = size
    return mass / 12.0 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])


def with_payload(xml: str, ee_link: str, payload: PayloadConfig | None, fraction: float = 1.0) -> str:
    """The URDF text with ``fraction`` of the payload fixed to ``ee_link`` (unchanged if none)."""
    root = _parse(xml)
    links = {link.get("name") for link in urdf_links(root)}
    if ee_link not in links:
        raise ModelError(f"robot.ee_frame: '{ee_link}' is not a link of the URDF (links: {', '.join(sorted(links))})")
    if payload is None or payload.mass_kg * fraction <= 0:
        return xml
    mass = payload.mass_kg * fraction
    inertia = (
        np.array(payload.inertia_kg_m2) * fraction
        if payload.inertia_kg_m2 is not None
        else box_inertia(mass, payload.size_m)
    )
    link = ET.SubElement(root, "link", name=PAYLOAD_LINK)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=" ".join(f"{v:.10g}" for v in payload.com_offset_m), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=f"{mass:.10g}")
    ET.SubElement(
        inertial,
        "inertia",
        ixx=f"{inertia[0]:.10g}",
        ixy="0",
        ixz="0",
        iyy=f"{inertia[1]:.10g}",
        iyz="0",
        izz=f"{inertia[2]:.10g}",
    )
    joint = ET.SubElement(root, "joint", name=f"{PAYLOAD_LINK}_joint", type="fixed")
    ET.SubElement(joint, "parent", link=ee_link)
    ET.SubElement(joint, "child", link=PAYLOAD_LINK)
    ET.SubElement(joint, "origin", xyz="0 0 0", rpy="0 0 0")
    return ET.tostring(root, encoding="unicode")


@dataclass(frozen=True)
class JointLimits:
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    velocity_rad_s: np.ndarray
    torque_nm: np.ndarray
    acceleration_rad_s2: np.ndarray | None


@dataclass(frozen=True)
class RobotSetup:
    """Everything a run needs to build the plant and the controller model, resolved once."""

    name: str
    plant_urdf: str
    model_urdf: str
    joint_names: tuple[str, ...]
    ee_link: str
    tool_offset_m: np.ndarray
    limits: JointLimits
    initial_q: np.ndarray
    gravity_m_s2: float

    @property
    def n(self) -> int:
        return len(self.joint_names)


def build_robot_setup(config: ScenarioConfig) -> RobotSetup:
    rc = config.robot
    source = urdf_path(rc)
    root = _parse(source.read_text())
    dropped = resolve_meshes(root, source.parent.resolve(), rc.package_dirs)
    if dropped:
        log.warning(
            "%s: %d mesh file(s) not found, the robot is simulated without them (first: %s; "
            "set robot.package_dirs for package:// paths)",
            source,
            len(dropped),
            dropped[0],
        )
    _check_locked([j.get("name") for j in urdf_joints(root) if j.get("type") in ACTUATED], rc.locked_joints)
    continuous = prepare_joints(root, select_chain(root, rc.ee_frame, rc.locked_joints))
    joint_dynamics(root, rc.joint_dynamics, source)
    check_inertias(root, source)
    base = ET.tostring(root, encoding="unicode")
    joints = [j for j in urdf_joints(root) if j.get("type") in ACTUATED]
    names = tuple(j.get("name") for j in joints)
    fraction = config.payload.known_fraction if config.payload is not None else 1.0
    plant_urdf = with_payload(base, rc.ee_frame, config.payload, 1.0)
    model_urdf = with_payload(base, rc.ee_frame, config.payload, fraction)

    def urdf_limit(attr: str, default: float) -> np.ndarray:
        values = []
        for j in joints:
            lim = j.find("limit")
            values.append(float(lim.get(attr, default)) if lim is not None else default)
        return np.array(values)

    lower, upper = urdf_limit("lower", -np.inf), urdf_limit("upper", np.inf)
    for j, (lo, hi) in zip(joints, zip(lower, upper)):
        if j.get("name") in continuous or lo >= hi:
            lower[names.index(j.get("name"))], upper[names.index(j.get("name"))] = -np.inf, np.inf
    if rc.position_limits_rad is not None:
        lower, upper = np.array(rc.position_limits_rad.lower), np.array(rc.position_limits_rad.upper)
    velocity = np.array(rc.velocity_limits_rad_s) if rc.velocity_limits_rad_s else urdf_limit("velocity", np.inf)
    torque = np.array(rc.torque_limits_nm) if rc.torque_limits_nm else urdf_limit("effort", np.inf)
    if np.any(~np.isfinite(torque)) or np.any(torque <= 0):
        raise ModelError("robot.torque_limits_nm: the URDF gives no effort limit for every joint; set them")
    if np.any(~np.isfinite(velocity)) or np.any(velocity <= 0):
        raise ModelError("robot.velocity_limits_rad_s: the URDF gives no velocity limit for every joint; set them")
    if rc.acceleration_limits_rad_s2 is not None:
        accel: np.ndarray | None = np.array(rc.acceleration_limits_rad_s2)
    elif rc.model is not None:
        accel = BUILTIN[rc.model].acceleration_limits
    else:
        accel = None
    q0 = np.array(rc.initial_q_rad) if rc.initial_q_rad is not None else np.zeros(len(names))
    outside = np.flatnonzero((q0 < lower) | (q0 > upper))
    if outside.size:
        i = int(outside[0])
        raise ModelError(
            f"robot.initial_q_rad: {names[i]} = {q0[i]:g} rad is outside its limits [{lower[i]:.4g}, {upper[i]:.4g}]"
        )
    return RobotSetup(
        name=rc.model or Path(rc.urdf or "robot").stem,
        plant_urdf=plant_urdf,
        model_urdf=model_urdf,
        joint_names=names,
        ee_link=rc.ee_frame,
        tool_offset_m=np.array(rc.tool_offset_m, dtype=float),
        limits=JointLimits(lower, upper, velocity, torque, accel),
        initial_q=q0,
        gravity_m_s2=config.simulation.gravity_m_s2,
    )
