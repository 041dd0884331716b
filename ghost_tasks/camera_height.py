"""Camera height above the road, in the model's own (arbitrary) units.

Paper §III-C: accumulate a global ground set from points seen in the lower-central image
region, then per frame fit a Theil-Sen line of y_c against z_c to the nearby ground points in
camera coordinates; the intercept is that frame's height, the median over frames is the
model's. The paper's radius (1.0 SfM units) depends on COLMAP's scale, so the radius here is
a multiple of the median inter-frame step, which is scale-free.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import theilslopes

from ghost_tasks.config import HeightConfig
from ghost_tasks.geometry import camera_centers
from ghost_tasks.sfm.types import SparseModel


@dataclass(frozen=True)
class HeightEstimate:
    camera_height: float | None  # model units; None when no frame had enough ground points
    per_frame: dict[int, float]  # frame index -> Theil-Sen intercept
    ground_point_count: int
    radius: float  # search radius used, model units
    median_step: float  # median distance between consecutive distinct camera centres

    @cached_property
    def spread(self) -> float | None:
        """How much the frames disagree on the height: median |h_i - h| / h (None: too few frames).

        One rigid, correctly calibrated model puts the road at the same depth below every camera;
        a focal self-calibrated wrong bends the scene, and the frames' heights scatter."""
        return height_spread(np.fromiter(self.per_frame.values(), dtype=float))


def ground_point_rows(model: SparseModel, config: HeightConfig) -> np.ndarray:
    """Rows of `points_xyz` observed in the road region of interest of any frame."""
    width, height = model.camera.width, model.camera.height
    u, v = model.observation_xy[:, 0], model.observation_xy[:, 1]
    in_roi = (u > config.roi_u_min * width) & (u < config.roi_u_max * width) & (v > config.roi_v_min * height)
    return np.unique(model.observation_point[in_roi])


def median_step(centers: np.ndarray) -> float:
    """Median distance between consecutive distinct camera centres (stops excluded)."""
    steps = np.linalg.norm(np.diff(centers, axis=0), axis=1)
    moving = steps[steps > 1e-9 * (np.abs(centers).max() + 1.0)]
    return float(np.median(moving)) if moving.size else 0.0


def estimate_camera_height(model: SparseModel, config: HeightConfig) -> HeightEstimate:
    """The model's camera height: median of per-frame Theil-Sen intercepts."""
    centers = camera_centers(model.rotations, model.translations)
    step = median_step(centers)
    ground_rows = ground_point_rows(model, config)
    radius = config.radius_in_steps * step
    if ground_rows.size < config.min_points or step <= 0.0:
        return HeightEstimate(None, {}, int(ground_rows.size), radius, step)
    ground = model.points_xyz[ground_rows]
    tree = cKDTree(ground)
    neighbours = tree.query_ball_point(centers, r=radius)
    per_frame: dict[int, float] = {}
    for index, rows in enumerate(neighbours):
        if len(rows) < config.min_points:
            continue
        local = ground[np.asarray(rows)] @ model.rotations[index].T + model.translations[index]
        # Only points ahead of and below the camera can be road seen in the region of interest.
        local = local[(local[:, 2] > 0) & (local[:, 1] > 0)]
        if len(local) < config.min_points:
            continue
        if len(local) > config.max_points:
            nearest = np.argsort(np.linalg.norm(local, axis=1))[: config.max_points]
            local = local[nearest]
        intercept = ground_line_intercept(local[:, 2], local[:, 1])
        if intercept > 0:
            per_frame[int(model.frame_indices[index])] = intercept
    camera_height = float(np.median(list(per_frame.values()))) if per_frame else None
    return HeightEstimate(camera_height, per_frame, int(ground_rows.size), radius, step)


def height_spread(per_frame_heights: np.ndarray) -> float | None:
    """Median absolute deviation of per-frame heights over their median; None below 3 frames."""
    if per_frame_heights.size < 3:
        return None
    median = float(np.median(per_frame_heights))
    return float(np.median(np.abs(per_frame_heights - median)) / median) if median > 0 else None


def ground_line_intercept(depth: np.ndarray, down: np.ndarray) -> float:
    """Theil-Sen fit of down = intercept + slope * depth; returns the intercept (height at z=0).

    The "joint" intercept, median(down - slope * depth), survives one-sided outliers (kerbs,
    cars) better than median(down) - slope * median(depth).
    """
    slope, intercept, _, _ = theilslopes(down, depth, method="joint")
    return float(intercept)
