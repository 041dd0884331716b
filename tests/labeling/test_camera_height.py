import numpy as np
import pytest

from ghost_tasks import geometry
from ghost_tasks.camera_height import (
    estimate_camera_height,
    ground_line_intercept,
    ground_point_rows,
    height_spread,
)
from ghost_tasks.config import HeightConfig
from ghost_tasks.sfm.types import SparseModel


def test_theil_sen_intercept_ignores_30_percent_outliers():
    rng = np.random.default_rng(0)
    depth = rng.uniform(2, 15, 200)
    down = 1.6 + 0.02 * depth + rng.normal(0, 0.01, 200)
    outliers = rng.random(200) < 0.3
    down[outliers] -= rng.uniform(0.5, 3.0, outliers.sum())
    assert ground_line_intercept(depth, down) == pytest.approx(1.6, abs=0.03)


@pytest.mark.parametrize("camera_height", [1.0, 1.5, 2.2])
def test_height_on_a_plane_with_30_percent_outliers(straight_drive, camera_height):
    model = straight_drive(camera_height=camera_height, outlier_fraction=0.3)
    estimate = estimate_camera_height(model, HeightConfig())
    assert estimate.camera_height == pytest.approx(camera_height, rel=0.03)
    assert len(estimate.per_frame) > 40


def test_height_is_scale_free(straight_drive):
    """Shrinking the whole reconstruction by 100x (COLMAP's arbitrary scale) shrinks the height alike."""
    model = straight_drive(camera_height=1.5, outlier_fraction=0.3)
    scale = 0.01
    tiny = SparseModel(
        **{
            **model.__dict__,
            "translations": model.translations * scale,
            "points_xyz": model.points_xyz * scale,
        }
    )
    estimate = estimate_camera_height(tiny, HeightConfig())
    assert estimate.camera_height == pytest.approx(1.5 * scale, rel=0.03)


def test_ground_set_is_the_lower_central_region(straight_drive):
    model = straight_drive()
    rows = ground_point_rows(model, HeightConfig())
    in_roi = np.isin(model.observation_point, rows)
    u, v = model.observation_xy[:, 0], model.observation_xy[:, 1]
    roi = (u > 0.2 * 640) & (u < 0.8 * 640) & (v > 0.75 * 360)
    assert roi.any()
    assert np.all(in_roi[roi])


def test_no_ground_points_gives_no_height(straight_drive):
    model = straight_drive()
    empty = SparseModel(**{**model.__dict__, "observation_xy": np.zeros_like(model.observation_xy)})
    assert estimate_camera_height(empty, HeightConfig()).camera_height is None


def test_height_spread_is_the_median_absolute_deviation_over_the_median():
    assert height_spread(np.array([1.0, 1.0, 1.0])) == 0.0
    assert height_spread(np.array([0.9, 1.0, 1.1, 1.0, 1.3])) == pytest.approx(0.1)
    assert height_spread(np.array([1.0, 2.0])) is None  # too few frames to disagree


def test_a_flat_road_gives_every_frame_the_same_height(straight_drive):
    estimate = estimate_camera_height(straight_drive(camera_height=1.5), HeightConfig())
    assert estimate.spread == pytest.approx(0.0, abs=0.01)


def test_a_bent_scene_spreads_the_frames_heights(straight_drive):
    """Each frame's ground line meets its own camera at 1.5 + 0.05 z, so the heights disagree."""
    bent = straight_drive(camera_height=1.5, ground_slope=0.05)
    estimate = estimate_camera_height(bent, HeightConfig())
    frames = np.array(sorted(estimate.per_frame))
    centers = geometry.camera_centers(bent.rotations, bent.translations)
    expected = height_spread(1.5 + 0.05 * centers[frames, 2])
    assert expected > 0.2
    assert estimate.spread == pytest.approx(expected, rel=0.05)
