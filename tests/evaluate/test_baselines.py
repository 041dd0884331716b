"""The store's two priors: the mean ok mask, and a straight-ahead ribbon drawn through the store's camera."""

from __future__ import annotations

import numpy as np
import pytest

from ghost_tasks.config import LabelConfig
from ghost_tasks.evaluate.baselines import store_baselines
from ghost_tasks.evaluate.metrics import soft_iou
from ghost_tasks.synth import truth_masks
from tests.evaluate.conftest import (
    STRAIGHT_HEIGHT,
    STRAIGHT_STEP,
    TRUTH_SIZE,
    straight_camera,
    straight_poses,
    write_straight_store,
)

HALF_SIZE = (TRUTH_SIZE[0] // 2, TRUTH_SIZE[1] // 2)


def test_mean_mask_is_the_mean_of_ok_masks_at_each_truth_size(straight_store):
    baselines = store_baselines(straight_store, None, [TRUTH_SIZE, HALF_SIZE])
    assert baselines.masks_averaged == 10  # ok frames only: the null and no-future frames have no mask
    for width, height in (TRUTH_SIZE, HALF_SIZE):
        mean = baselines.mean_masks[(width, height)]
        assert mean.shape == (height, width)
        assert np.allclose(mean[:, : width // 2], 1.0) and np.allclose(mean[:, width // 2 :], 0.5)


def test_straight_ribbon_matches_the_labels_of_a_straight_drive(straight_store):
    """The store drove straight: its prior is the drive's own ribbon (truth drawn from the true poses)."""
    horizon = LabelConfig().horizon_frames
    baselines = store_baselines(straight_store, None, [TRUTH_SIZE, HALF_SIZE])
    ribbon = baselines.ribbon
    assert ribbon.length_heights == pytest.approx(horizon * STRAIGHT_STEP / STRAIGHT_HEIGHT)
    assert (
        ribbon.camera == straight_camera()
        and ribbon.frames_measured == 10
        and ribbon.horizon_frames == horizon
    )
    assert ribbon.camera_from == "straight/0-0"
    truth = dict(truth_masks(*straight_poses(), straight_camera(), STRAIGHT_HEIGHT, horizon))[0] > 0
    drawn = baselines.ribbon_masks[TRUTH_SIZE]
    assert 0.05 < truth.mean() < 0.5  # a ribbon, not an empty or full frame
    assert soft_iou(truth.astype(np.float32), drawn) > 0.999  # measured: 1.0 (the same rasteriser)
    # At half size the camera is scaled with the image: the same ribbon, resized.
    small = (
        dict(truth_masks(*straight_poses(), straight_camera().scaled(*HALF_SIZE), STRAIGHT_HEIGHT, horizon))[
            0
        ]
        > 0
    )
    assert soft_iou(small.astype(np.float32), baselines.ribbon_masks[HALF_SIZE]) > 0.999


def test_no_readable_model_means_no_ribbon_with_the_reason(tmp_path):
    uri = write_straight_store(str(tmp_path / "store"), tmp_path / "colmap", with_model=False)
    baselines = store_baselines(uri, None, [TRUTH_SIZE])
    assert baselines.ribbon is None and baselines.ribbon_masks == {}
    assert "no readable SfM model" in baselines.ribbon_missing_reason
    assert baselines.describe()["straight_ribbon"]["reason"] == baselines.ribbon_missing_reason
