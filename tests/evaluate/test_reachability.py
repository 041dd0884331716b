"""Budget from poses, ego lane choice, budgeted traversal and clipping, against hand-computed answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ghost_tasks.evaluate import openlanev2
from ghost_tasks.evaluate.ground_truth import SKIP_NO_FUTURE, GroundTruthConfig, segment_reachability
from ghost_tasks.evaluate.reachability import (
    clip_polyline,
    ego_lane_index,
    future_travel,
    reachable_lanes,
)
from tests.evaluate.conftest import FRAME_COUNT, LANE_IDS, SEGMENT, SPLIT

FORK_LENGTH = math.hypot(30.0, 10.0)
# Frame index -> {lane: reachable length in metres}; budget 50 m, junction 32 m ahead of frame 0.
EXPECTED_REACHED = {
    0: {"A": 32.0, "B": 18.0, "C": 18.0, "F": 18.0},
    2: {"A": 22.0, "B": 28.0, "C": 28.0, "F": 28.0},
    4: {"A": 12.0, "B": 30.0, "C": FORK_LENGTH, "F": FORK_LENGTH, "D": 8.0},
    6: {"A": 2.0, "B": 30.0, "C": FORK_LENGTH, "F": FORK_LENGTH, "D": 18.0},
    7: {"B": 27.0, "D": 23.0},
    10: {"B": 12.0, "D": 38.0},
}
NAME_OF_ID = {str(lane_id): name for name, lane_id in LANE_IDS.items()}


def test_future_travel_interpolates_between_keyframes():
    times = np.arange(0.0, 6.01, 0.5)
    positions = np.stack([times**2, np.zeros_like(times), np.zeros_like(times)], axis=1)
    assert future_travel(times, positions, 0, 5.0) == pytest.approx(25.0)
    # 4.75 s lies between keyframes 4.5 (20.25 m) and 5.0 (25 m): linear in between.
    assert future_travel(times, positions, 0, 4.75) == pytest.approx((20.25 + 25.0) / 2)
    assert future_travel(times, positions, 2, 5.0) == pytest.approx(36.0 - 1.0)
    assert future_travel(times, positions, 3, 5.0) is None  # needs 6.5 s, the segment ends at 6


def test_future_travel_sums_the_path_not_the_displacement():
    times = np.array([0.0, 2.5, 5.0])
    positions = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [6.0, 0.0, 0.0]])
    assert future_travel(times, positions, 0, 5.0) == pytest.approx(10.0)


def test_clip_polyline_interpolates_cut_points():
    points = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 10.0, 0.0]])
    clipped = clip_polyline(points, 5.0, 15.0)
    np.testing.assert_allclose(clipped, [[5, 0, 0], [10, 0, 0], [10, 5, 0]])
    assert clip_polyline(points, 12.0, 12.0).shape == (0, 3)


def test_ego_lane_is_the_closest_unless_heading_is_checked():
    forward = np.array([[-10.0, -1.0, 0.0], [10.0, -1.0, 0.0]])
    oncoming = np.array([[10.0, 0.5, 0.0], [-10.0, 0.5, 0.0]])
    assert ego_lane_index([forward, oncoming]) == 1  # the paper's rule: closest, whatever its direction
    assert ego_lane_index([forward, oncoming], max_heading_deviation_deg=90.0) == 0
    assert ego_lane_index([oncoming], max_heading_deviation_deg=90.0) is None


def test_traversal_follows_row_to_column_only():
    first = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    second = np.array([[10.0, 0.0, 0.0], [20.0, 0.0, 0.0]])
    to_second = np.array([[False, True], [False, False]])
    assert [lane.index for lane in reachable_lanes([first, second], to_second, 0, 15.0)] == [0, 1]
    assert [lane.index for lane in reachable_lanes([first, second], to_second.T, 0, 15.0)] == [0]


def test_merge_keeps_the_shortest_route():
    short = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    detour = np.array([[0.0, 0.0, 0.0], [0.0, 20.0, 0.0]])
    merged = np.array([[5.0, 0.0, 0.0], [50.0, 0.0, 0.0]])
    successors = np.zeros((4, 4), bool)
    start = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    successors[3, [0, 1]] = True
    successors[0, 2] = successors[1, 2] = True
    reached = {
        lane.index: lane for lane in reachable_lanes([short, detour, merged, start], successors, 3, 30.0)
    }
    # The ego sits at the end of the start lane: 5 m via `short`, not 20 m via `detour`.
    assert reached[2].distance_to_start == pytest.approx(5.0)
    assert reached[2].length == pytest.approx(25.0)
    assert reached[1].length == pytest.approx(20.0)


@pytest.fixture
def reachability(openlane):
    frames = next(openlanev2.iter_segments(openlane.root, SPLIT))
    return segment_reachability(frames, GroundTruthConfig())


def test_frames_are_read_in_time_order(openlane):
    frames = next(openlanev2.iter_segments(openlane.root, SPLIT))
    stamps = [int(frame.timestamp) for frame in frames]
    assert len(frames) == FRAME_COUNT and stamps == sorted(stamps)
    assert frames[0].segment == SEGMENT and frames[0].camera_height == pytest.approx(1.5)
    assert (frames[0].camera.width, frames[0].camera.height) == openlanev2.DEFAULT_IMAGE_SIZE


def test_speed_budget_and_skipped_frames_from_poses(reachability):
    usable = [r for r in reachability if r.skip_reason is None]
    assert len(usable) == 11  # t = 0 .. 5 s
    assert [r.skip_reason for r in reachability[11:]] == [SKIP_NO_FUTURE] * 10
    for item in usable:
        assert item.speed == pytest.approx(10.0)
        assert item.budget == pytest.approx(50.0)


@pytest.mark.parametrize("index", sorted(EXPECTED_REACHED))
def test_reachable_sets_and_clipped_lengths(reachability, index):
    item = reachability[index]
    lengths = {NAME_OF_ID[item.frame.lanes[lane.index].lane_id]: lane.length for lane in item.reached}
    assert lengths == pytest.approx(EXPECTED_REACHED[index])
    assert "O" not in lengths  # oncoming: only O -> A exists, never A -> O
    for lane in item.reached:
        assert float(np.linalg.norm(np.diff(lane.points, axis=0), axis=1).sum()) == pytest.approx(lane.length)


def test_clipped_geometry_in_the_ego_frame(reachability):
    reached = {
        NAME_OF_ID[reachability[0].frame.lanes[lane.index].lane_id]: lane for lane in reachability[0].reached
    }
    np.testing.assert_allclose(reached["A"].points[0], [0.0, 0.0, 0.0], atol=1e-9)  # starts at the ego
    np.testing.assert_allclose(reached["A"].points[-1], [32.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(reached["B"].points[-1], [50.0, 0.0, 0.0], atol=1e-9)
    fork_end = np.array([32.0, 0.0, 0.0]) + 18.0 * np.array([30.0, -10.0, 0.0]) / FORK_LENGTH
    np.testing.assert_allclose(reached["C"].points[-1], fork_end, atol=1e-9)
