"""Truth for real dashcam video without poses: the ego lane's two boundary lines, drawn per frame.

A car that holds its lane drives between those lines, so a right label lies between them and is
centred on them. A fixture (JSON) gives, for every 5th sampled frame, each boundary as a
polyline in the source video's pixels, bottom first. `score_in_lane` scores one mask against
one frame's lane: the share of its pixels inside the lane, and at every scored row how far the
mask's centre lies from the lane's centre, as a fraction of the lane's width there.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ghost_tasks.errors import InputError


@dataclass(frozen=True)
class LaneScoreConfig:
    # In lane, for real dashcam labels: >= 90 % of an ok mask's pixels in the ego lane, its centre
    # within 25 % of the lane width at every row (docs/labeling.md, "Real dashcam video").
    min_inside_share: float = 0.9
    max_centre_offset: float = 0.25
    # Rows where the drawn lane is narrower than this share of the image width are not scored for
    # the centre: near the vanishing point a 1-px offset is already a large share of the lane.
    min_lane_width_fraction: float = 0.02


@dataclass(frozen=True)
class LaneFrame:
    """One frame's ego lane: left and right boundary polylines (K, 2), x and y in source pixels."""

    timestamp_s: float
    left: np.ndarray
    right: np.ndarray

    @property
    def top(self) -> float:
        """The highest image row (smallest y) both lines were drawn to."""
        return float(max(self.left[:, 1].min(), self.right[:, 1].min()))


@dataclass(frozen=True)
class LaneTruth:
    source: str  # the video, relative to the shared data folder
    width: int  # source pixels the lines are drawn in
    height: int
    frames: tuple[LaneFrame, ...]

    def at(self, timestamp_s: float, tolerance_s: float = 0.02) -> LaneFrame | None:
        """The drawn frame at this timestamp, if there is one."""
        for frame in self.frames:
            if abs(frame.timestamp_s - timestamp_s) <= tolerance_s:
                return frame
        return None


@dataclass(frozen=True)
class LaneScore:
    inside_share: float  # mask pixels between the lines (rows the lines cover) / all mask pixels
    max_centre_offset: float  # worst row: |mask centre - lane centre| / lane width
    mean_centre_offset: float
    rows: int  # rows whose centre was scored
    mask_pixels: int

    def in_lane(self, config: LaneScoreConfig) -> bool:
        return (
            self.mask_pixels > 0
            and self.inside_share >= config.min_inside_share
            and self.max_centre_offset <= config.max_centre_offset
        )


def load_lane_truth(path: str | Path) -> LaneTruth:
    """Read a lane fixture; a malformed file is a one-line InputError."""
    try:
        data = json.loads(Path(path).read_text())
        frames = tuple(
            LaneFrame(
                float(frame["timestamp_s"]),
                _polyline(frame["left"]),
                _polyline(frame["right"]),
            )
            for frame in data["frames"]
        )
        return LaneTruth(str(data["source"]), int(data["width"]), int(data["height"]), frames)
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise InputError(f"{path}: not a lane truth file ({error})") from None


def _polyline(points) -> np.ndarray:
    array = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(array) < 2:
        raise ValueError("a lane line needs at least two points")
    return array[np.argsort(-array[:, 1])]  # bottom (largest y) first


def _x_at_rows(line: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """x of a polyline at image rows, extended straight below its lowest point."""
    ys, xs = line[::-1, 1], line[::-1, 0]  # increasing y for np.interp
    inside = np.interp(rows, ys, xs)
    slope = (line[0, 0] - line[1, 0]) / (line[0, 1] - line[1, 1])
    below = line[0, 0] + slope * (rows - line[0, 1])
    return np.where(rows > line[0, 1], below, inside)


def score_in_lane(
    mask: np.ndarray, lane: LaneFrame, truth_size: tuple[int, int], config: LaneScoreConfig
) -> LaneScore:
    """Score a 0/255 mask (any size of the same aspect) against one frame's drawn lane."""
    height, width = mask.shape
    scale_x, scale_y = width / truth_size[0], height / truth_size[1]
    left = lane.left * (scale_x, scale_y)
    right = lane.right * (scale_x, scale_y)
    top = int(np.ceil(lane.top * scale_y))
    rows = np.arange(height, dtype=float) + 0.5
    x_left, x_right = _x_at_rows(left, rows), _x_at_rows(right, rows)
    columns = np.arange(width, dtype=float) + 0.5
    covered = rows >= top
    inside = covered[:, None] & (columns[None, :] >= x_left[:, None]) & (columns[None, :] <= x_right[:, None])
    on = mask > 0
    total = int(on.sum())
    if total == 0:
        return LaneScore(0.0, float("inf"), float("inf"), 0, 0)
    offsets = []
    lane_width = x_right - x_left
    for row in np.nonzero(covered & on.any(axis=1))[0]:
        if lane_width[row] < config.min_lane_width_fraction * width:
            continue
        centre = columns[on[row]].mean()
        offsets.append(abs(centre - 0.5 * (x_left[row] + x_right[row])) / lane_width[row])
    return LaneScore(
        inside_share=float((on & inside).sum()) / total,
        max_centre_offset=float(max(offsets)) if offsets else float("inf"),
        mean_centre_offset=float(np.mean(offsets)) if offsets else float("inf"),
        rows=len(offsets),
        mask_pixels=total,
    )
