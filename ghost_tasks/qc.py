"""Quality control: a status and a reason for every frame, and a per-video summary.

Statuses: ok, stationary (did not move over the horizon: a legitimate stop), null (moved, yet
no valid mask: the paper's "null frames", and frames whose own window a forward dashcam could
not have driven), unregistered (SfM left it out), no_future (the video ends before the horizon
does). Every rule looks at the frame's own 5 s window, never at the whole model, so a bent
stretch nulls its frames and leaves the rest of the unit labeled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ghost_tasks.config import QcConfig
from ghost_tasks.masks import FutureTrack
from ghost_tasks.motion import FrameMotion
from storage.schema import STATUSES, frames_with_future, label_yield

__all__ = ["STATUSES", "FrameEvidence", "FrameStatus", "classify_before_mask", "classify_mask", "summarize"]


@dataclass(frozen=True)
class FrameEvidence:
    """What the frame's window says beyond its track (None: not measured)."""

    motion: FrameMotion | None = None
    window_height_spread: float | None = None  # median |h_j - h| / h over the window's own heights


# The rules that look at a frame's window (`_implausible`): a frame they null could be labeled by
# a mapping that is not bent, so labeling maps such a unit again (sfm.remap_while_bent).
WINDOW_RULES = ("off_axis", "near_end", "turn_radius", "heading", "window_heights")


@dataclass(frozen=True)
class FrameStatus:
    frame_index: int
    status: str
    reason: str
    rule: str = ""  # which of WINDOW_RULES nulled the frame, "" for every other status


def classify_before_mask(
    frame_index: int,
    num_video_frames: int,
    horizon_frames: int,
    track: FutureTrack | None,
    camera_height: float | None,
    config: QcConfig,
    evidence: FrameEvidence = FrameEvidence(),
) -> FrameStatus | None:
    """Status from the cheap checks, or None when the frame's mask should be drawn.

    Fewer but right labels: a frame whose window a rigidly mounted forward camera could not have
    driven (`evidence`) is null with the reason, whatever the rest of its model does."""
    if frame_index + horizon_frames >= num_video_frames:
        return FrameStatus(
            frame_index, "no_future", f"video ends {num_video_frames - 1 - frame_index} frames later"
        )
    if track is None:
        return FrameStatus(frame_index, "unregistered", "frame not in any SfM model")
    if camera_height is None:
        return FrameStatus(frame_index, "null", "no ground points to estimate the camera height")
    if track.travel < config.stationary_travel_fraction * camera_height:
        return FrameStatus(
            frame_index, "stationary", f"travel {track.travel / camera_height:.2f} x height over the horizon"
        )
    if track.registered_fraction < config.min_future_fraction:
        return FrameStatus(
            frame_index, "null", f"only {track.registered_fraction:.0%} of the horizon registered"
        )
    implausible = _implausible(evidence, camera_height, config)
    if implausible is None:
        return None
    rule, reason = implausible
    return FrameStatus(frame_index, "null", reason, rule)


def _implausible(evidence: FrameEvidence, camera_height: float, config: QcConfig) -> tuple[str, str] | None:
    """(rule, reason) when a forward dashcam could not have driven this window, else None."""
    motion = evidence.motion
    if motion is not None:
        if motion.off_axis_deg > config.max_off_axis_deg:
            return "off_axis", (
                f"implausible path: it leaves {motion.off_axis_deg:.0f} deg off the camera's axis "
                f"(a forward dashcam: at most {config.max_off_axis_deg:.0f})"
            )
        if motion.near_end_widths is not None and motion.near_end_widths > config.max_near_end_widths:
            return "near_end", (
                f"implausible path: it starts {motion.near_end_widths:.1f} ribbon widths beside the camera "
                f"(at most {config.max_near_end_widths:g})"
            )
        radius = motion.tightest_radius / camera_height
        if radius < config.min_turn_radius:
            return "turn_radius", (
                f"implausible path: it turns tighter than a car can, a radius of {radius:.1f} camera heights "
                f"at frame {motion.tightest_frame} (at least {config.min_turn_radius:g})"
            )
        if motion.heading_excess_deg > 0.0:
            excess, frame = motion.heading_excess_deg, motion.heading_excess_frame
            return "heading", (
                f"inconsistent window: the camera does not turn with its path "
                f"({excess:.0f} deg beyond the sideslip at frame {frame})"
            )
    spread = evidence.window_height_spread
    if spread is not None and spread > config.max_window_height_spread:
        return "window_heights", (
            f"inconsistent window: its frames' camera heights spread {spread:.0%} "
            f"(limit {config.max_window_height_spread:.0%})"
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
