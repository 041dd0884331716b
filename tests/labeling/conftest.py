"""Factories for small analytic scenes: a camera driving over a flat road."""

from __future__ import annotations

import numpy as np
import pytest

from ghost_tasks.camera import Camera, project_points
from ghost_tasks.sfm.types import SparseModel


def yaw_rotation(yaw: float) -> np.ndarray:
    """World->camera rotation for a level camera heading `yaw` radians to the right of +z."""
    cos, sin = np.cos(yaw), np.sin(yaw)
    camera_to_world = np.array([[cos, 0.0, sin], [0.0, 1.0, 0.0], [-sin, 0.0, cos]])
    return camera_to_world.T


def make_model(
    camera: Camera,
    centers: np.ndarray,
    yaws: np.ndarray,
    ground_points: np.ndarray,
    frame_indices: np.ndarray | None = None,
) -> SparseModel:
    """A SparseModel whose observations are exact projections of `ground_points`."""
    rotations = np.stack([yaw_rotation(yaw) for yaw in yaws])
    translations = -np.einsum("nij,nj->ni", rotations, centers)
    frames = np.arange(len(centers)) if frame_indices is None else np.asarray(frame_indices)
    obs_frame, obs_point, obs_xy = [], [], []
    for row, frame in enumerate(frames):
        pixels, valid = project_points(camera, ground_points @ rotations[row].T + translations[row])
        inside = (
            valid
            & (pixels[:, 0] >= 0)
            & (pixels[:, 0] < camera.width)
            & (pixels[:, 1] >= 0)
            & (pixels[:, 1] < camera.height)
        )
        for point in np.nonzero(inside)[0]:
            obs_frame.append(frame)
            obs_point.append(point)
            obs_xy.append(pixels[point])
    return SparseModel(
        model_id=0,
        camera=camera,
        frame_indices=frames.astype(np.int64),
        rotations=rotations,
        translations=translations,
        points_xyz=ground_points,
        observation_frame=np.asarray(obs_frame, dtype=np.int64),
        observation_point=np.asarray(obs_point, dtype=np.int64),
        observation_xy=np.asarray(obs_xy, dtype=float).reshape(-1, 2),
        mean_reprojection_error=0.0,
    )


@pytest.fixture
def pinhole() -> Camera:
    return Camera("PINHOLE", 640, 360, (320.0, 320.0, 320.0, 180.0))


@pytest.fixture
def straight_drive(pinhole):
    """60 frames driving straight along +z at 1 unit/frame, camera 1.5 units above a flat road (y down).

    `ground_slope` bends the scene: the road drops by that much per unit ahead while the path
    stays level, as in a model whose focal was self-calibrated wrong. `yaw_deg` turns every
    camera off the path (to the right), as no forward dashcam is."""

    def build(
        camera_height: float = 1.5,
        outlier_fraction: float = 0.0,
        seed: int = 0,
        frames: int = 60,
        ground_slope: float = 0.0,
        yaw_deg: float = 0.0,
    ) -> SparseModel:
        rng = np.random.default_rng(seed)
        centers = np.stack([np.zeros(frames), np.zeros(frames), np.arange(frames, dtype=float)], axis=1)
        count = 4000
        ground = np.stack(
            [rng.uniform(-4, 4, count), np.full(count, camera_height), rng.uniform(0, frames + 20, count)],
            axis=1,
        )
        ground[:, 1] += ground_slope * ground[:, 2]
        outliers = rng.random(count) < outlier_fraction
        ground[outliers, 1] = camera_height - rng.uniform(
            0.3, 3.0, outliers.sum()
        )  # obstacles above the road
        return make_model(pinhole, centers, np.full(frames, np.radians(yaw_deg)), ground)

    return build
