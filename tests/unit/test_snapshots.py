"""snapshots.png: which instants it shows, the stick visuals it adds, and that the robot is drawn."""

import xml.etree.ElementTree as ET
from types import SimpleNamespace

import numpy as np
import pytest

from hmpc_cli.robots.robot import build_robot_setup
from hmpc_cli.scenario import load_scenario
from hmpc_cli.snapshots import (
    IMAGE_SIZE,
    _camera,
    _Renderer,
    _to_pixels,
    pick_instants,
    render_urdf,
    tool_axes,
    visible,
)
from tests.conftest import CONFIGS


def _rollout(position_error, orientation_error=None):
    K = len(position_error)
    e = np.zeros((K, 3))
    e[:, 0] = position_error
    o = np.zeros((K, 3))
    if orientation_error is not None:
        o[:, 0] = orientation_error
    return SimpleNamespace(steps=K, position_error=e, orientation_error=o)


def test_the_instants_are_the_ends_and_where_the_controllers_differ_most():
    K = 1000
    a = _rollout(np.zeros(K))
    bump = np.zeros(K)
    bump[700] = 1.0  # the controllers differ most here
    bump[300] = 0.5  # and second most here
    bump[302] = 0.49  # too close to 300 to be a separate instant
    b = _rollout(bump)
    instants = pick_instants([a, b], count=5)
    assert instants[0] == 0 and instants[-1] == K - 1 and len(instants) == 5
    assert 700 in instants and 300 in instants and 302 not in instants
    # nothing differs: spread over the run, still the ends
    flat = pick_instants([a, a], count=6)
    assert flat[0] == 0 and flat[-1] == K - 1 and len(flat) == 6
    assert pick_instants([_rollout(np.zeros(1))]) == [0]


@pytest.fixture(scope="module")
def payload_setup():
    config = load_scenario(CONFIGS / "ci" / "payload_short.yaml", [])
    return config, build_robot_setup(config)


def test_links_without_geometry_get_sticks_and_the_payload_its_box(payload_setup):
    config, setup = payload_setup
    root = ET.fromstring(render_urdf(setup, config.payload.size_m, config.payload.com_offset_m))
    plant = ET.fromstring(setup.plant_urdf)
    assert not any(link.find("visual") is not None for link in plant.iter("link"))  # the built-in model has none
    visuals = {link.get("name"): link.findall("visual") for link in root.iter("link")}
    assert sum(len(v) for v in visuals.values()) > 2 * setup.n  # a stick and a joint sphere per moving link
    boxes = [v for link in visuals.values() for v in link if v.find("geometry/box") is not None]
    assert len(boxes) == 1 and boxes[0].find("geometry/box").get("size") == "0.3 0.3 0.2"
    # the inertial data are untouched (pictures only)
    assert [ET.tostring(i) for i in plant.iter("inertial")] == [ET.tostring(i) for i in root.iter("inertial")]


def test_the_robot_is_drawn_where_the_camera_looks(payload_setup):
    config, setup = payload_setup
    renderer = _Renderer(setup, render_urdf(setup))
    try:
        points = renderer.pose(setup.initial_q)
        camera = _camera(points)
        image, depth = renderer.image(camera.view, camera.projection)
    finally:
        renderer.close()
    w, h = IMAGE_SIZE
    assert image.shape == (h, w, 3)
    background = np.all(image == image[0, 0], axis=2)
    assert 0.02 < 1 - background.mean() < 0.8  # the arm covers some of the picture, not all of it


def test_the_floor_is_under_the_base_and_the_arm_hides_what_is_behind_it(payload_setup):
    """issue 31: a path drawn over the arm where it passes behind, no floor, no base."""
    config, setup = payload_setup
    renderer = _Renderer(setup, render_urdf(setup))
    try:
        points = renderer.pose(setup.initial_q)
        ring = 0.5 * np.c_[np.cos(np.arange(8)), np.sin(np.arange(8)), np.zeros(8)]  # some floor in the picture
        camera = _camera(np.vstack([points, ring]))
        renderer.add_floor(np.vstack([points, ring]))
        image, depth = renderer.image(camera.view, camera.projection)
    finally:
        renderer.close()
    # the floor, at the base's height: a point on it in front of the base is seen, one 3 cm under it not
    eye = np.linalg.inv(np.array(camera.view).reshape(4, 4).T)[:3, 3]
    toward = np.r_[eye[:2], 0.0] / np.linalg.norm(eye[:2])
    on, under = 0.3 * toward, 0.3 * toward - [0, 0, 0.03]  # the built-in RS007N's base frame is the origin
    assert visible(camera, np.array([on]), depth)[0] and not visible(camera, np.array([under]), depth)[0]
    # a point on the arm's far side, behind the elbow along the view, is hidden; one in front is seen
    elbow = points[3]
    away = (elbow - eye) / np.linalg.norm(elbow - eye)
    behind, front = elbow + 0.5 * away, elbow - 0.5 * away
    seen = visible(camera, np.array([behind, front]), depth)
    assert not seen[0] and seen[1]
    px = _to_pixels(camera.M, np.array([behind, front]))
    assert np.allclose(px[0], px[1], atol=1.0)  # the same pixel: only the depth tells them apart


def test_the_camera_looks_at_a_straight_path_from_its_side():
    """The singularity path seen end-on was a short line (issue 31): the view shows it widest."""
    path = np.c_[np.linspace(0, 1, 50), np.linspace(0.95, 0, 50), np.linspace(1.1, 1.3, 50)]
    scene = np.vstack([path, [[0, 0, 0], [0, 0, 1.2]]])
    camera = _camera(scene, path)
    pixels = _to_pixels(camera.M, path[[0, -1]])
    end_on = _camera(scene, None)  # the fixed front-right view
    pixels_fixed = _to_pixels(end_on.M, path[[0, -1]])
    assert np.linalg.norm(pixels[1] - pixels[0]) > 1.5 * np.linalg.norm(pixels_fixed[1] - pixels_fixed[0])
    assert np.linalg.norm(pixels[1] - pixels[0]) > 0.4 * IMAGE_SIZE[0]


def test_the_orientation_arrows_follow_the_tool_axis():
    quaternions = np.array([[0, 0, 0, 1.0], [1.0, 0, 0, 0], [0, np.sin(np.pi / 4), 0, np.cos(np.pi / 4)]])
    assert np.allclose(tool_axes(quaternions), [[0, 0, 1], [0, 0, -1], [1, 0, 0]], atol=1e-12)
