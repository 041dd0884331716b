"""What a forward dashcam can drive: travel directions, sideslip, near ends, on analytic paths."""

import numpy as np
import pytest

from ghost_tasks import geometry
from ghost_tasks.camera import Camera, distort_normalized
from ghost_tasks.motion import bottom_ray_slope, frame_motion, model_motion, near_end_offset, turn_offset

from .conftest import yaw_rotation

HEIGHT = 1.5
CHORD, LEVER, NOISE = 2.0 * HEIGHT, 3.0 * HEIGHT, 3.0


def poses(centers: np.ndarray, yaws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rotations = np.stack([yaw_rotation(yaw) for yaw in yaws])
    return rotations, -np.einsum("nij,nj->ni", rotations, centers)


def straight(frames: int = 80, yaw: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    centers = np.stack([np.zeros(frames), np.zeros(frames), np.arange(frames, dtype=float)], axis=1)
    return poses(centers, np.full(frames, yaw))


def bicycle_turn(radius: float, lever: float, frames: int = 80, step: float = 1.0):
    """A car whose rear axle drives a circle (right turn); the camera sits `lever` ahead of it,
    facing the car's heading: its own direction of travel leaves its axis by atan(lever / radius)."""
    headings = np.arange(frames) * step / radius
    rear = np.stack([radius * (1 - np.cos(headings)), np.zeros(frames), radius * np.sin(headings)], axis=1)
    forward = np.stack([np.sin(headings), np.zeros(frames), np.cos(headings)], axis=1)
    return poses(rear + lever * forward, headings)


def test_a_straight_drive_travels_along_the_optical_axis():
    motion = model_motion(*straight(), CHORD, LEVER, NOISE)
    known = np.all(np.isfinite(motion.travel), axis=1)
    assert known[1:-1].all() and not known[0] and not known[-1]  # the ends have no chord through them
    np.testing.assert_allclose(motion.travel[known], [[0.0, 0.0, 1.0]] * known.sum(), atol=1e-9)
    np.testing.assert_allclose(motion.curvature, 0.0, atol=1e-9)
    np.testing.assert_allclose(motion.sideslip_deg, 0.0, atol=1e-9)
    np.testing.assert_allclose(motion.departure(np.arange(0, 51)), [0.0, 0.0, 1.0], atol=1e-9)  # from frame 1


def test_a_camera_yawed_off_its_path_travels_off_axis():
    rotations, translations = straight(yaw=np.radians(40.0))
    motion = model_motion(rotations, translations, CHORD, LEVER, NOISE)
    ground = np.zeros((51, 3))
    for first in (0, 10):  # frame 0 has no chord through it: its window's first moving frame speaks
        yawed = frame_motion(motion, np.arange(first, first + 51), np.arange(80), ground, HEIGHT, 0.5, 1.5)
        assert yawed.off_axis_deg == pytest.approx(40.0, abs=1e-6)
        assert yawed.heading_excess_deg == pytest.approx(-NOISE, abs=1e-6)  # yawed, but rigidly


def test_sideslip_ahead_of_the_rear_axle_is_within_the_lever_slack():
    radius, lever = 12.0, 2.0
    motion = model_motion(*bicycle_turn(radius, lever), CHORD, LEVER, NOISE)
    rows = slice(5, -5)
    np.testing.assert_allclose(motion.curvature[rows], 1.0 / np.hypot(radius, lever), rtol=0.02)
    sideslip = np.degrees(np.arctan(lever / radius))
    yaw_of_travel = np.degrees(np.arctan2(motion.travel[rows, 0], motion.travel[rows, 2]))
    np.testing.assert_allclose(yaw_of_travel, sideslip, atol=0.2)
    np.testing.assert_allclose(
        motion.sideslip_deg[rows], np.degrees(np.arctan(LEVER * motion.curvature[rows]))
    )
    # Entering the turn from a straight road: the travel direction turns by the sideslip, no more.
    entry = model_motion(*poses(*_straight_then_turn(radius, lever)), CHORD, LEVER, NOISE)
    result = frame_motion(
        entry, np.arange(2, 53), np.arange(80), np.zeros((51, 3)), HEIGHT, 0.5, 1.5 * HEIGHT
    )
    assert result.heading_excess_deg < 0
    stiff = model_motion(*poses(*_straight_then_turn(radius, lever)), CHORD, 0.0, 0.0)  # no lever allowed
    assert (
        frame_motion(
            stiff, np.arange(2, 53), np.arange(80), np.zeros((51, 3)), HEIGHT, 0.5, 1.5
        ).heading_excess_deg
        > 0
    )


def _straight_then_turn(radius: float, lever: float, frames: int = 80):
    """Centres and headings of a camera `lever` ahead of a rear axle: 30 m straight, then a circle."""
    arclength = np.arange(frames, dtype=float)
    headings = np.maximum(arclength - 30.0, 0.0) / radius
    rear = np.zeros((frames, 3))
    for index in range(1, frames):
        heading = 0.5 * (headings[index] + headings[index - 1])
        rear[index] = rear[index - 1] + [np.sin(heading), 0.0, np.cos(heading)]
    forward = np.stack([np.sin(headings), np.zeros(frames), np.cos(headings)], axis=1)
    return rear + lever * forward, headings


def test_a_path_that_bends_while_its_cameras_do_not_turn_is_flagged():
    """A bent mapping: the path curves through 40 deg, every camera keeps facing +z."""
    frames = 80
    headings = np.concatenate(
        [np.zeros(30), np.linspace(0.0, np.radians(40.0), 30), np.full(20, np.radians(40.0))]
    )
    centers = np.cumsum(np.stack([np.sin(headings), np.zeros(frames), np.cos(headings)], axis=1), axis=0)
    bent = model_motion(*poses(centers, np.zeros(frames)), CHORD, LEVER, NOISE)
    rigid = model_motion(*poses(centers, headings), CHORD, LEVER, NOISE)
    ground = np.zeros((51, 3))

    def excess(motion, first):
        return frame_motion(
            motion,
            np.arange(first, first + 51)[: frames - first],
            np.arange(frames),
            ground,
            HEIGHT,
            0.5,
            1.5,
        )

    assert excess(bent, 10).heading_excess_deg > 15.0
    assert 30 <= excess(bent, 10).heading_excess_frame <= 60
    assert excess(rigid, 10).heading_excess_deg < 0  # the same path, its cameras turning with it
    # A window that ends before the bend, or starts after it, is consistent.
    early = frame_motion(bent, np.arange(1, 28), np.arange(frames), ground, HEIGHT, 0.5, 1.5)
    assert early.heading_excess_deg < 0
    assert excess(bent, 61).heading_excess_deg < 0


def test_the_near_end_is_where_the_path_reaches_the_first_visible_road():
    ground = np.array([[0.0, 1.5, 0.0], [1.0, 1.5, 2.0], [3.0, 1.5, 6.0]])
    assert near_end_offset(ground, 1.0) == pytest.approx(0.5)
    assert near_end_offset(ground, 4.0) == pytest.approx(2.0)
    assert near_end_offset(ground, 7.0) is None  # the path stops before the road shows


def test_a_straight_path_beside_the_camera_has_its_near_end_off_by_widths():
    """A camera yawed 40 deg off a straight path: at the first visible road, depth z, the path is
    z tan(40) to the side, which is more than a ribbon width."""
    rotations, translations = straight(yaw=np.radians(40.0))
    motion = model_motion(rotations, translations, CHORD, LEVER, NOISE)
    centers = geometry.camera_centers(rotations, translations)
    ground = (centers[10:61] - centers[10]) @ rotations[10].T + np.array([0.0, HEIGHT, 0.0])
    slope = 0.5
    result = frame_motion(motion, np.arange(10, 61), np.arange(80), ground, HEIGHT, slope, 1.5 * HEIGHT)
    depth = HEIGHT / slope
    assert result.near_end_widths == pytest.approx(
        depth * np.tan(np.radians(40.0)) / (1.5 * HEIGHT), rel=1e-6
    )
    assert result.off_axis_deg == pytest.approx(40.0, abs=1e-6)


@pytest.mark.parametrize("k", [0.0, -0.1, 0.1])
def test_bottom_ray_slope_undoes_the_lens(k):
    camera = Camera("SIMPLE_RADIAL", 640, 360, (320.0, 320.0, 180.0, k))
    slope = bottom_ray_slope(camera)
    distorted = distort_normalized(camera, np.array([[0.0, slope]]))[0, 1]
    assert 320.0 * distorted + 180.0 == pytest.approx(360.0, abs=0.05)
    if k == 0.0:
        assert slope == pytest.approx(180.0 / 320.0, abs=1e-3)


def test_a_turn_explains_the_offset_of_its_own_circle():
    assert turn_offset(0.0, 5.0) == 0.0
    assert turn_offset(1 / 10.0, 6.0) == pytest.approx(10.0 - 8.0)
    assert turn_offset(1 / 4.0, 6.0) == pytest.approx(4.0)  # turned through 90 deg before that depth


def test_a_kink_is_its_own_tightest_turn_and_excuses_no_more_sideslip_than_a_car_turns():
    """A pose glitch: the path jumps 1.5 units sideways in one frame. Its curvature is far beyond a
    car's, and the sideslip it may excuse stops at that of the tightest car turn."""
    frames = 80
    centers = np.stack([np.zeros(frames), np.zeros(frames), np.arange(frames, dtype=float)], axis=1)
    centers[40:, 0] += 1.5
    rotations, translations = poses(centers, np.zeros(frames))
    min_radius = 2.0 * HEIGHT
    motion = model_motion(rotations, translations, CHORD, LEVER, NOISE, min_radius=min_radius)
    result = frame_motion(motion, np.arange(10, 61), np.arange(frames), np.zeros((51, 3)), HEIGHT, 0.5, 1.5)
    assert result.tightest_radius < min_radius and 38 <= result.tightest_frame <= 41
    assert motion.sideslip_deg.max() == pytest.approx(np.degrees(np.arctan(LEVER / min_radius)))
    uncapped = model_motion(rotations, translations, CHORD, LEVER, NOISE)
    assert uncapped.sideslip_deg.max() > motion.sideslip_deg.max()
    turn = model_motion(*bicycle_turn(3.0 * HEIGHT, 2.0), CHORD, LEVER, NOISE, min_radius=min_radius)
    steady = frame_motion(turn, np.arange(5, 40), np.arange(80), np.zeros((35, 3)), HEIGHT, 0.5, 1.5)
    assert steady.tightest_radius > min_radius  # a car's sharp turn is no kink
