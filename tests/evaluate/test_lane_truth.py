"""The ego-lane truth of real dashcam clips: the scorer on drawn cases, and the fixtures themselves."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from benchmarks.common import SHARED  # the shared data folder ($GHOST_SHARED_DATA)
from ghost_tasks.config import FramesConfig
from ghost_tasks.errors import InputError
from ghost_tasks.evaluate.lane_truth import LaneFrame, LaneScoreConfig, load_lane_truth, score_in_lane
from ghost_tasks.frames import read_frames

LANES = Path(__file__).resolve().parents[1] / "data" / "lanes"
CONFIG = LaneScoreConfig()
SIZE = (640, 360)
# A lane from (160, 359)-(480, 359) at the bottom to (300, 200)-(340, 200): centre column 320.
LANE = LaneFrame(0.0, np.array([[160.0, 359.0], [300.0, 200.0]]), np.array([[480.0, 359.0], [340.0, 200.0]]))


def ribbon(shift: float = 0.0, share: float = 1 / 3, size=SIZE) -> np.ndarray:
    """A mask filling the middle `share` of the lane, moved by `shift` lane widths, at `size`."""
    width, height = size
    mask = np.zeros((height, width), np.uint8)
    for row in range(200, 360):
        t = (359.0 - row) / 159.0
        left, right = 160 + 140 * t, 480 - 140 * t
        centre, half = 0.5 * (left + right) + shift * (right - left), 0.5 * share * (right - left)
        scale = width / SIZE[0]
        cv2.line(
            mask,
            (round((centre - half) * scale), round(row * scale)),
            (round((centre + half) * scale), round(row * scale)),
            255,
        )
    return mask


def test_a_centred_ribbon_is_in_the_lane():
    score = score_in_lane(ribbon(), LANE, SIZE, CONFIG)
    assert score.inside_share == 1.0
    assert score.max_centre_offset < 0.02
    assert score.rows > 100 and score.in_lane(CONFIG)


def test_a_ribbon_on_the_shoulder_is_not():
    score = score_in_lane(ribbon(shift=0.45), LANE, SIZE, CONFIG)
    assert score.max_centre_offset == pytest.approx(0.45, abs=0.03)
    assert score.inside_share < 0.9
    assert not score.in_lane(CONFIG)
    slightly = score_in_lane(ribbon(shift=0.15), LANE, SIZE, CONFIG)
    assert slightly.in_lane(CONFIG) and slightly.max_centre_offset == pytest.approx(0.15, abs=0.03)


def test_masks_are_scored_at_their_own_size():
    small = score_in_lane(ribbon(size=(320, 180)), LANE, SIZE, CONFIG)
    assert small.in_lane(CONFIG) and small.inside_share > 0.95


def test_an_empty_mask_or_one_above_the_drawn_lines_fails():
    assert not score_in_lane(np.zeros((360, 640), np.uint8), LANE, SIZE, CONFIG).in_lane(CONFIG)
    sky = np.zeros((360, 640), np.uint8)
    sky[100:150, 300:340] = 255  # above the drawn lines: no row to score, nothing inside
    score = score_in_lane(sky, LANE, SIZE, CONFIG)
    assert score.inside_share == 0.0 and not score.in_lane(CONFIG)


@pytest.mark.parametrize(
    ("fixture", "frames"),
    [("udacity_solidWhiteRight.json", 18), ("dashcam_interstate_driving.json", 25)],
)
def test_the_fixtures_are_drawn_on_their_clips_frames(fixture, frames):
    truth = load_lane_truth(LANES / fixture)
    assert len(truth.frames) == frames
    video = SHARED / truth.source
    assert video.is_file(), f"shared clip missing: {video}"
    sampled = list(read_frames(video, FramesConfig(size=None)))
    # Every 5th frame sampled at 10 fps is drawn, at the source's size.
    drawn = [truth.at(frame.timestamp_s) for frame in sampled[::5]]
    assert drawn == list(truth.frames)
    assert {frame.image.shape for frame in sampled} == {(truth.height, truth.width, 3)}
    for lane in truth.frames:
        assert lane.left[0, 1] == lane.right[0, 1] == truth.height - 1  # drawn from the bottom row
        assert lane.left[0, 0] < truth.width / 2 < lane.right[0, 0]  # the camera sits in its lane
        assert lane.top > 0.5 * truth.height
    assert truth.at(sampled[1].timestamp_s) is None


def test_a_broken_fixture_is_one_line(tmp_path):
    path = tmp_path / "lanes.json"
    path.write_text(
        json.dumps({"source": "x.mp4", "width": 10, "height": 10, "frames": [{"timestamp_s": 0}]})
    )
    with pytest.raises(InputError, match="not a lane truth file"):
        load_lane_truth(path)
