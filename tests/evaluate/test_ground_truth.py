"""Rendered ground-truth masks: where the ribbons land, and rescaling to another size."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ghost_tasks.config import MaskConfig
from ghost_tasks.evaluate import openlanev2
from ghost_tasks.evaluate.ground_truth import (
    FrameReachability,
    GroundTruthConfig,
    render_camera,
    render_mask,
    segment_reachability,
)
from ghost_tasks.evaluate.reachability import ReachedLane
from tests.evaluate.conftest import CAMERA_FORWARD, CAMERA_HEIGHT, SPLIT, K


def _pixel(x_ego: float, y_ego: float) -> tuple[int, int]:
    """Independent pinhole projection of an ego ground point: (row, column)."""
    depth, right, down = x_ego - CAMERA_FORWARD, -y_ego, CAMERA_HEIGHT
    return int(K[1][1] * down / depth + K[1][2]), int(K[0][0] * right / depth + K[0][2])


@pytest.fixture
def first_frame(openlane):
    frames = next(openlanev2.iter_segments(openlane.root, SPLIT))
    return segment_reachability(frames, GroundTruthConfig())[0]


def test_mask_covers_reachable_lanes_below_the_horizon(first_frame):
    mask = render_mask(first_frame, first_frame.frame.camera, MaskConfig())
    assert mask.shape == (900, 1600) and set(np.unique(mask)) == {0, 255}
    rows = np.nonzero(mask)[0]
    assert rows.min() > K[1][2]  # flat ground with a level camera: all below the horizon row
    assert np.count_nonzero(mask) > 0.02 * mask.size
    for x, y in ((10.0, 0.0), (30.0, 0.0), (45.0, 0.0), (40.0, -8.0 / 3.0), (40.0, 8.0 / 3.0)):
        assert mask[_pixel(x, y)] == 255, (x, y)  # ego lane, straight on, both forks
    for x, y in ((10.0, 3.5), (20.0, 3.5)):
        assert mask[_pixel(x, y)] == 0, (x, y)  # oncoming lane
    assert mask[_pixel(56.0, 0.0)] == 0  # past the 50 m budget on the straight


def test_ribbon_width_is_one_and_a_half_camera_heights(first_frame):
    mask = render_mask(first_frame, first_frame.frame.camera, MaskConfig())
    row, _ = _pixel(12.0, 0.0)
    columns = np.nonzero(mask[row])[0]
    depth = 12.0 - CAMERA_FORWARD
    width_m = (columns.max() - columns.min() + 1) * depth / K[0][0]
    assert width_m == pytest.approx(1.5 * CAMERA_HEIGHT, rel=0.03)


def test_rescaled_camera_matches_a_resized_mask(first_frame):
    full = render_mask(first_frame, first_frame.frame.camera, MaskConfig())
    half = render_mask(first_frame, render_camera(first_frame.frame, (800, 450)), MaskConfig())
    assert half.shape == (450, 800)
    downsized = full.reshape(450, 2, 800, 2).max(axis=(1, 3)) > 0
    agreement = np.logical_and(downsized, half > 0).sum() / np.logical_or(downsized, half > 0).sum()
    assert agreement > 0.95


def test_real_extrinsic_from_the_tutorial_frame(openlane, tmp_path):
    """A real-looking K and camera->ego extrinsic (the tutorial frame's, rounded) put the road
    ahead in the lower middle of its 1550x2048 image: the frame conventions hold."""
    data = json.loads(openlane.info_path(0).read_text())
    data["sensor"] = {
        "ring_front_center": {
            "image_path": "train/00492/image/ring_front_center/315970276749927222.jpg",
            "width": 1550,
            "height": 2048,
            "intrinsic": {"K": TUTORIAL_K, "distortion": [0.0, 0.0, 0.0]},
            "extrinsic": {"rotation": TUTORIAL_ROTATION, "translation": TUTORIAL_TRANSLATION},
        }
    }
    path = tmp_path / "315970276749927222.json"
    path.write_text(json.dumps(data))
    frame = openlanev2.read_frame(path, "train", "00492", camera_name="ring_front_center")
    assert (frame.camera.width, frame.camera.height) == (1550, 2048)
    assert frame.camera_height == pytest.approx(1.4)
    lane = frame.lanes[0].points  # lane A, straight ahead of the ego
    reachability = FrameReachability(frame, None, 10.0, 50.0, 0, (ReachedLane(0, 0.0, 10.0, 42.0, lane[1:]),))
    mask = render_mask(reachability, frame.camera, MaskConfig())
    rows, columns = np.nonzero(mask)
    assert rows.size > 0 and rows.min() > TUTORIAL_K[1][2] - 30  # below the (slightly pitched) horizon
    assert abs(np.median(columns) - TUTORIAL_K[0][2]) < 60  # centred on the principal point


# Rounded from what the devkit tutorial printed for its sample frame (ring_front_center): a
# camera->ego rotation with a ~0.6 degree pitch, 1.6 m ahead of and 1.4 m over the ego origin.
TUTORIAL_K = [[1780.0, 0.0, 778.0], [0.0, 1780.0, 1016.0], [0.0, 0.0, 1.0]]
TUTORIAL_ROTATION = [[-0.0008, 0.0100, 0.9999], [-1.0, -0.0012, -0.0008], [0.0011, -0.9999, 0.0100]]
TUTORIAL_TRANSLATION = [1.6, 0.0, 1.4]
