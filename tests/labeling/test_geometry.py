import numpy as np
import pytest

from ghost_tasks import geometry
from ghost_tasks.camera import Camera, max_valid_radius, project_points


def analytic_ribbon(
    camera: Camera, camera_height: float, half_width: float, z_min: float, z_max: float
) -> np.ndarray:
    """Straight ribbon on the road y = h ahead of a level pinhole camera, row by row."""
    fx, fy = camera.focal_xy
    cx, cy = camera.principal_point
    mask = np.zeros((camera.height, camera.width), dtype=np.uint8)
    for row in range(camera.height):
        v = row + 0.5 - cy
        if v <= 0:
            continue
        depth = fy * camera_height / v
        if not (z_min <= depth <= z_max):
            continue
        half = fx * half_width / depth
        columns = np.arange(camera.width) + 0.5
        mask[row, np.abs(columns - cx) <= half] = 255
    return mask


def straight_track(camera_height: float, z_start: float, z_stop: float, count: int = 30) -> np.ndarray:
    depth = np.linspace(z_start, z_stop, count)
    return np.stack([np.zeros(count), np.full(count, camera_height), depth], axis=1)


def test_known_pose_projects_known_ribbon(pinhole):
    camera_height, half_width = 1.5, 1.125
    track = straight_track(camera_height, 3.0, 40.0)
    mask = geometry.rasterize_ribbon(
        np.eye(3), np.zeros(3), track, np.array([0.0, 1.0, 0.0]), half_width, pinhole, 1e-3, 0.15
    )
    expected = analytic_ribbon(pinhole, camera_height, half_width, 3.0, 40.0)
    assert expected.any()
    assert geometry.mask_iou(mask, expected) > 0.97


def test_ribbon_crossing_behind_the_camera_is_clipped_not_dropped(pinhole):
    camera_height, half_width = 1.5, 1.125
    track = straight_track(camera_height, -10.0, 40.0)
    mask = geometry.rasterize_ribbon(
        np.eye(3), np.zeros(3), track, np.array([0.0, 1.0, 0.0]), half_width, pinhole, 1e-3, 0.15
    )
    expected = analytic_ribbon(pinhole, camera_height, half_width, 1e-3, 40.0)
    assert mask[-1].any(), "the part in front of the camera reaches the bottom row"
    assert geometry.mask_iou(mask, expected) > 0.97


def test_camera_pose_moves_the_ribbon(pinhole):
    """The same world ribbon seen from a camera shifted 1 unit left appears right of centre."""
    track = straight_track(1.5, 3.0, 30.0)
    translation = np.array([1.0, 0.0, 0.0])  # camera centre at x = -1
    mask = geometry.rasterize_ribbon(
        np.eye(3), translation, track, np.array([0.0, 1.0, 0.0]), 0.5, pinhole, 1e-3, 0.15
    )
    columns = np.nonzero(mask[-40])[0]
    assert columns.mean() > pinhole.principal_point[0] + 20


def test_barrel_distortion_does_not_fold_far_points_into_the_image():
    camera = Camera("SIMPLE_RADIAL", 640, 360, (320.0, 320.0, 180.0, -0.3))
    radius = max_valid_radius(camera)
    assert radius == pytest.approx(1 / np.sqrt(0.9), rel=0.01)
    far_right = np.array([[12.0, 1.5, 3.0]])  # normalised radius 4: folds back without the clip
    pixels, valid = project_points(camera, far_right)
    assert 0 <= pixels[0, 0] < camera.width or pixels[0, 0] < 0  # the naive projection lands back in range
    assert not valid[0]
    track = np.array([[12.0, 1.5, 2.0], [12.0, 1.5, 4.0]])
    mask = geometry.rasterize_ribbon(
        np.eye(3), np.zeros(3), track, np.array([0.0, 1.0, 0.0]), 0.5, camera, 1e-3, 0.1
    )
    assert not mask[:, : camera.width // 2].any()


@pytest.mark.parametrize(
    "model,params",
    [
        ("SIMPLE_RADIAL", [700, 600, 180, -0.1]),
        ("RADIAL", [700, 600, 180, -0.05, 0.01]),
        ("OPENCV", [700, 710, 600, 180, -0.1, 0.01, 0.001, -0.002]),
        ("SIMPLE_RADIAL_FISHEYE", [700, 600, 180, 0.05]),
        ("RADIAL_FISHEYE", [700, 600, 180, 0.05, -0.01]),
        ("OPENCV_FISHEYE", [700, 710, 600, 180, 0.05, -0.01, 0.002, 0.001]),
        ("PINHOLE", [700, 710, 600, 180]),
    ],
)
def test_projection_matches_colmap(model, params):
    import pycolmap

    rng = np.random.default_rng(0)
    points = rng.uniform([-2, -1, 0.5], [2, 1.5, 5], (50, 3))
    reference = np.asarray(
        pycolmap.Camera(model=model, width=1242, height=375, params=params).img_from_cam(points)
    )
    ours, _ = project_points(Camera(model, 1242, 375, tuple(params)), points)
    np.testing.assert_allclose(ours, reference, atol=1e-6)


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(1)
    source = rng.normal(size=(40, 3))
    angle = 0.4
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    target = 3.5 * source @ rotation.T + np.array([1.0, -2.0, 0.5])
    scale, found_rotation, translation = geometry.umeyama_similarity(source, target)
    assert scale == pytest.approx(3.5)
    np.testing.assert_allclose(found_rotation, rotation, atol=1e-9)
    np.testing.assert_allclose(translation, [1.0, -2.0, 0.5], atol=1e-9)


def test_camera_scaled_keeps_the_lens():
    camera = Camera("SIMPLE_RADIAL", 1280, 720, (1000.0, 640.0, 360.0, 0.05))
    half = camera.scaled(640, 360)
    assert half.params == (500.0, 320.0, 180.0, 0.05)
