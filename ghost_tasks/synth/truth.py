"""Ground-truth path masks of a clip, drawn from its true poses by the labels' ribbon code."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ghost_tasks import geometry
from ghost_tasks.camera import Camera
from ghost_tasks.config import MaskConfig
from ghost_tasks.masks import draw_ribbon


def truth_masks(
    rotations: np.ndarray,
    translations: np.ndarray,
    camera: Camera,
    camera_height: float,
    horizon_frames: int,
    masks: MaskConfig = MaskConfig(),
) -> Iterator[tuple[int, np.ndarray]]:
    """(frame, 0/255 mask) of the driven path for every frame with a full future.

    Frame i's path is its own centre and the next `horizon_frames` centres, each dropped by the
    camera height along its own camera's down axis, 1.5 x camera height wide (paper, Post
    Processing). The synthetic and KITTI benchmarks both draw truth here, with the labels' code
    and (by default) the labels' ribbon settings, so only poses and heights differ.
    """
    centers = geometry.camera_centers(rotations, translations)
    down = geometry.down_axes(rotations)
    for index in range(len(rotations) - horizon_frames):
        window = slice(index, index + horizon_frames + 1)
        track = geometry.ground_track(centers[window], down[window], camera_height)
        yield (
            index,
            draw_ribbon(
                rotations[index], translations[index], track, down[window], camera, camera_height, masks
            ),
        )
