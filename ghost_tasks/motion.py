"""What the ego-motion of a forward dashcam can be: pure functions on one model's poses.

The paper assumes the camera is rigidly mounted on a car that follows a kinematic bicycle model
(§III-C). Then, in each frame's own camera coordinates, the car travels along a fixed direction
(how the camera is mounted, close to its optical axis) up to the sideslip of a point ahead of
the rear axle in a turn, atan(lever x curvature). A window whose path bends while its cameras
do not turn, or whose path starts beside the camera, is not the drive in the video: QC nulls
those frames (docs/labeling.md, "QC").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ghost_tasks import geometry
from ghost_tasks.camera import Camera, distort_normalized, max_valid_radius


@dataclass(frozen=True)
class ModelMotion:
    """Per registered frame of one model (rows as in the model): where it travels."""

    travel: (
        np.ndarray
    )  # (N, 3) unit direction of travel in the frame's camera coordinates; nan: too little motion
    curvature: np.ndarray  # (N,) path curvature, 1 / model units (0 where unknown)
    sideslip_deg: (
        np.ndarray
    )  # (N,) how far a rigid mount's travel may leave its straight-road direction there
    noise_deg: float  # what pose noise adds to the angle between two frames' directions

    def departure(self, rows: np.ndarray) -> np.ndarray:
        """Direction of travel where a window starts: its first row that moves (nan: none does)."""
        for row in rows:
            if np.all(np.isfinite(self.travel[row])):
                return self.travel[row]
        return np.full(3, np.nan)


def angle_deg(first: np.ndarray, second: np.ndarray) -> float:
    """Angle between two vectors in degrees (nan when either is nan or zero)."""
    norms = np.linalg.norm(first) * np.linalg.norm(second)
    if not np.isfinite(norms) or norms == 0.0:
        return float("nan")
    return float(np.degrees(np.arccos(np.clip(np.dot(first, second) / norms, -1.0, 1.0))))


def _chord_ends(arclength: np.ndarray, half_chord: float) -> tuple[np.ndarray, np.ndarray]:
    """For each row, the nearest rows at least `half_chord` of path before and after (clipped)."""
    before = np.searchsorted(arclength, arclength - half_chord, side="right") - 1
    after = np.searchsorted(arclength, arclength + half_chord, side="left")
    return np.clip(before, 0, len(arclength) - 1), np.clip(after, 0, len(arclength) - 1)


def model_motion(
    rotations: np.ndarray,
    translations: np.ndarray,
    chord: float,
    lever: float,
    noise_deg: float,
    min_radius: float = 0.0,
) -> ModelMotion:
    """Directions of travel and curvature of one model's (sorted) frames.

    `chord` (model units): the travel direction of a frame is that of the chord through it,
    `chord` long, so slow frames are not dominated by pose noise; shorter paths give nan.
    `lever` (model units): how far ahead of the rear axle the camera may sit; `noise_deg`:
    how much two frames' directions may differ on a straight road. The sideslip a turn allows
    is that of the tightest turn a car makes (`min_radius`), however sharp a kink in the path."""
    centers = geometry.camera_centers(rotations, translations)
    count = len(centers)
    steps = np.linalg.norm(np.diff(centers, axis=0), axis=1) if count > 1 else np.zeros(0)
    arclength = np.concatenate([[0.0], np.cumsum(steps)])
    before, after = _chord_ends(arclength, 0.5 * chord)
    travel = np.full((count, 3), np.nan)
    curvature = np.zeros(count)
    for row in range(count):
        first, last = before[row], after[row]
        length = arclength[last] - arclength[first]
        if length < chord or first == row or last == row:
            continue
        local = rotations[row] @ (centers[last] - centers[first])
        travel[row] = local / np.linalg.norm(local)
        turn = np.radians(angle_deg(centers[row] - centers[first], centers[last] - centers[row]))
        curvature[row] = turn / (0.5 * length) if np.isfinite(turn) else 0.0
    allowed = np.abs(curvature) if min_radius <= 0 else np.minimum(np.abs(curvature), 1.0 / min_radius)
    sideslip = np.degrees(np.arctan(lever * allowed))
    return ModelMotion(travel, curvature, sideslip, noise_deg)


def bottom_ray_slope(camera: Camera) -> float:
    """y / z of the ray through the bottom-centre pixel (cx, height), distortion undone.

    A flat road `h` below the camera meets that ray at depth h / slope: where the road first
    shows at the bottom of the image, under the principal point."""
    _, fy = camera.focal_xy
    _, cy = camera.principal_point
    target = (camera.height - cy) / fy
    radii = np.linspace(0.0, max_valid_radius(camera), 4001)
    probe = np.stack([np.zeros_like(radii), radii], axis=1)
    distorted = distort_normalized(camera, probe)[:, 1]
    if target >= distorted[-1]:
        return float(radii[-1])
    return float(np.interp(target, distorted, radii))


def turn_offset(curvature: float, depth: float) -> float:
    """How far sideways a circle of this curvature, leaving straight ahead, is at `depth` ahead:
    what a turn explains of a path's offset where the road first shows."""
    if curvature <= 0.0:
        return 0.0
    radius = 1.0 / curvature
    return radius - float(np.sqrt(max(radius * radius - depth * depth, 0.0)))


def near_end_offset(ground_camera: np.ndarray, depth: float) -> float | None:
    """Lateral offset (camera x) of a ground track at `depth` ahead, by linear interpolation.

    `ground_camera` (K, 3): the track's ground points in the frame's camera coordinates, in
    travel order. None when the track never reaches that depth (a stop before the visible road)."""
    depths = ground_camera[:, 2]
    for index in range(1, len(ground_camera)):
        start, end = depths[index - 1], depths[index]
        if (start - depth) * (end - depth) <= 0 and start != end:
            fraction = (depth - start) / (end - start)
            return float(
                ground_camera[index - 1, 0]
                + fraction * (ground_camera[index, 0] - ground_camera[index - 1, 0])
            )
    return None


@dataclass(frozen=True)
class FrameMotion:
    """How plausible one frame's labeled path is for a forward dashcam (nan / None: unknown)."""

    off_axis_deg: float  # its direction of travel against its optical axis
    heading_excess_deg: float  # worst turn of travel against the camera in its window, beyond slack
    heading_excess_frame: int | None  # the window frame where that is
    near_end_widths: float | None  # offset where the road first shows, beyond its turn, in ribbon widths
    tightest_radius: float = float("inf")  # the window's sharpest turn, model units (inf: straight)
    tightest_frame: int | None = None  # where it is


def frame_motion(
    motion: ModelMotion,
    rows: np.ndarray,
    frame_indices: np.ndarray,
    ground_camera: np.ndarray,
    camera_height: float,
    bottom_slope: float,
    ribbon_width: float,
) -> FrameMotion:
    """The evidence for one frame: `rows` are its own and its window's rows in the model (own
    first), `ground_camera` its ground track in its own camera coordinates (travel order).

    A rigid mount keeps the direction of travel fixed in camera coordinates but for the
    sideslip at either end, so every window frame's direction is held to the frame's own."""
    own = int(rows[0])
    reference = motion.departure(rows)  # the frame's own, or where it starts moving
    turned = np.array([angle_deg(motion.travel[row], reference) for row in rows])
    excess = turned - motion.sideslip_deg[rows] - motion.sideslip_deg[own] - motion.noise_deg
    known = np.isfinite(excess)
    worst = int(np.argmax(np.where(known, excess, -np.inf))) if known.any() else None
    depth = camera_height / bottom_slope if bottom_slope > 0 else float("inf")
    offset = near_end_offset(ground_camera, depth)
    near_end = None
    if offset is not None:
        near_end = max(abs(offset) - turn_offset(float(np.max(np.abs(motion.curvature[rows]))), depth), 0.0)
        near_end /= ribbon_width
    sharpest = int(np.argmax(np.abs(motion.curvature[rows])))
    curvature = abs(float(motion.curvature[rows][sharpest]))
    return FrameMotion(
        off_axis_deg=angle_deg(reference, np.array([0.0, 0.0, 1.0])),
        heading_excess_deg=float(excess[worst]) if worst is not None else float("nan"),
        heading_excess_frame=int(frame_indices[rows[worst]]) if worst is not None else None,
        near_end_widths=near_end,
        tightest_radius=1.0 / curvature if curvature > 0 else float("inf"),
        tightest_frame=int(frame_indices[rows[sharpest]]) if curvature > 0 else None,
    )
