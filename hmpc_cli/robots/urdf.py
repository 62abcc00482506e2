"""Reading a URDF: where it is (a file, a package:// path, a built-in model), its meshes resolved
against the package folders, its joints and links (only ``<robot>``'s own children), and the chain to
the end-effector link (every joint off it locked, a floating or planar base fixed, with a warning)."""

from __future__ import annotations

import errno
import logging
import os
import sys
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hmpc_cli.errors import ModelError
from hmpc_cli.robots.catalog import builtin_urdf_path

if TYPE_CHECKING:  # the schema's types, for annotations only
    from hmpc_cli.config import RobotConfig

log = logging.getLogger("hmpc")

ACTUATED = ("revolute", "continuous", "prismatic")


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


def without_geometry(xml: str) -> str:
    """The URDF without its links' ``<visual>`` and ``<collision>`` elements: what a simulator of the
    joints needs (no contacts: a fixed base, no self-collision, nothing else in the world; inertias
    from the ``<inertial>`` elements). Loading an arm's meshes took PyBullet 0.3–1.4 s a rollout
    (UR5 0.28 s, Kinova 0.51, Baxter 1.36), its dynamics 4–6 ms."""
    root = ET.fromstring(xml)
    for link in urdf_links(root):
        for element in link.findall("visual") + link.findall("collision"):
            link.remove(element)
    return ET.tostring(root, encoding="unicode")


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
