"""snapshots.png: which instants it shows, the stick visuals it adds, and that the robot is drawn."""

import xml.etree.ElementTree as ET
from types import SimpleNamespace

import numpy as np
import pytest

from hmpc_cli.robots.robot import build_robot_setup
from hmpc_cli.scenario import load_scenario
from hmpc_cli.snapshots import IMAGE_SIZE, _camera, _Renderer, pick_instants, render_urdf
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
        view, projection, _ = _camera(points)
        image = renderer.image(view, projection)
    finally:
        renderer.close()
    w, h = IMAGE_SIZE
    assert image.shape == (h, w, 3)
    background = np.all(image == image[0, 0], axis=2)
    assert 0.02 < 1 - background.mean() < 0.8  # the arm covers some of the picture, not all of it
