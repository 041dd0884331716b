"""Rendered ground-truth masks: where the ribbons land, and rescaling to another size."""

from __future__ import annotations

import numpy as np
import pytest

from ghost_tasks.config import MaskConfig
from ghost_tasks.evaluate import openlanev2
from ghost_tasks.evaluate.ground_truth import (
    GroundTruthConfig,
    render_camera,
    render_mask,
    segment_reachability,
)
from tests.evaluate.conftest import CAMERA_FORWARD, CAMERA_HEIGHT, K, SPLIT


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
