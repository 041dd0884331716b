"""OpenLaneV2 reachability ground truth: per frame, the lanes reachable in 5 s, as a mask.

The mask is drawn by `masks.draw_ribbon` with the labeling `MaskConfig`, so ground
truth and training labels share one projection and one width rule (1.5 x camera height).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ghost_tasks.camera import Camera
from ghost_tasks.config import MaskConfig
from ghost_tasks.errors import InputError
from ghost_tasks.evaluate import openlanev2
from ghost_tasks.evaluate.reachability import (
    ReachedLane,
    ego_lane_index,
    future_travel,
    reachable_lanes,
)
from ghost_tasks.masks import draw_ribbon

log = logging.getLogger(__name__)

# The ground normal pointing down, in the ego frame (x forward, y left, z up).
EGO_DOWN = np.array([0.0, 0.0, -1.0])

SKIP_NO_FUTURE = "no full 5 s future in the segment"
SKIP_NO_LANES = "no lane centerlines"


@dataclass(frozen=True)
class GroundTruthConfig:
    masks: MaskConfig = field(default_factory=MaskConfig)  # the labeling masks' horizon, width, near, step
    split: str = "val"  # paper: OpenLaneV2 subset B evaluation split
    camera_name: str = openlanev2.FRONT_CAMERA  # paper: front camera view
    timestamp_seconds: float = openlanev2.TIMESTAMP_SECONDS_SUBSET_B  # subset B ids are microseconds
    multilane_min_lanes: int = 4  # paper Table I: "frames that contain at least four lanes"
    # Paper: the closest centerline, whatever its direction. Set (e.g. 90) to skip lanes pointing away.
    max_heading_deviation_deg: float | None = None


@dataclass(frozen=True)
class FrameReachability:
    """One frame's reachable lanes, or why it was skipped (then `reached` is empty)."""

    frame: openlanev2.Frame
    skip_reason: str | None
    speed: float = 0.0  # m/s averaged over the horizon
    budget: float = 0.0  # metres: speed x horizon
    ego_lane: int | None = None
    reached: tuple[ReachedLane, ...] = ()

    @property
    def lane_count(self) -> int:
        return len(self.reached)


def segment_reachability(
    frames: list[openlanev2.Frame], config: GroundTruthConfig
) -> list[FrameReachability]:
    """Reachable lanes of every frame of one segment (its later poses give each frame's speed)."""
    horizon = config.masks.horizon_seconds
    times = np.array([frame.time_seconds(config.timestamp_seconds) for frame in frames])
    positions = np.stack([frame.ego_translation for frame in frames])
    results = []
    for index, frame in enumerate(frames):
        travel = future_travel(times, positions, index, horizon)
        if travel is None:
            results.append(FrameReachability(frame, SKIP_NO_FUTURE))
            continue
        speed = travel / horizon
        budget = speed * horizon
        centerlines = [lane.points for lane in frame.lanes]
        ego = ego_lane_index(centerlines, config.max_heading_deviation_deg) if centerlines else None
        if ego is None:
            results.append(FrameReachability(frame, SKIP_NO_LANES, speed, budget))
            continue
        reached = reachable_lanes(centerlines, frame.topology, ego, budget)
        log.debug("%s: %.2f m/s, %d lanes reachable", frame.timestamp, speed, len(reached))
        results.append(FrameReachability(frame, None, speed, budget, ego, tuple(reached)))
    return results


def iter_reachability(
    root: Path, config: GroundTruthConfig, data_dict: Path | None = None
) -> Iterator[FrameReachability]:
    """Every frame of the split in segment and time order, usable or skipped."""
    for frames in openlanev2.iter_segments(root, config.split, config.camera_name, data_dict):
        yield from segment_reachability(frames, config)


def render_camera(frame: openlanev2.Frame, size: tuple[int, int] | None) -> Camera:
    """The frame's camera, rescaled to `size` (W, H) like a plain image resize would."""
    if size is None or size == (frame.camera.width, frame.camera.height):
        return frame.camera
    return frame.camera.scaled(*size)


def render_mask(reachability: FrameReachability, camera: Camera, masks: MaskConfig) -> np.ndarray:
    """0/255 mask: the union of ribbons along every reachable clipped centerline."""
    frame = reachability.frame
    height = frame.camera_height
    if height <= 0:
        raise InputError(
            f"{frame.split}/{frame.segment}/{frame.timestamp}: camera height {height:.3f} m "
            "from the extrinsic is not above the ego ground"
        )
    # Centerlines are in the ego frame; the extrinsic maps camera -> ego, so invert it.
    rotation = frame.camera_rotation.T
    translation = -rotation @ frame.camera_translation
    mask = np.zeros((camera.height, camera.width), dtype=np.uint8)
    for lane in reachability.reached:
        ribbon = draw_ribbon(rotation, translation, lane.points, EGO_DOWN, camera, height, masks)
        np.maximum(mask, ribbon, out=mask)
    return mask
