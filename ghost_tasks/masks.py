"""Trajectory masks: the next 5 s of camera centres, dropped to the road, drawn as a ribbon.

Paper §III-C: P_ground = P_cam + H_cam e_y, e_y "directed downward within the camera's local
reference frame": each future centre drops along its own camera's down axis, which follows the
road's pitch over the 5 s (on KITTI-03 the current camera's axis for all of them cost 0.011 IoU,
docs/labeling.md, "Masks"). Ribbon width 1.5 x H_cam; projected through the estimated camera,
distortion included. Stationary frames share their keyframe's pose (see keyframes.py), so a
frame's future is looked up through it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ghost_tasks import geometry
from ghost_tasks.camera import Camera
from ghost_tasks.config import MaskConfig
from ghost_tasks.sfm.types import SparseModel


@dataclass(frozen=True)
class FutureTrack:
    """Where one frame's camera goes over the horizon, in one model's coordinates."""

    frame_index: int
    model_id: int
    rotation: np.ndarray  # (3, 3) world -> camera of the frame itself
    translation: np.ndarray  # (3,)
    centers: np.ndarray  # (K, 3) the frame's centre then its registered future centres
    registered_fraction: float  # share of the horizon's frames that the model registered
    travel: float  # path length of `centers`, model units
    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # model rows of `centers`
    down_axes: np.ndarray | None = None  # (K, 3) each centre's own down axis; None: the frame's own for all

    @property
    def downs(self) -> np.ndarray:
        """The down axis each centre drops along: its own camera's, or the frame's for all."""
        return self.rotation[1, :] if self.down_axes is None else self.down_axes


def future_track(
    model: SparseModel, keyframe_of: np.ndarray, frame_index: int, horizon_frames: int
) -> FutureTrack | None:
    """The frame's pose and future centres in `model`, or None if the frame is not in it.

    `keyframe_of[f]` is the keyframe whose pose frame f shares (itself when it moved).
    """
    own_row = _row_of(model, np.array([keyframe_of[frame_index]]))[0]
    if own_row < 0:
        return None
    window_rows = _row_of(model, keyframe_of[frame_index : frame_index + horizon_frames + 1])
    rows = window_rows[window_rows >= 0]
    registered_fraction = len(rows) / max(len(window_rows), 1)
    centers = geometry.camera_centers(model.rotations[rows], model.translations[rows])
    travel = float(np.linalg.norm(np.diff(centers, axis=0), axis=1).sum()) if len(rows) > 1 else 0.0
    return FutureTrack(
        frame_index=frame_index,
        model_id=model.model_id,
        rotation=model.rotations[own_row],
        translation=model.translations[own_row],
        centers=centers,
        registered_fraction=registered_fraction,
        travel=travel,
        rows=rows,
        down_axes=geometry.down_axes(model.rotations[rows]),
    )


def _row_of(model: SparseModel, frame_indices: np.ndarray) -> np.ndarray:
    """Row of each frame in the model's sorted frame list, -1 where it is not registered."""
    rows = np.searchsorted(model.frame_indices, frame_indices)
    rows = np.minimum(rows, max(model.num_frames - 1, 0))
    found = model.num_frames > 0 and model.frame_indices[rows] == frame_indices
    return np.where(found, rows, -1)


def render_trajectory_mask(
    track: FutureTrack, camera_height: float, model: SparseModel, config: MaskConfig
) -> np.ndarray:
    """Binary mask (0/255, frame size) of the ribbon under the future track."""
    return render_track_mask(track, camera_height, model.camera, config)


def render_track_mask(
    track: FutureTrack, camera_height: float, camera: Camera, config: MaskConfig
) -> np.ndarray:
    """The same ribbon through any camera: evaluation draws its straight-ahead prior here."""
    ground = geometry.ground_track(track.centers, track.downs, camera_height)
    return draw_ribbon(track.rotation, track.translation, ground, track.downs, camera, camera_height, config)


def draw_ribbon(
    rotation: np.ndarray,
    translation: np.ndarray,
    ground: np.ndarray,
    down: np.ndarray,
    camera: Camera,
    camera_height: float,
    config: MaskConfig,
) -> np.ndarray:
    """0/255 mask of a ground ribbon along `ground` (world), seen from pose (R, t) through `camera`.

    The one drawing code of labels, synthetic truth and OpenLaneV2 ground truth: width,
    near plane and resampling step all scale with the camera height as `config` says
    (paper: 1.5 x camera height wide), so the three differ only in poses and heights.
    """
    return geometry.rasterize_ribbon(
        rotation,
        translation,
        ground,
        down,
        half_width=0.5 * config.width_factor * camera_height,
        camera=camera,
        near=config.near_fraction * camera_height,
        max_step=config.step_fraction * camera_height,
    )


def ends_below_view(track: FutureTrack, camera_height: float, model: SparseModel) -> bool:
    """Whether the path's last ground point is ahead of the camera but under the image."""
    from ghost_tasks.camera import project_points

    end = geometry.ground_track(
        track.centers[-1:], np.broadcast_to(track.downs, track.centers.shape)[-1:], camera_height
    )
    pixels, valid = project_points(model.camera, end @ track.rotation.T + track.translation)
    return bool(valid[0] and pixels[0, 1] >= model.camera.height)
