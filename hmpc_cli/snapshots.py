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
from dataclasses import dataclass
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
    child_links = {c.get("link") for joint in urdf_joints(root) for c in joint.findall("child")}
    for link in urdf_links(root):
        if link.find("visual") is not None:
            continue
        name = link.get("name")
        if name not in child_links:  # the root: a pedestal plate on the floor, under the sticks
            plate = ("cylinder", {"radius": f"{3 * radius:.4g}", "length": f"{radius:.4g}"})
            _visual(link, f"0 0 {radius / 2:.4g}", "0 0 0", plate, JOINT_COLOUR)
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
    """One PyBullet DIRECT client with the render URDF (and, once ``add_floor`` ran, a floor); poses
    it and renders with TinyRenderer."""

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

    def add_floor(self, points: np.ndarray) -> None:
        """A checkered floor at the base's height under ``points`` (the scene), in tiles of a round
        size about a sixth of its extent: flat boxes, cheap for TinyRenderer (a 200 m textured plane
        cost 2.5 x the robot's own rendering)."""
        p = self._p
        # the base link's frame, under its centre of mass (which PyBullet reports as the base's position)
        com, turn = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        local = p.getDynamicsInfo(self.body, -1, physicsClientId=self.client)[3]
        inverse = p.invertTransform(local, [0.0, 0.0, 0.0, 1.0])
        z = float(p.multiplyTransforms(com, turn, *inverse)[0][2])
        lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
        extent = float((hi - lo).max())
        tile = _round_size(max(extent, 0.2) / 6)
        first = np.floor((lo - 1.5 * tile) / tile).astype(int)
        last = np.ceil((hi + 1.5 * tile) / tile).astype(int)
        shapes = {}
        for parity, rgba in ((0, FLOOR_COLOURS[0]), (1, FLOOR_COLOURS[1])):
            shapes[parity] = p.createVisualShape(
                p.GEOM_BOX, halfExtents=[tile / 2, tile / 2, 1e-3], rgbaColor=rgba, physicsClientId=self.client
            )
        for i in range(first[0], last[0]):
            for j in range(first[1], last[1]):
                p.createMultiBody(
                    0,
                    baseVisualShapeIndex=shapes[(i + j) % 2],
                    basePosition=[(i + 0.5) * tile, (j + 0.5) * tile, z - 1e-3],
                    physicsClientId=self.client,
                )

    def image(
        self, view: list[float], projection: list[float], size: tuple[int, int] = IMAGE_SIZE
    ) -> tuple[np.ndarray, np.ndarray]:
        """The RGB picture and its depth buffer (OpenGL's: (z_ndc + 1) / 2 of the nearest surface)."""
        p = self._p
        w, h = size
        _, _, rgba, depth, _ = p.getCameraImage(
            w,
            h,
            viewMatrix=view,
            projectionMatrix=projection,
            renderer=p.ER_TINY_RENDERER,
            lightDirection=[1.0, 1.0, 2.0],
            shadow=0,
            physicsClientId=self.client,
        )
        rgb = np.reshape(np.asarray(rgba, dtype=np.uint8), (h, w, 4))[:, :, :3]
        return rgb, np.reshape(np.asarray(depth, dtype=np.float32), (h, w))

    def close(self) -> None:
        self._p.disconnect(self.client)


FLOOR_COLOURS = ([0.88, 0.89, 0.91, 1.0], [0.78, 0.80, 0.84, 1.0])
CAMERA_PITCH_DEG = -22.0
CAMERA_YAWS_DEG = tuple(range(0, 360, 15))
PREFERRED_YAW_DEG = 50.0  # front-right, the view when the path looks the same from everywhere


def _round_size(value: float) -> float:
    """1, 2 or 5 times a power of ten, the nearest not above ``value``."""
    power = 10 ** math.floor(math.log10(value))
    return max(m * power for m in (1, 2, 5) if m * power <= value)


@dataclass(frozen=True)
class Camera:
    """PyBullet's view and projection matrices, their product (world -> clip) and the clip planes."""

    view: list[float]
    projection: list[float]
    M: np.ndarray
    near: float
    far: float
    size: tuple[int, int] = IMAGE_SIZE  # width, height in pixels


def _view(points: np.ndarray, yaw_deg: float, size: tuple[int, int] = IMAGE_SIZE) -> Camera:
    import pybullet as p

    lo, hi = points.min(axis=0), points.max(axis=0)
    target = (lo + hi) / 2
    extent = float(np.linalg.norm(hi - lo))
    fov = 40.0
    distance = max(0.3, 0.45 * extent / math.tan(math.radians(fov / 2)))
    view = p.computeViewMatrixFromYawPitchRoll(target.tolist(), distance, yaw_deg, CAMERA_PITCH_DEG, 0.0, 2)
    w, h = size
    near, far = 0.02, 20 * distance + 10
    projection = p.computeProjectionMatrixFOV(fov, w / h, near, far)
    M = np.array(projection).reshape(4, 4).T @ np.array(view).reshape(4, 4).T
    return Camera(list(view), list(projection), M, near, far, size)


def _camera(points: np.ndarray, path: np.ndarray | None = None, size: tuple[int, int] = IMAGE_SIZE) -> Camera:
    """A view from above, framing ``points``, from the side that shows ``path`` (the reference) the
    widest: of every 15° of yaw, the one where the path's projection spreads most (the sum of its
    two principal extents; seen edge-on a path is a line), ties to the front-right."""
    points = np.vstack([points.min(axis=0), points.max(axis=0)])  # the views frame its box: reduced once, not per yaw
    if path is None or len(path) < 2:
        return _view(points, PREFERRED_YAW_DEG, size)

    def spread(yaw: float) -> float:
        pixels = _to_pixels(_view(points, yaw, size).M, path, size)
        pixels = pixels[np.isfinite(pixels).all(axis=1)]
        if len(pixels) < 2:
            return 0.0
        return float(np.sqrt(np.maximum(np.linalg.eigvalsh(np.cov(pixels.T)), 0.0)).sum())

    scores = {yaw: spread(yaw) for yaw in CAMERA_YAWS_DEG}
    best = max(scores.values())
    near = [yaw for yaw, score in scores.items() if score >= 0.97 * best]  # within 3 %: as good
    return _view(points, min(near, key=lambda yaw: abs((yaw - PREFERRED_YAW_DEG + 180) % 360 - 180)), size)


def _to_pixels(M: np.ndarray, points: np.ndarray, size: tuple[int, int] = IMAGE_SIZE) -> np.ndarray:
    w, h = size
    clip = np.c_[points, np.ones(len(points))] @ M.T
    ndc = clip[:, :3] / clip[:, 3:4]
    return np.c_[(ndc[:, 0] + 1) / 2 * w, (1 - ndc[:, 1]) / 2 * h]


def visible(camera: Camera, points: np.ndarray, depth: np.ndarray, tolerance_m: float = 0.01) -> np.ndarray:
    """Which of ``points`` the rendered scene does not hide: each one's distance along the view
    against the depth buffer's at its pixel, both in metres (a path behind the arm is drawn behind
    it). Off-picture points: False."""
    h, w = depth.shape
    clip = np.c_[points, np.ones(len(points))] @ camera.M.T
    with np.errstate(divide="ignore", invalid="ignore"):
        ndc = clip[:, :3] / clip[:, 3:4]
    x = np.floor((ndc[:, 0] + 1) / 2 * w)
    y = np.floor((1 - ndc[:, 1]) / 2 * h)
    inside = np.isfinite(ndc).all(axis=1) & (x >= 0) & (x < w) & (y >= 0) & (y < h) & (clip[:, 3] > 0)
    out = np.zeros(len(points), dtype=bool)
    d = depth[y[inside].astype(int), x[inside].astype(int)].astype(float)
    n, f = camera.near, camera.far
    surface = f * n / (f - (f - n) * d)  # the buffer's OpenGL depth, as a distance along the view
    out[inside] = clip[inside, 3] <= surface + tolerance_m  # clip w: the point's distance along the view
    return out


def hidden_as_nan(pixels: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """Pixel coordinates with the hidden points NaN (a line drawn through them breaks there)."""
    out = pixels.astype(float).copy()
    out[~seen] = np.nan
    return out


def tool_axes(quaternions: np.ndarray) -> np.ndarray:
    """The end-effector's z axis (the tool's approach direction) in the world, from (x, y, z, w)
    quaternions: the paper's red orientation arrows (Fig. 5)."""
    x, y, z, w = (quaternions[:, i] for i in range(4))
    return np.c_[2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)]


ARROWS = 10  # orientation arrows along each path
ARROW_COLOUR = "#e41a1c"


def open_scene(
    rollouts: list[Rollout],
    setup: RobotSetup,
    payload_size_m=None,
    payload_offset_m=None,
    ticks=None,
    size: tuple[int, int] = IMAGE_SIZE,
) -> tuple[_Renderer, Camera]:
    """The renderer with a floor and the camera for these rollouts: framing the arm at ``ticks``
    (default 24 spread over the run) and every path, from the side that shows the reference widest."""
    renderer = _Renderer(setup, render_urdf(setup, payload_size_m, payload_offset_m))
    try:
        K = min(r.steps for r in rollouts)
        ticks = np.linspace(0, K - 1, min(K, 24)).astype(int) if ticks is None else ticks
        frames = [renderer.pose(r.q[min(int(k), r.steps - 1)]) for r in rollouts for k in ticks]
        desired = rollouts[0].position_desired[np.isfinite(rollouts[0].position_desired).all(axis=1)]
        paths = np.vstack([r.position[: r.steps] for r in rollouts] + [desired])
        paths = paths[np.isfinite(paths).all(axis=1)]
        scene = np.vstack([*frames, paths])
        camera = _camera(scene, desired[:: max(1, len(desired) // 400)], size)
        renderer.add_floor(scene)
    except BaseException:
        renderer.close()
        raise
    return renderer, camera


def scene_extent(rollouts: list[Rollout]) -> float:
    """The size of the paths' bounding box (m): the orientation arrows' scale."""
    points = np.vstack([r.position[: r.steps] for r in rollouts] + [rollouts[0].position_desired])
    points = points[np.isfinite(points).all(axis=1)]
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) if len(points) else 1.0


def write_snapshots(
    path: Path, rollouts: list[Rollout], setup: RobotSetup, payload_size_m=None, payload_offset_m=None, count: int = 6
) -> Path:
    """``snapshots.png``: one row per controller, one column per instant (``pick_instants``). On each
    picture the reference path (black dashed, over) and the controller's (its colour, under it), both
    hidden where the arm is in front of them; red arrows: the tool's z axis along the path (thin) and
    now (bold); the dot: the end effector now."""
    from hmpc_cli.plots import controller_colors, kept_figure, pyplot, save_png

    plt = pyplot()
    instants = pick_instants(rollouts, count)
    renderer, camera = open_scene(rollouts, setup, payload_size_m, payload_offset_m, instants)
    try:
        w, h = IMAGE_SIZE
        rows, cols = len(rollouts), len(instants)
        fig, axes = kept_figure(
            "snapshots", (rows, cols), nrows=rows, ncols=cols, figsize=(2.4 * cols, 2.1 * rows + 0.6), squeeze=False
        )
        colors = controller_colors(plt)
        arrow_m = 0.07 * scene_extent(rollouts)
        ref = rollouts[0]
        desired = ref.position_desired[:: max(1, ref.steps // 800)]
        for i, r in enumerate(rollouts):
            color = colors[i % len(colors)]
            actual = r.position[: r.steps : max(1, r.steps // 800)]
            along = np.linspace(0, r.steps - 1, ARROWS).astype(int)
            for j, k in enumerate(instants):
                k = min(k, r.steps - 1)
                renderer.pose(r.q[k])
                rgb, depth = renderer.image(camera.view, camera.projection)
                a = axes[i, j]
                a.imshow(rgb, interpolation="bilinear")
                for points, style in (
                    (actual, dict(color=color, lw=2.0, alpha=0.85, solid_capstyle="butt")),
                    (desired, dict(color="k", lw=0.9, dashes=(3, 2))),
                ):
                    pixels = hidden_as_nan(_to_pixels(camera.M, points), visible(camera, points, depth))
                    a.plot(pixels[:, 0], pixels[:, 1], **style)
                _arrows(a, camera, depth, r.position[along], tool_axes(r.quaternion[along]), arrow_m, 0.8)
                _arrows(a, camera, None, r.position[k : k + 1], tool_axes(r.quaternion[k : k + 1]), arrow_m, 1.8)
                here = _to_pixels(camera.M, r.position[k : k + 1])
                a.plot(here[:, 0], here[:, 1], "o", color=color, ms=4, mec="k", mew=0.5, zorder=6)
                a.set_xlim(0, w)
                a.set_ylim(h, 0)
                a.set_xticks([])
                a.set_yticks([])
                a.set_title(f"t = {r.t[k]:.2f} s", fontsize=8)
                if j == 0:
                    a.set_ylabel(r.controller, fontsize=9)
        fig.suptitle(
            "Robot at the start, the end and where the controllers differ most; end-effector path (its colour) and "
            "reference (black dashed); red arrows: the tool's z axis",
            fontsize=9,
        )
        fig.subplots_adjust(left=0.04, right=0.995, top=1 - 0.5 / fig.get_figheight(), bottom=0.01, wspace=0.03)
        save_png(fig, path)
    finally:
        renderer.close()
    return path


def _arrows(ax, camera: Camera, depth, bases: np.ndarray, axes_: np.ndarray, length_m: float, lw: float) -> None:
    """Arrows from ``bases`` along ``axes_`` (world), ``length_m`` long, those whose base the arm
    hides left out (``depth`` None: all drawn)."""
    ok = np.isfinite(bases).all(axis=1) & np.isfinite(axes_).all(axis=1)
    bases, axes_ = bases[ok], axes_[ok]
    if depth is not None:
        seen = visible(camera, bases, depth)
        bases, axes_ = bases[seen], axes_[seen]
    start, end = _to_pixels(camera.M, bases), _to_pixels(camera.M, bases + length_m * axes_)
    for (x0, y0), (x1, y1) in zip(start, end):
        ax.annotate(
            "",
            xy=(x1, y1),
            xytext=(x0, y0),
            arrowprops=dict(
                arrowstyle="-|>", color=ARROW_COLOUR, lw=lw, mutation_scale=6 + 2 * lw, shrinkA=0, shrinkB=0
            ),
            zorder=5,
        )
