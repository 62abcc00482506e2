"""Robot models: URDF resolution, the payload as a rigid body on the flange, limits, and the
Pinocchio model the controllers use.

One URDF text feeds both the controller model (Pinocchio) and the plant (PyBullet). The payload is
added to the text as a link fixed to the end-effector link, so both engines see the same rigid body;
the controller's copy can carry only a fraction of it (``payload.known_fraction``) to study model
mismatch. Limits are resolved once here: the URDF's, then the scenario's overrides.
"""

from __future__ import annotations

import errno
import logging
import os
import sys
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hmpc_cli.errors import ModelError
from hmpc_cli.robots.catalog import BUILTIN, builtin_urdf_path

if TYPE_CHECKING:  # the schema's types, for annotations only
    from hmpc_cli.config import PayloadConfig, RobotConfig, ScenarioConfig

log = logging.getLogger("hmpc")

ACTUATED = ("revolute", "continuous", "prismatic")
PAYLOAD_LINK = "hmpc_payload"
TOOL_FRAME = "hmpc_tool"


def urdf_path(robot: RobotConfig) -> Path:
    """The URDF file: a built-in model's, a path, or ``package://pkg/...`` looked up as meshes are
    (robot.package_dirs, ROS_PACKAGE_PATH, AMENT_PREFIX_PATH, the share folder of packages installed
    from PyPI with cmeel such as example-robot-data)."""
    if robot.model is not None:
        return builtin_urdf_path(robot.model)
    name = robot.urdf or ""
    if name.startswith("package://"):
        found = find_mesh(name, Path.cwd(), package_roots(None, robot.package_dirs))
        if found is None:
            raise ModelError(f"robot.urdf: {name} is in none of the package folders searched (set robot.package_dirs)")
        return found
    path = Path(name)
    if not path.is_file():
        raise ModelError(f"{path}: {_not_a_file(path)}")
    return path


def _not_a_file(path: Path) -> str:
    """Why ``path`` is no URDF file to read: each case in its own words (all read "no such file" once)."""
    try:
        path.resolve(strict=True)
    except RuntimeError:  # Python < 3.13 raises it for a loop
        return "a loop of symbolic links, not a URDF file"
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "a loop of symbolic links, not a URDF file"
        return "no such URDF file"
    if path.is_dir():
        return "a folder, not a URDF file"
    return "not a regular file (a pipe or a device?), not a URDF file"


def urdf_text(robot: RobotConfig) -> str:
    return urdf_path(robot).read_text()


def package_roots(urdf_dir: Path | None, package_dirs: list[str]) -> list[Path]:
    """Where ``package://name/...`` is looked up, in order: the scenario's ``robot.package_dirs``,
    ROS_PACKAGE_PATH, ament's share folders (AMENT_PREFIX_PATH), the URDF's own folder and its
    parents (a description package usually holds its URDF and meshes side by side), and the share
    folders of packages installed from PyPI with cmeel (example-robot-data: ``cmeel.prefix/share``)."""
    roots = [Path(d) for d in package_dirs]
    roots += [Path(d) for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    roots += [Path(d) / "share" for d in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if d]
    if urdf_dir is not None:
        roots += [urdf_dir, *urdf_dir.parents]
    cmeel = [Path(p) / "cmeel.prefix" / "share" for p in sys.path if p]
    roots += [share for share in cmeel if share.is_dir()]
    return roots


MESH_SUFFIXES = (".stl", ".obj", ".dae", ".ply")  # what PyBullet and Pinocchio's assimp read as meshes


def find_mesh(filename: str, urdf_dir: Path, roots: list[Path]) -> Path | None:
    """The file a URDF mesh reference names, or None: ``package://pkg/rest`` under a root that is
    the package folder itself or holds it; ``file://`` and absolute paths as they are; relative
    paths against the URDF's folder."""
    if not filename.lower().endswith(MESH_SUFFIXES) and not filename.lower().endswith(".urdf"):
        return None  # not a mesh (``../../etc/passwd``): never handed to an engine to read
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://") :].partition("/")
        for root in roots:
            for base in (root / package, root) if root.name == package else (root / package,):
                if (base / rest).is_file():
                    return (base / rest).resolve()
        return None
    path = Path(filename[len("file://") :] if filename.startswith("file://") else filename)
    path = path if path.is_absolute() else urdf_dir / path
    return path.resolve() if path.is_file() else None


def resolve_meshes(root: ET.Element, urdf_dir: Path, package_dirs: list[str]) -> list[str]:
    """Point every mesh of ``root`` at an absolute file, so the URDF text loads from anywhere.
    A visual or collision element whose mesh is not found is dropped (meshes only draw the robot:
    nothing here simulates contacts, and inertias come from ``<inertial>``); returns what was
    dropped."""
    roots = package_roots(urdf_dir, package_dirs)
    # a path (not package://) may name a mesh in the URDF's folder, its parent's tree (a description
    # package's urdf/ and meshes/ side by side) or a package root given or on the search paths, never
    # elsewhere on the machine (issue 30: ``../../../../etc/passwd``)
    here = urdf_dir.resolve()
    allowed = [here.parent, *(r.resolve() for r in roots if r.resolve() not in here.parents)]
    missing = []
    for link in urdf_links(root):
        for element in list(link):
            if element.tag not in ("visual", "collision"):
                continue
            mesh = element.find("geometry/mesh")
            if mesh is None or not mesh.get("filename"):
                continue
            name = mesh.get("filename")
            found = (
                None
                if name.startswith("package://") and ".." in Path(name[10:]).parts
                else (find_mesh(name, urdf_dir, roots))
            )
            if found is not None and not name.startswith("package://"):
                found = found if any(found.is_relative_to(a) for a in allowed) else None
            if found is None:
                missing.append(f"{link.get('name')}: {mesh.get('filename')}")
                link.remove(element)
            else:
                mesh.set("filename", str(found))
    return missing


def urdf_joints(root: ET.Element) -> list[ET.Element]:
    """The URDF's joints: the ``<joint>`` children of ``<robot>``. Not ``urdf_joints(root)``: a
    ``<transmission>`` (most ROS URDFs carry one per joint) names its joint in a ``<joint>`` element
    too, and a walk of every descendant would take that for the joint."""
    return root.findall("joint")


def urdf_links(root: ET.Element) -> list[ET.Element]:
    """The URDF's links: the ``<link>`` children of ``<robot>`` (see ``urdf_joints``)."""
    return root.findall("link")


def _parse(xml: str) -> ET.Element:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise ModelError(f"not a valid URDF ({exc})") from None
    if root.tag != "robot":
        raise ModelError(f"not a URDF: the root element is <{root.tag}>, expected <robot>")
    return root


def _check_locked(actuated: list[str], locked: dict[str, float]) -> None:
    unknown = [name for name in locked if name not in actuated]
    if unknown:
        raise ModelError(
            f"robot.locked_joints: '{unknown[0]}' is not a moving joint of the URDF (joints: {', '.join(actuated)})"
        )


def select_chain(root: ET.Element, ee_link: str, locked: dict[str, float], warn: bool = True) -> dict[str, float]:
    """The arm is the chain of joints from the URDF's root to ``ee_link``: the moving joints off it (the
    other arm, a head, a gripper's fingers, a mobile base's wheels) are locked, at 0 or at their value
    in ``locked``, with one warning that counts them. A floating or planar joint (a mobile base's) is
    made fixed in place (in ``root``), with a warning. Returns the locks: ``locked`` and those."""
    joints = urdf_joints(root)
    links = {link.get("name") for link in urdf_links(root)}
    if ee_link not in links:
        raise ModelError(f"robot.ee_frame: '{ee_link}' is not a link of the URDF (links: {', '.join(sorted(links))})")
    by_child = {j.find("child").get("link"): j for j in joints if j.find("child") is not None}
    names = {j.get("name") for j in joints}
    for j in joints:
        mimic = j.find("mimic")
        if mimic is not None and mimic.get("joint") not in names:
            raise ModelError(
                f"robot.urdf: joint {j.get('name')} mimics '{mimic.get('joint')}', which the URDF does not define"
            )
    roots = sorted(links - set(by_child))
    if len(roots) > 1:
        raise ModelError(
            f"robot.urdf: {len(roots)} root links ({', '.join(roots[:5])}): a robot is one tree of links from one "
            "root (a joint must attach each of the others)"
        )
    chain, link, seen = set(), ee_link, {ee_link}
    while link in by_child:
        joint = by_child[link]
        chain.add(joint.get("name"))
        link = joint.find("parent").get("link") if joint.find("parent") is not None else None
        if link in seen:
            raise ModelError(f"robot.ee_frame: the links above '{ee_link}' form a loop at '{link}'")
        seen.add(link)
    free = [j for j in joints if j.get("type") in ("floating", "planar")]
    if free and warn:
        log.warning(
            "%s joint(s) taken as fixed (a mobile base stands still here): %s",
            "/".join(sorted({j.get("type") for j in free})),
            ", ".join(j.get("name") for j in free),
        )
    for joint in free:
        joint.set("type", "fixed")
    off = [
        j.get("name")
        for j in joints
        if j.get("type") in ACTUATED and j.get("name") not in chain and j.find("mimic") is None
        and j.get("name") not in locked
    ]  # fmt: skip
    if off and warn:
        log.warning(
            "robot.ee_frame '%s': %d moving joint(s) off the chain from '%s' to it locked at 0 (robot.locked_joints "
            "sets them): %s",
            ee_link,
            len(off),
            link,
            ", ".join(off[:8]) + (f" and {len(off) - 8} more" if len(off) > 8 else ""),
        )
    return {**{name: 0.0 for name in off}, **locked}


def count_actuated_joints(xml: str, locked: dict[str, float] | None = None, ee_link: str | None = None) -> int:
    """The joints the controllers move: actuated, on the chain to ``ee_link`` (when given), neither
    locked nor mimicking another."""
    root = _parse(xml)
    locked = locked or {}
    if ee_link is not None:
        _check_locked([j.get("name") for j in urdf_joints(root) if j.get("type") in ACTUATED], locked)
        locked = select_chain(root, ee_link, locked, warn=False)
    actuated = [j for j in urdf_joints(root) if j.get("type") in ACTUATED]
    names = [j.get("name") for j in actuated]
    _check_locked(names, locked)
    return sum(1 for j in actuated if j.get("name") not in locked and j.find("mimic") is None)


def _fix_joint(joint: ET.Element, position: float) -> None:
    """Turn ``joint`` into a fixed joint whose origin is where the moving one put its child at
    ``position`` (URDF: child frame = origin(xyz, rpy) · motion(axis, position))."""
    from scipy.spatial.transform import Rotation

    origin = joint.find("origin")
    if origin is None:
        origin = ET.SubElement(joint, "origin")
    xyz = np.array([float(v) for v in (origin.get("xyz") or "0 0 0").split()])
    R = Rotation.from_euler("xyz", [float(v) for v in (origin.get("rpy") or "0 0 0").split()])
    axis_element = joint.find("axis")
    axis = np.array([float(v) for v in (axis_element.get("xyz") if axis_element is not None else "1 0 0").split()])
    axis = axis / np.linalg.norm(axis)
    if joint.get("type") == "prismatic":
        xyz = xyz + R.apply(axis * position)
    else:
        R = R * Rotation.from_rotvec(axis * position)
    origin.set("xyz", " ".join(f"{v:.17g}" for v in xyz))
    with warnings.catch_warnings():  # at a pitch of ±90° the rpy are one choice of many: still the rotation
        warnings.simplefilter("ignore", UserWarning)
        rpy = R.as_euler("xyz")
    origin.set("rpy", " ".join(f"{v:.17g}" for v in rpy))
    joint.set("type", "fixed")
    for tag in ("axis", "limit", "mimic", "dynamics", "safety_controller", "calibration"):
        for element in joint.findall(tag):
            joint.remove(element)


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
