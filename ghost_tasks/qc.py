"""Quality control: a status and a reason for every frame, and a per-video summary.

Statuses: ok, stationary (did not move over the horizon: a legitimate stop), null (moved, yet
no valid mask: the paper's "null frames"), unregistered (SfM left it out), no_future (the
video ends before the horizon does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ghost_tasks.config import QcConfig
from ghost_tasks.masks import FutureTrack
from storage.schema import STATUSES, frames_with_future, label_yield

__all__ = ["STATUSES", "FrameStatus", "classify_before_mask", "classify_mask", "summarize"]


@dataclass(frozen=True)
class FrameStatus:
    frame_index: int
    status: str
    reason: str


def classify_before_mask(
    frame_index: int,
    num_video_frames: int,
    horizon_frames: int,
    track: FutureTrack | None,
    camera_height: float | None,
    config: QcConfig,
    height_spread: float | None = None,
) -> FrameStatus | None:
    """Status from the cheap checks, or None when the frame's mask should be drawn.

    `height_spread` is how much the model's frames disagree on the camera height
    (`HeightEstimate.spread`): fewer but right labels, so an inconsistent model labels nothing."""
    if frame_index + horizon_frames >= num_video_frames:
        return FrameStatus(
            frame_index, "no_future", f"video ends {num_video_frames - 1 - frame_index} frames later"
        )
    if track is None:
        return FrameStatus(frame_index, "unregistered", "frame not in any SfM model")
    if camera_height is None:
        return FrameStatus(frame_index, "null", "no ground points to estimate the camera height")
    if height_spread is not None and height_spread > config.max_height_spread:
        return FrameStatus(
            frame_index,
            "null",
            f"model inconsistent: its frames' camera heights spread {height_spread:.0%} "
            f"(limit {config.max_height_spread:.0%}; a wrongly self-calibrated focal bends the scene)",
        )
    if track.travel < config.stationary_travel_fraction * camera_height:
        return FrameStatus(
            frame_index, "stationary", f"travel {track.travel / camera_height:.2f} x height over the horizon"
        )
    if track.registered_fraction < config.min_future_fraction:
        return FrameStatus(
            frame_index, "null", f"only {track.registered_fraction:.0%} of the horizon registered"
        )
    return None


def classify_mask(frame_index: int, mask: np.ndarray, ends_below_view: bool, config: QcConfig) -> FrameStatus:
    """A moving frame is ok only if its ribbon lands in the image.

    A short path that ends before the first visible metre of road (a car creeping to a stop)
    is a legitimate stop, not a null frame: its true mask is empty too.
    """
    fraction = float(np.count_nonzero(mask)) / mask.size
    if fraction >= config.min_mask_fraction:
        return FrameStatus(frame_index, "ok", "")
    if ends_below_view:
        return FrameStatus(frame_index, "stationary", "path ends before the visible road")
    return FrameStatus(frame_index, "null", "trajectory projects outside the image")


def summarize(counts: dict[str, int], heights: dict[str, float | None], notes: list[str]) -> dict:
    """Per-video counts, yield (ok / frames that have a future), heights and model notes."""
    return {
        "frames": sum(counts.values()),
        "counts": {name: counts.get(name, 0) for name in STATUSES},
        "yield": label_yield(counts),
        "frames_with_future": frames_with_future(counts),
        "camera_heights": dict(heights),
        "models": len(heights),
        "notes": list(notes),
    }
