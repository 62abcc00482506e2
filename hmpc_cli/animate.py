"""``hmpc animate``: a run as a video, the robot of each controller side by side.

Each frame is rendered headless by PyBullet's CPU renderer (TinyRenderer), one panel per controller,
from one camera for the whole video (the snapshots' view: the side that shows the reference widest),
on the snapshots' floor. Over each panel: the reference path (black dashed) and the path the end
effector has travelled so far (the controller's colour), both hidden where the arm is in front of
them (the depth buffer), the end effector now (a dot) and the tool's z axis (a red arrow). Frames are
rendered in worker processes (the pictures are the cost) and written in order by
imageio, MP4 (H.264, through the ffmpeg binary of the ``imageio-ffmpeg`` package) or GIF; the file
is written under a temporary name and renamed into place, so an interrupted animation leaves nothing.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hmpc_cli.errors import ConfigError, OutputError

PANEL = (384, 320)  # width, height of each controller's picture (multiples of 16: H.264's blocks)
HEADER = 32  # pixels of text above the panels
PATH_POINTS = 600  # points of each path drawn (the run's ticks subsampled)
CHUNK = 8  # frames a worker renders per task
MAX_FRAMES = 100_000
FORMATS = (".mp4", ".gif")


@dataclass(frozen=True)
class Plan:
    """Everything a worker needs to draw any frame (plain data: it goes to spawned processes)."""

    run_dir: str
    names: list[str]
    ticks: np.ndarray  # (frames, controllers): each frame's tick of each rollout
    times: np.ndarray  # each frame's time (s)
    camera: object  # snapshots.Camera
    floor: np.ndarray  # the scene's bounding points, for the floor's tiles
    colours: list[tuple[int, int, int]]
    arrow_m: float


def frame_ticks(t_end_s: float, dt: float, steps: Sequence[int], fps: float) -> np.ndarray:
    """Each frame's tick in every rollout: frames at k / fps for k < round(t_end_s * fps) (a 30 s run
    at 30 fps: 900 frames, 30 s of video), the nearest tick, held at a rollout's last one when it
    stopped earlier (a diverged run stands still)."""
    count = max(1, int(round(t_end_s * fps)))
    if count > MAX_FRAMES:
        raise ConfigError(f"--fps {fps:g}: {count} frames for {t_end_s:g} s; at most {MAX_FRAMES}")
    times = np.arange(count) / fps
    ticks = np.rint(times / dt).astype(int)
    return np.stack([np.minimum(ticks, max(0, k - 1)) for k in steps], axis=1)


def output_path(run_dir: Path, out: str | Path | None) -> Path:
    """``--out`` (default ``RUN_DIR/animation.mp4``), checked: a known format, a folder that exists,
    no earlier file replaced."""
    path = Path(out) if out is not None else run_dir / "animation.mp4"
    option = "--out" if out is not None else "the default output"
    if path.suffix.lower() not in FORMATS:
        raise ConfigError(f"--out {path}: expected a .mp4 or .gif file name")
    if path.exists():
        raise ConfigError(f"{option} {path}: exists; give another --out (an earlier file is never replaced)")
    if not path.parent.is_dir():
        raise ConfigError(f"--out {path}: the folder {path.parent} does not exist")
    return path


def animate(
    run_dir: str | Path,
    controllers: Sequence[str] | None = None,
    fps: float = 30.0,
    out: str | Path | None = None,
    jobs: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write the run's video (see the module docstring); returns its path."""
    from hmpc_cli import api
    from hmpc_cli.plots import controller_colors, pyplot
    from hmpc_cli.robots.robot import build_robot_setup
    from hmpc_cli.snapshots import open_scene, scene_extent

    run_dir = Path(run_dir)
    if not math.isfinite(fps) or not 1 <= fps <= 120:
        raise ConfigError(f"--fps {fps:g}: expected 1 to 120 frames per second")
    if jobs < 0:
        raise ConfigError(f"--jobs {jobs}: expected 0 (one per core) or more")
    if not (run_dir / "metrics.csv").is_file():
        what = "not a run directory (no metrics.csv)" if run_dir.is_dir() else "no such run directory"
        raise ConfigError(f"{run_dir}: {what}")
    path = output_path(run_dir, out)
    result = api.open_run(run_dir, controllers)
    if not result.rollouts:
        raise ConfigError(f"{run_dir}: no time series to animate")
    rollouts = list(result.rollouts.values())
    config = result.config
    setup = build_robot_setup(config)
    payload = config.payload
    dt = config.simulation.dt_s
    t_end = max(float(r.t[-1]) + r.dt for r in rollouts if r.steps)
    ticks = frame_ticks(t_end, dt, [r.steps for r in rollouts], fps)
    renderer, camera = open_scene(
        rollouts, setup, payload.size_m if payload else None, payload.com_offset_m if payload else None, size=PANEL
    )
    renderer.close()
    points = np.vstack([r.position[: r.steps] for r in rollouts] + [rollouts[0].position_desired])
    points = points[np.isfinite(points).all(axis=1)]
    floor = np.vstack([points.min(axis=0), points.max(axis=0), np.zeros(3)])
    from matplotlib.colors import to_rgb

    colours = [tuple(int(255 * c) for c in to_rgb(h)) for h in controller_colors(pyplot())]
    plan = Plan(
        str(run_dir),
        list(result.rollouts),
        ticks,
        np.arange(len(ticks)) / fps,
        camera,
        floor,
        [colours[i % len(colours)] for i in range(len(rollouts))],
        0.07 * scene_extent(rollouts),
    )
    chunks = [(a, min(a + CHUNK, len(ticks))) for a in range(0, len(ticks), CHUNK)]
    workers = max(1, min(jobs or (os.cpu_count() or 1), len(chunks)))
    tmp = path.with_name(f".partial-{os.getpid()}-{path.name}")
    try:
        with _Writer(tmp, fps) as write:
            done = 0
            for frames in _frames(plan, chunks, workers):
                for frame in frames:
                    write(frame)
                done += len(frames)
                if progress:
                    progress(done, len(ticks))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _frames(plan: Plan, chunks: list[tuple[int, int]], workers: int):
    """The frames in order, chunk by chunk: here (one worker) or from a pool of spawned processes."""
    if workers == 1:
        _init(plan)
        for chunk in chunks:
            yield _render(chunk)
        return
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(workers, initializer=_init, initargs=(plan,)) as pool:
        yield from pool.imap(_render, chunks)


class _Writer:
    """imageio's writer for ``path`` (MP4: H.264 through imageio-ffmpeg's binary; GIF: Pillow), as a
    context whose value appends one RGB frame."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.fps = path, fps

    def __enter__(self):
        import imageio.v2 as imageio

        try:
            if self.path.suffix.lower() == ".gif":
                self.writer = imageio.get_writer(self.path, format="GIF", mode="I", duration=1000 / self.fps, loop=0)
            else:
                self.writer = imageio.get_writer(
                    self.path,
                    format="FFMPEG",
                    mode="I",
                    fps=self.fps,
                    codec="libx264",
                    quality=7,
                    pixelformat="yuv420p",
                    macro_block_size=16,
                    ffmpeg_log_level="error",
                )
        except (OSError, RuntimeError) as exc:
            raise OutputError(f"{self.path}: the video writer could not start ({exc})") from None
        return self.writer.append_data

    def __exit__(self, exc_type, exc, tb) -> None:
        self.writer.close()


# one worker's state: the renderer, the rollouts and the paths' pixels (set by _init)
_STATE: dict = {}


def _init(plan: Plan) -> None:
    from hmpc_cli import api
    from hmpc_cli.robots.robot import build_robot_setup
    from hmpc_cli.snapshots import _Renderer, _to_pixels, render_urdf

    result = api.open_run(plan.run_dir, plan.names)
    config = result.config
    payload = config.payload
    setup = build_robot_setup(config)
    renderer = _Renderer(
        setup, render_urdf(setup, payload.size_m if payload else None, payload.com_offset_m if payload else None)
    )
    renderer.add_floor(plan.floor)
    rollouts = [result.rollouts[n] for n in plan.names]
    ref = rollouts[0]
    every = max(1, ref.steps // PATH_POINTS)
    desired_ticks = np.arange(0, ref.steps, every)
    desired = ref.position_desired[desired_ticks]
    _STATE.update(
        plan=plan,
        renderer=renderer,
        rollouts=rollouts,
        desired=desired,
        desired_px=_to_pixels(plan.camera.M, desired, plan.camera.size),
        # each path's every-th tick: the trail up to a frame is the prefix up to its tick
        trails=[r.position[: r.steps : max(1, r.steps // PATH_POINTS)] for r in rollouts],
        trail_every=[max(1, r.steps // PATH_POINTS) for r in rollouts],
    )


def _render(chunk: tuple[int, int]) -> list[np.ndarray]:
    return [_frame(k) for k in range(*chunk)]


def _frame(index: int) -> np.ndarray:
    """Frame ``index``: the header and one panel per controller, as an RGB array."""
    from PIL import Image, ImageDraw

    s = _STATE
    plan: Plan = s["plan"]
    w, h = PANEL
    canvas = Image.new("RGB", (w * len(plan.names), h + HEADER), "white")
    draw = ImageDraw.Draw(canvas)
    font = _font(15)
    for c, r in enumerate(s["rollouts"]):
        k = int(plan.ticks[index, c])
        s["renderer"].pose(r.q[k])
        rgb, depth = s["renderer"].image(plan.camera.view, plan.camera.projection, PANEL)
        panel = Image.fromarray(rgb)
        _overlay(ImageDraw.Draw(panel), c, r, k, depth)
        canvas.paste(panel, (c * w, HEADER))
        stopped = plan.times[index] > r.t[-1] + r.dt  # a rollout that ended early (diverged) stands still
        label = f"{r.controller}   t = {plan.times[index]:6.2f} s" + (
            f"  (stopped at {r.t[-1]:.2f} s)" if stopped else ""
        )
        draw.text((c * w + 8, 7), label, fill=plan.colours[c], font=font)
        if c:
            draw.line([(c * w, 0), (c * w, h + HEADER)], fill=(200, 200, 200), width=1)
    return np.asarray(canvas)


def _overlay(draw, c: int, r, k: int, depth: np.ndarray) -> None:
    from hmpc_cli.snapshots import _to_pixels, tool_axes, visible

    s = _STATE
    plan: Plan = s["plan"]
    camera = plan.camera
    colour = plan.colours[c]
    trail = s["trails"][c][: k // s["trail_every"][c] + 1]
    if len(trail) > 1:  # lighter than the controller's colour, so the reference's dashes show over it
        seen = visible(camera, trail, depth)
        light = tuple(int(0.55 * v + 0.45 * 255) for v in colour)
        _polyline(draw, _to_pixels(camera.M, trail, camera.size), seen, light, 4)
    seen = visible(camera, s["desired"], depth)
    _polyline(draw, s["desired_px"], seen, (20, 20, 20), 1, dash=3)
    here = r.position[k : k + 1]
    if np.isfinite(here).all():
        axis = tool_axes(r.quaternion[k : k + 1])
        (x0, y0), (x1, y1) = _to_pixels(camera.M, np.vstack([here, here + plan.arrow_m * axis]), camera.size)
        _arrow(draw, (x0, y0), (x1, y1), (228, 26, 28))
        draw.ellipse([x0 - 4, y0 - 4, x0 + 4, y0 + 4], fill=colour, outline=(0, 0, 0))


def _polyline(draw, pixels: np.ndarray, seen: np.ndarray, colour, width: int, dash: int = 0) -> None:
    """Segments between consecutive points both seen (``dash``: every other run of that many left out)."""
    ok = seen[:-1] & seen[1:] & np.isfinite(pixels[:-1]).all(axis=1) & np.isfinite(pixels[1:]).all(axis=1)
    for i in np.flatnonzero(ok):
        if dash and (i // dash) % 2:
            continue
        draw.line([tuple(pixels[i]), tuple(pixels[i + 1])], fill=colour, width=width)


def _arrow(draw, start, end, colour) -> None:
    draw.line([start, end], fill=colour, width=3)
    d = np.subtract(end, start)
    length = float(np.hypot(*d))
    if length < 1e-6:
        return
    u = d / length
    n = np.array([-u[1], u[0]])
    head = min(9.0, 0.4 * length)
    tip = np.asarray(end)
    draw.polygon(
        [tuple(tip), tuple(tip - head * u + 0.5 * head * n), tuple(tip - head * u - 0.5 * head * n)], fill=colour
    )


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # pragma: no cover - Pillow < 10.1: the fixed bitmap font
        return ImageFont.load_default()
