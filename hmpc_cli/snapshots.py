"""Robot snapshots (paper Fig. 5): the arm drawn at a few instants of each controller's run, with the
end-effector path, rendered headless by PyBullet's CPU renderer (TinyRenderer: no display, no GPU).

Links that carry no visual geometry (the built-in RS007N / RS020N models, or a URDF whose meshes
were not found) are drawn as sticks: a cylinder from each link's frame to each child joint and a
sphere at each joint; a link with collision but no visual geometry shows its collision geometry; a
payload with a box size shows as that box. Only the rendering client sees these shapes.

The instants are the start, the end and those where the controllers differ most (the largest
spread of their task errors, ‖e_pos‖ + 0.1 m/rad · ‖e_ori‖, apart from each other), so for the
singularity scenario the wrist passage.
"""

from __future__ import annotations

import math
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from hmpc_cli.robots.robot import PAYLOAD_LINK, RobotSetup, urdf_joints, urdf_links
from hmpc_cli.rollout import Rollout

IMAGE_SIZE = (360, 300)  # width, height of each panel in pixels
ORIENTATION_LENGTH_M = 0.1  # metres per radian when errors of both kinds are added
STICK_COLOUR = "0.62 0.64 0.68 1"
JOINT_COLOUR = "0.35 0.37 0.42 1"


def _rpy_from_z_to(direction: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (URDF's fixed-axis X-Y-Z) of a rotation taking the z axis onto ``direction``."""
    import pinocchio as pin

    d = direction / np.linalg.norm(direction)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s, c = np.linalg.norm(axis), float(z @ d)
    if s >= 1e-12:
        return tuple(float(v) for v in pin.rpy.matrixToRpy(pin.exp3(axis / s * math.atan2(s, c))))
    R = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])  # along z, or against it
    return tuple(float(v) for v in pin.rpy.matrixToRpy(R))


def render_urdf(setup: RobotSetup, payload_size_m: list[float] | None = None, payload_offset_m=None) -> str:
    """The plant's URDF with stick visuals on the links that have none (for pictures only)."""
    root = ET.fromstring(setup.plant_urdf)
    children: dict[str, list[np.ndarray]] = {}
    for joint in urdf_joints(root):
        parent, origin = joint.find("parent"), joint.find("origin")
        xyz = np.array([float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()])
        if parent is not None:
            children.setdefault(parent.get("link"), []).append(xyz)
    reach = sum(float(np.linalg.norm(x)) for xs in children.values() for x in xs)
    radius = float(np.clip(0.035 * reach, 0.008, 0.06))
    for link in urdf_links(root):
        if link.find("visual") is not None:
            continue
        name = link.get("name")
        collision = link.find("collision")
        if collision is not None and collision.find("geometry") is not None:
            visual = ET.SubElement(link, "visual")
            for element in collision:
                visual.append(element)
            continue
        if name == PAYLOAD_LINK:
            if payload_size_m is not None:
                offset = " ".join(f"{v:.6g}" for v in (payload_offset_m or [0, 0, 0]))
                _visual(
                    link,
                    offset,
                    "0 0 0",
                    ("box", {"size": " ".join(f"{v:.6g}" for v in payload_size_m)}),
                    "0.85 0.55 0.2 1",
                )
            continue
        for xyz in children.get(name, []):
            length = float(np.linalg.norm(xyz))
            if length < 1e-3:
                continue
            rpy = " ".join(f"{v:.6g}" for v in _rpy_from_z_to(xyz))
            middle = " ".join(f"{v:.6g}" for v in xyz / 2)
            _visual(
                link, middle, rpy, ("cylinder", {"radius": f"{radius:.4g}", "length": f"{length:.6g}"}), STICK_COLOUR
            )
        _visual(link, "0 0 0", "0 0 0", ("sphere", {"radius": f"{1.3 * radius:.4g}"}), JOINT_COLOUR)
    return ET.tostring(root, encoding="unicode")


def _visual(link, xyz: str, rpy: str, geometry: tuple[str, dict], rgba: str) -> None:
    visual = ET.SubElement(link, "visual")
    ET.SubElement(visual, "origin", xyz=xyz, rpy=rpy)
    shape = ET.SubElement(visual, "geometry")
    ET.SubElement(shape, geometry[0], **geometry[1])
    material = ET.SubElement(visual, "material", name=f"hmpc_{rgba.replace(' ', '_')}")
    ET.SubElement(material, "color", rgba=rgba)


def pick_instants(rollouts: list[Rollout], count: int = 6) -> list[int]:
    """Tick indices: the first, the last, and ``count − 2`` between where the controllers' task
    errors differ most (one controller: where its error is largest), at least K / (2 count) apart."""
    K = min(r.steps for r in rollouts)
    if K <= 1:
        return [0]
    errors = np.array(
        [
            np.linalg.norm(r.position_error[:K], axis=1)
            + ORIENTATION_LENGTH_M * np.linalg.norm(r.orientation_error[:K], axis=1)
            for r in rollouts
        ]
    )
    errors = np.nan_to_num(errors, nan=0.0, posinf=0.0)
    spread = errors.max(axis=0) - (errors.min(axis=0) if len(rollouts) > 1 else 0.0)
    gap = max(1, K // (2 * count))
    chosen = [0, K - 1]
    for k in np.argsort(-spread, kind="stable"):
        if len(chosen) >= count:
            break
        if spread[k] <= 0:
            break
        if all(abs(int(k) - c) >= gap for c in chosen):
            chosen.append(int(k))
    for k in np.linspace(0, K - 1, count + 2)[1:-1].astype(int):  # nothing differs: spread them evenly
        if len(chosen) >= count:
            break
        if all(abs(int(k) - c) >= gap for c in chosen):
            chosen.append(int(k))
    return sorted(set(chosen))


class _Renderer:
    """One PyBullet DIRECT client with the render URDF; poses it and renders with TinyRenderer."""

    def __init__(self, setup: RobotSetup, urdf_text: str) -> None:
        from hmpc_cli.simulator import import_pybullet, stdout_to_stderr

        p = self._p = import_pybullet()
        with stdout_to_stderr():
            self.client = p.connect(p.DIRECT)
            fd, path = tempfile.mkstemp(suffix=".urdf", prefix="hmpc_render_")
            try:
                with os.fdopen(fd, "w") as fh:
                    fh.write(urdf_text)
                self.body = p.loadURDF(path, useFixedBase=True, physicsClientId=self.client)
            finally:
                os.unlink(path)
        names = {}
        for j in range(p.getNumJoints(self.body, physicsClientId=self.client)):
            names[p.getJointInfo(self.body, j, physicsClientId=self.client)[1].decode()] = j
        self.joints = [names[name] for name in setup.joint_names]
        self.links = list(range(p.getNumJoints(self.body, physicsClientId=self.client)))

    def pose(self, q: np.ndarray) -> np.ndarray:
        """Set the joints to q; the world positions of the base and every link frame."""
        p = self._p
        for j, value in zip(self.joints, q):
            p.resetJointState(self.body, j, float(value), 0.0, physicsClientId=self.client)
        points = [p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)[0]]
        for link in self.links:
            points.append(
                p.getLinkState(self.body, link, computeForwardKinematics=True, physicsClientId=self.client)[4]
            )
        return np.array(points)

    def image(self, view: list[float], projection: list[float]) -> np.ndarray:
        p = self._p
        w, h = IMAGE_SIZE
        _, _, rgba, _, _ = p.getCameraImage(
            w,
            h,
            viewMatrix=view,
            projectionMatrix=projection,
            renderer=p.ER_TINY_RENDERER,
            lightDirection=[1.0, 1.0, 2.0],
            shadow=0,
            physicsClientId=self.client,
        )
        return np.reshape(np.asarray(rgba, dtype=np.uint8), (h, w, 4))[:, :, :3]

    def close(self) -> None:
        self._p.disconnect(self.client)


def _camera(points: np.ndarray) -> tuple[list[float], list[float], np.ndarray]:
    """A view from the front-right, above, framing ``points``; its matrices and their product."""
    import pybullet as p

    lo, hi = points.min(axis=0), points.max(axis=0)
    target = (lo + hi) / 2
    extent = float(np.linalg.norm(hi - lo))
    fov = 40.0
    distance = max(0.3, 0.45 * extent / math.tan(math.radians(fov / 2)))
    view = p.computeViewMatrixFromYawPitchRoll(target.tolist(), distance, 50.0, -22.0, 0.0, 2)
    w, h = IMAGE_SIZE
    projection = p.computeProjectionMatrixFOV(fov, w / h, 0.02, 20 * distance + 10)
    M = np.array(projection).reshape(4, 4).T @ np.array(view).reshape(4, 4).T
    return list(view), list(projection), M


def _to_pixels(M: np.ndarray, points: np.ndarray) -> np.ndarray:
    w, h = IMAGE_SIZE
    clip = np.c_[points, np.ones(len(points))] @ M.T
    ndc = clip[:, :3] / clip[:, 3:4]
    return np.c_[(ndc[:, 0] + 1) / 2 * w, (1 - ndc[:, 1]) / 2 * h]


def write_snapshots(
    path: Path, rollouts: list[Rollout], setup: RobotSetup, payload_size_m=None, payload_offset_m=None, count: int = 6
) -> Path:
    """``snapshots.png``: one row per controller, one column per instant (``pick_instants``)."""
    from hmpc_cli.plots import pyplot

    plt = pyplot()
    instants = pick_instants(rollouts, count)
    renderer = _Renderer(setup, render_urdf(setup, payload_size_m, payload_offset_m))
    try:
        frames = [renderer.pose(r.q[min(k, r.steps - 1)]) for r in rollouts for k in instants]
        paths = np.vstack([r.position[: r.steps] for r in rollouts] + [rollouts[0].position_desired])
        paths = paths[np.isfinite(paths).all(axis=1)]
        view, projection, M = _camera(np.vstack([*frames, paths]))
        w, h = IMAGE_SIZE
        rows, cols = len(rollouts), len(instants)
        fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 2.1 * rows + 0.6), squeeze=False)
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        desired = _to_pixels(M, rollouts[0].position_desired[:: max(1, rollouts[0].steps // 800)])
        for i, r in enumerate(rollouts):
            color = colors[i % len(colors)]
            actual = _to_pixels(M, r.position[: r.steps : max(1, r.steps // 800)])
            for j, k in enumerate(instants):
                k = min(k, r.steps - 1)
                renderer.pose(r.q[k])
                a = axes[i, j]
                a.imshow(renderer.image(view, projection), interpolation="bilinear")
                a.plot(desired[:, 0], desired[:, 1], "k--", lw=0.7)
                a.plot(actual[:, 0], actual[:, 1], color=color, lw=1.0)
                here = _to_pixels(M, r.position[k : k + 1])
                a.plot(here[:, 0], here[:, 1], "o", color=color, ms=4, mec="k", mew=0.5)
                a.set_xlim(0, w)
                a.set_ylim(h, 0)
                a.set_xticks([])
                a.set_yticks([])
                a.set_title(f"t = {r.t[k]:.2f} s", fontsize=8)
                if j == 0:
                    a.set_ylabel(r.controller, fontsize=9)
        fig.suptitle(
            "Robot at the start, the end and where the controllers differ most; end-effector path (dashed: reference)",
            fontsize=9,
        )
        fig.subplots_adjust(left=0.04, right=0.995, top=1 - 0.5 / fig.get_figheight(), bottom=0.01, wspace=0.03)
        fig.savefig(path, dpi=110)
        plt.close(fig)
    finally:
        renderer.close()
    return path
