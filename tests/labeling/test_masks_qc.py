import numpy as np
import pytest

from ghost_tasks.camera_height import HeightEstimate
from ghost_tasks.config import LabelConfig, MaskConfig, QcConfig
from ghost_tasks.labeling import label_frames
from ghost_tasks.masks import future_track, render_trajectory_mask
from ghost_tasks.motion import FrameMotion
from ghost_tasks.qc import FrameEvidence, classify_before_mask, classify_mask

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
    label = label_frames(range(1), 100, np.arange(60), (slow,), heights, LabelConfig())[0]
    assert label.status == "stationary" and label.reason == "path ends before the visible road"


def test_a_track_that_leaves_the_view_is_null(straight_drive):
    """A trajectory going straight up (a broken pose) never reaches the road in the image."""
    model = straight_drive(frames=60)
    keyframe_of = np.arange(60)
    heights = {0: HeightEstimate(1.5, {}, 0, 0.0, 1.0)}
    upward = model.__class__(
        **{**model.__dict__, "translations": model.translations[:, [0, 2, 1]] * np.array([1, -1, 1])}
    )
    label = label_frames(range(1), 100, keyframe_of, (upward,), heights, LabelConfig())[0]
    assert label.status == "null"
    assert label.mask is None
    ok = label_frames(range(1), 100, keyframe_of, (model,), heights, LabelConfig())[0]
    assert ok.status == "ok" and ok.mask is not None and ok.model_id == 0


def window(off_axis=0.0, heading=-1.0, near=0.0, heights=None, radius=float("inf")) -> FrameEvidence:
    return FrameEvidence(FrameMotion(off_axis, heading, 7, near, radius, 9), heights)


@pytest.mark.parametrize(
    ("evidence", "rule", "reason"),
    [
        (
            window(off_axis=40.0),
            "off_axis",
            "implausible path: it leaves 40 deg off the camera's axis (a forward dashcam: at most 25)",
        ),
        (
            window(near=1.6),
            "near_end",
            "implausible path: it starts 1.6 ribbon widths beside the camera (at most 1)",
        ),
        (
            window(radius=1.5 * 1.5),
            "turn_radius",
            "implausible path: it turns tighter than a car can, a radius of 1.5 camera heights at frame 9 "
            "(at least 2)",
        ),
        (
            window(heading=12.0),
            "heading",
            "inconsistent window: the camera does not turn with its path "
            "(12 deg beyond the sideslip at frame 7)",
        ),
        (
            window(heights=0.6),
            "window_heights",
            "inconsistent window: its frames' camera heights spread 60% (limit 35%)",
        ),
    ],
    ids=["off-axis", "near-end", "turn-radius", "heading", "heights"],
)
def test_a_window_no_forward_dashcam_drives_is_null_with_its_cause(straight_drive, evidence, rule, reason):
    track = future_track(straight_drive(frames=60), np.arange(120), 0, HORIZON)
    status = classify_before_mask(0, 100, HORIZON, track, 1.5, QcConfig(), evidence)
    assert (status.status, status.rule, status.reason) == ("null", rule, reason)


def test_a_plausible_window_or_an_unknown_one_is_drawn(straight_drive):
    track = future_track(straight_drive(frames=60), np.arange(120), 0, HORIZON)
    config = QcConfig()
    edge = window(
        config.max_off_axis_deg,
        -0.01,
        config.max_near_end_widths,
        config.max_window_height_spread,
        config.min_turn_radius * 1.5,
    )
    assert classify_before_mask(0, 100, HORIZON, track, 1.5, config, edge) is None
    unknown = FrameEvidence(FrameMotion(float("nan"), float("nan"), None, None), None)
    assert classify_before_mask(0, 100, HORIZON, track, 1.5, config, unknown) is None


def test_labels_judge_the_heights_of_their_own_window(straight_drive):
    """Frames 0-50 are the window of frame 0; scattered heights elsewhere do not null it."""
    model = straight_drive(frames=120)
    keyframe_of = np.arange(120)
    steady = {frame: 1.5 for frame in range(51)}
    scattered_later = {0: HeightEstimate(1.5, steady | {60: 0.5, 61: 3.0, 62: 0.4, 63: 2.9}, 0, 0.0, 1.0)}
    assert _label_frame_(0, keyframe_of, model, scattered_later).status == "ok"
    scattered_here = {0: HeightEstimate(1.5, {0: 1.5, 10: 0.5, 20: 3.0, 30: 0.6, 40: 2.8}, 0, 0.0, 1.0)}
    label = _label_frame_(0, keyframe_of, model, scattered_here)
    assert label.status == "null" and label.window_rule == "window_heights" and label.mask is None


def _label_frame_(frame_index, keyframe_of, model, heights):
    return label_frames(
        range(frame_index, frame_index + 1), 200, keyframe_of, (model,), heights, LabelConfig()
    )[0]
