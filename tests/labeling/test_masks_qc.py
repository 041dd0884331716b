import numpy as np
import pytest

from ghost_tasks.camera_height import HeightEstimate
from ghost_tasks.config import LabelConfig, MaskConfig, QcConfig
from ghost_tasks.labeling import _label_frame
from ghost_tasks.masks import future_track, render_trajectory_mask
from ghost_tasks.qc import classify_before_mask, classify_mask

from .test_geometry import analytic_ribbon

HORIZON = 50


def test_future_track_follows_keyframes(straight_drive):
    model = straight_drive(frames=60)
    keyframe_of = np.arange(60)
    keyframe_of[10:20] = 9  # a stop: frames 10..19 share frame 9's pose
    track = future_track(model, keyframe_of, 5, HORIZON)
    assert track.registered_fraction == 1.0
    # Frames 10..19 reuse frame 9's centre, so the track repeats it, and ends at frame 55's own.
    np.testing.assert_allclose(track.centers[5:15, 2], 9.0)
    assert track.travel == pytest.approx(55 - 5)


def test_unregistered_keyframe_has_no_track(straight_drive):
    model = straight_drive(frames=30)
    keyframe_of = np.arange(200)
    assert future_track(model, keyframe_of, 150, HORIZON) is None


def test_straight_drive_mask_matches_the_analytic_ribbon(straight_drive, pinhole):
    model = straight_drive(camera_height=1.5, frames=60)
    track = future_track(model, np.arange(60), 0, HORIZON)
    mask = render_trajectory_mask(track, 1.5, model, MaskConfig())
    expected = analytic_ribbon(pinhole, 1.5, 0.75 * 1.5, 0.0, 50.0)
    from ghost_tasks.geometry import mask_iou

    assert mask_iou(mask, expected) > 0.97


def _status(frame_index, num_frames, track, height):
    return classify_before_mask(frame_index, num_frames, HORIZON, track, height, QcConfig())


def test_qc_statuses(straight_drive):
    model = straight_drive(frames=60)
    keyframe_of = np.arange(120)
    moving = future_track(model, keyframe_of, 0, HORIZON)
    assert _status(70, 100, moving, 1.5).status == "no_future"
    assert _status(0, 100, None, 1.5).status == "unregistered"
    assert _status(0, 100, moving, None).status == "null"
    assert _status(0, 100, moving, 1.5) is None  # draw the mask

    stopped = np.full(120, 0)
    standing = future_track(model, stopped, 0, HORIZON)
    assert _status(0, 100, standing, 1.5).status == "stationary"

    sparse = future_track(model, keyframe_of, 30, HORIZON)  # model ends at 59: 30/51 registered
    assert sparse.registered_fraction == pytest.approx(30 / 51)
    sparser = future_track(model, keyframe_of, 45, HORIZON)
    assert _status(45, 200, sparser, 1.5).status == "null"

    empty = np.zeros((360, 640), dtype=np.uint8)
    assert classify_mask(0, empty, False, QcConfig()).status == "null"
    assert classify_mask(0, empty, True, QcConfig()).status == "stationary"
    full = np.full((360, 640), 255, dtype=np.uint8)
    assert classify_mask(0, full, False, QcConfig()).status == "ok"


def test_creeping_to_a_stop_is_stationary_not_null(straight_drive, pinhole):
    """1 unit in 50 frames (> 0.5 x height) ends under the image: nothing visible to label."""
    model = straight_drive(frames=60)
    slow = model.__class__(**{**model.__dict__, "translations": model.translations * 0.02})
    heights = {0: HeightEstimate(1.5, {}, 0, 0.0, 1.0)}
    label = _label_frame(0, 100, np.arange(60), (slow,), heights, LabelConfig())
    assert label.status == "stationary" and label.reason == "path ends before the visible road"


def test_a_track_that_leaves_the_view_is_null(straight_drive):
    """A trajectory going straight up (a broken pose) never reaches the road in the image."""
    model = straight_drive(frames=60)
    keyframe_of = np.arange(60)
    heights = {0: HeightEstimate(1.5, {}, 0, 0.0, 1.0)}
    upward = model.__class__(
        **{**model.__dict__, "translations": model.translations[:, [0, 2, 1]] * np.array([1, -1, 1])}
    )
    label = _label_frame(0, 100, keyframe_of, (upward,), heights, LabelConfig())
    assert label.status == "null"
    assert label.mask is None
    ok = _label_frame(0, 100, keyframe_of, (model,), heights, LabelConfig())
    assert ok.status == "ok" and ok.mask is not None and ok.model_id == 0


def test_a_model_whose_frames_disagree_on_the_height_labels_nothing(straight_drive):
    """Fewer but right labels (issue 14): above the spread limit every frame is null, and says why."""
    model = straight_drive(frames=60)
    track = future_track(model, np.arange(120), 0, HORIZON)
    limit = QcConfig().max_height_spread
    inconsistent = classify_before_mask(0, 100, HORIZON, track, 1.5, QcConfig(), height_spread=limit * 1.5)
    assert inconsistent.status == "null"
    assert "heights spread 22%" in inconsistent.reason and "limit 15%" in inconsistent.reason
    assert classify_before_mask(0, 100, HORIZON, track, 1.5, QcConfig(), height_spread=limit * 0.9) is None


def test_labels_use_the_spread_of_the_frames_own_model(straight_drive):
    model = straight_drive(frames=60)
    keyframe_of = np.arange(60)
    consistent = {0: HeightEstimate(1.5, {0: 1.5, 1: 1.52, 2: 1.49, 3: 1.5}, 0, 0.0, 1.0)}
    scattered = {0: HeightEstimate(1.5, {0: 1.5, 1: 0.8, 2: 2.6, 3: 1.1}, 0, 0.0, 1.0)}
    assert _label_frame(0, 100, keyframe_of, (model,), consistent, LabelConfig()).status == "ok"
    label = _label_frame(0, 100, keyframe_of, (model,), scattered, LabelConfig())
    assert label.status == "null" and label.reason.startswith("model inconsistent") and label.mask is None
