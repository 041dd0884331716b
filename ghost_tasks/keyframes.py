"""Keyframes: fold frames where the camera did not move into the frame before them.

A stop in traffic feeds SfM dozens of near-identical images; their zero-baseline pairs
raised pose error ~10x on a 22-frame stop (measured). Each frame is compared with the last
keyframe by sparse optical flow; below a small median flow it shares that keyframe's pose.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ghost_tasks.config import KeyframeConfig

# Corners tracked per comparison; enough for a stable median, cheap at analysis width.
MAX_CORNERS = 300


def _load_gray(path: Path, width: int) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ValueError(f"cannot read frame {path}")
    scale = width / image.shape[1]
    if scale < 1.0:
        image = cv2.resize(image, (width, int(round(image.shape[0] * scale))), interpolation=cv2.INTER_AREA)
    return image


def median_flow(reference: np.ndarray, current: np.ndarray) -> float | None:
    """Median sparse optical-flow magnitude in pixels, or None when nothing can be tracked."""
    corners = cv2.goodFeaturesToTrack(reference, MAX_CORNERS, qualityLevel=0.01, minDistance=7)
    if corners is None or len(corners) < 10:
        return None
    tracked, status, _ = cv2.calcOpticalFlowPyrLK(reference, current, corners, None)
    good = status.ravel() == 1
    if good.sum() < 10:
        return None
    return float(np.median(np.linalg.norm((tracked - corners).reshape(-1, 2)[good], axis=1)))


def select_keyframes(image_paths: list[Path], frame_indices: list[int], config: KeyframeConfig) -> np.ndarray:
    """For each frame, the frame index of the keyframe whose pose it shares (itself if moved)."""
    keyframe_of = np.asarray(frame_indices, dtype=np.int64).copy()
    if not image_paths:
        return keyframe_of
    reference = _load_gray(image_paths[0], config.analysis_width)
    reference_index = frame_indices[0]
    threshold = config.min_flow_fraction * float(np.hypot(*reference.shape))
    for position in range(1, len(image_paths)):
        current = _load_gray(image_paths[position], config.analysis_width)
        flow = median_flow(reference, current)
        if flow is not None and flow < threshold:
            keyframe_of[position] = reference_index
            continue
        reference, reference_index = current, frame_indices[position]
    return keyframe_of
