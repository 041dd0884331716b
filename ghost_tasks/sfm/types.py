"""What SfM hands the other steps: plain arrays, no pycolmap objects (they neither pickle nor hash)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ghost_tasks.camera import Camera
from ghost_tasks.errors import GhostError

if TYPE_CHECKING:
    from ghost_tasks.config import SfmConfig


class SfmFailure(GhostError):
    """The footage could not be reconstructed (not a bug, not a bad setting)."""


@dataclass(frozen=True)
class SparseModel:
    """One reconstructed model as plain arrays (pycolmap objects neither pickle nor hash)."""

    model_id: int
    camera: Camera
    frame_indices: np.ndarray  # (N,) int, sorted
    rotations: np.ndarray  # (N, 3, 3) world -> camera
    translations: np.ndarray  # (N, 3)
    points_xyz: np.ndarray  # (P, 3) world
    observation_frame: np.ndarray  # (M,) frame index of each 2D observation
    observation_point: np.ndarray  # (M,) row into points_xyz
    observation_xy: np.ndarray  # (M, 2) keypoint pixel coordinates
    mean_reprojection_error: float

    @property
    def num_frames(self) -> int:
        return len(self.frame_indices)


@dataclass(frozen=True)
class SfmResult:
    models: tuple[SparseModel, ...]
    camera_model: str
    model_dirs: tuple[Path, ...]  # COLMAP binary models, same order as `models`
    notes: tuple[str, ...]  # why a fallback or choice was made, for the QC summary
    database: Path | None = None  # features and matches, for mapping again (`reconstruct(features=)`)
    # The settings that made `database` and the models: the caller's, or a retry's
    # (`strategy._another_look`); mapping again from `database` starts from these.
    config: SfmConfig | None = None


@dataclass(frozen=True)
class Attempt:
    """One mapping inside sfm (pycolmap reconstructions): what `strategy` compares and keeps."""

    reconstructions: dict
    registered: int  # frames the mapper registered, of those it was given
    reprojection_error: float
    notes: tuple[str, ...]
    map_every: int = 1  # the mapper was given 1 frame in this many (`mapped_names`)


def frame_index_of(image_name: str) -> int:
    """Frame images are named by their 0-based index in the sampled sequence."""
    return int(Path(image_name).stem)


def to_sparse_model(reconstruction, model_id: int) -> SparseModel:
    """Copy a pycolmap.Reconstruction into plain arrays."""
    (camera_id,) = list(reconstruction.cameras)[:1]
    colmap_camera = reconstruction.cameras[camera_id]
    camera = Camera(
        colmap_camera.model.name,
        int(colmap_camera.width),
        int(colmap_camera.height),
        tuple(float(value) for value in colmap_camera.params),
    )
    point_ids = np.array(sorted(reconstruction.point3D_ids()), dtype=np.int64)
    row_of_point = {int(point_id): row for row, point_id in enumerate(point_ids)}
    points_xyz = np.array([reconstruction.points3D[int(pid)].xyz for pid in point_ids]).reshape(-1, 3)
    frames, rotations, translations = [], [], []
    obs_frame, obs_point, obs_xy = [], [], []
    for image in reconstruction.images.values():
        if not image.has_pose:
            continue
        frame_index = frame_index_of(image.name)
        pose = image.cam_from_world()
        frames.append(frame_index)
        rotations.append(pose.rotation.matrix())
        translations.append(np.asarray(pose.translation))
        for point2d in image.points2D:
            if point2d.has_point3D():
                obs_frame.append(frame_index)
                obs_point.append(row_of_point[int(point2d.point3D_id)])
                obs_xy.append(point2d.xy)
    order = np.argsort(frames)
    return SparseModel(
        model_id=model_id,
        camera=camera,
        frame_indices=np.asarray(frames, dtype=np.int64)[order],
        rotations=np.asarray(rotations).reshape(-1, 3, 3)[order],
        translations=np.asarray(translations).reshape(-1, 3)[order],
        points_xyz=points_xyz,
        observation_frame=np.asarray(obs_frame, dtype=np.int64),
        observation_point=np.asarray(obs_point, dtype=np.int64),
        observation_xy=np.asarray(obs_xy, dtype=float).reshape(-1, 2),
        mean_reprojection_error=float(reconstruction.compute_mean_reprojection_error()),
    )
