"""Frames: decode a video or read an image folder, sample by timestamp, resize, plan work units.

Sampling follows timestamps, not every k-th frame, so 29.97 or variable-rate sources still
give 10 samples per second. A frame's index is its position in the sampled sequence.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ghost_tasks.config import FramesConfig
from ghost_tasks.errors import InputError

logger = logging.getLogger(__name__)

# Files `ghost predict` treats as videos (labeling opens any file OpenCV decodes).
VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".webm", ".m4v")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
# A video that decodes fewer than this share of its declared frames is truncated.
MIN_DECODED_SHARE = 0.9


@dataclass(frozen=True)
class Frame:
    frame_index: int
    timestamp_s: float
    image: np.ndarray  # H x W x 3, BGR uint8 (OpenCV order)


@dataclass(frozen=True)
class WorkUnit:
    """One SfM work unit: frames [start, stop) go to SfM, labels are kept for [own_start, own_stop).

    Owned ranges partition the video, so each frame is labeled once. Before them, `warm-up`
    frames give the first owned poses neighbours on both sides; after them, the horizon's
    frames give the last owned frames their 5 s future in the same model."""

    index: int
    start: int
    own_start: int
    own_stop: int
    stop: int


def image_folder_files(folder: Path) -> list[Path]:
    return sorted(path for path in folder.iterdir() if path.suffix.lower() in IMAGE_SUFFIXES)


def fitted_size(width: int, height: int, box: tuple[int, int] | None) -> tuple[int, int]:
    """The size that fits (width, height) inside `box` keeping the aspect ratio, up or down.

    Stretching would make pixels non-square, which single-focal camera models (the paper's
    SIMPLE_RADIAL_FISHEYE among them) cannot represent; 16:9 sources get exactly 1280x720.
    Smaller sources are enlarged, as the paper resizes every video to 720x1280: SfM on a real
    640x360 dashcam clip registered 0 of 74 frames at its own size and all 74 at 1280x720
    (docs/labeling.md, "Frames").
    """
    if box is None:
        return width, height
    scale = min(box[0] / width, box[1] / height)
    return max(int(round(width * scale)), 1), max(int(round(height * scale)), 1)


def resize(array: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """`array` (an image or mask) at (width, height): area averaging when shrinking, bilinear
    when growing. The one resize rule of frames, training samples and baselines."""
    height, width = array.shape[:2]
    if (width, height) == tuple(size):
        return array
    shrink = size[0] * size[1] < width * height
    return cv2.resize(array, tuple(size), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def _resize(image: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    return resize(image, fitted_size(image.shape[1], image.shape[0], size))


def _as_bgr(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image


class TimestampSampler:
    """Keeps the first frame at or after each 1/fps tick of the source's clock."""

    def __init__(self, fps: float) -> None:
        self.period = 1.0 / fps
        self.next_tick = 0.0

    def keep(self, timestamp: float) -> bool:
        if timestamp + 1e-6 < self.next_tick:
            return False
        while self.next_tick <= timestamp + 1e-6:
            self.next_tick += self.period
        return True


def sample_timestamps(timestamps: list[float], fps: float) -> list[int]:
    """Positions of the source frames that the sampler keeps."""
    sampler = TimestampSampler(fps)
    return [position for position, timestamp in enumerate(timestamps) if sampler.keep(timestamp)]


def read_frames(source: Path, config: FramesConfig) -> Iterator[Frame]:
    """Sampled, resized frames of a local video file or image folder, in order."""
    if source.is_dir():
        yield from _read_folder(source, config)
    elif source.is_file():
        yield from _read_video(source, config)
    else:
        raise InputError(f"{source}: no such file or folder")


def _read_folder(folder: Path, config: FramesConfig) -> Iterator[Frame]:
    files = image_folder_files(folder)
    if not files:
        raise InputError(f"{folder}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
    timestamps = [position / config.source_fps for position in range(len(files))]
    for frame_index, position in enumerate(sample_timestamps(timestamps, config.fps)):
        image = cv2.imread(str(files[position]), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise InputError(f"{files[position]}: not a readable image")
        yield Frame(frame_index, timestamps[position], _resize(_as_bgr(image), config.size))


def _read_video(path: Path, config: FramesConfig) -> Iterator[Frame]:
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise InputError(f"{path}: not a readable video")
    try:
        declared = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        source_fps = capture.get(cv2.CAP_PROP_FPS) or 0.0
        if source_fps and config.fps > source_fps + 1e-6:
            logger.info(
                "%s: source has %.2f fps, below the requested %.2f; keeping every frame",
                path,
                source_fps,
                config.fps,
            )
        sampler = TimestampSampler(config.fps)
        decoded = 0
        frame_index = 0
        while True:
            ok, image = capture.read()
            if not ok:
                break
            position_ms = capture.get(cv2.CAP_PROP_POS_MSEC)
            timestamp = (
                position_ms / 1000.0
                if position_ms > 0 or decoded == 0
                else decoded / (source_fps or config.fps)
            )
            decoded += 1
            if not sampler.keep(timestamp):
                continue
            yield Frame(frame_index, timestamp, _resize(image, config.size))
            frame_index += 1
        if decoded == 0:
            raise InputError(f"{path}: not a readable video (no frame decoded)")
        if declared > 0 and decoded < MIN_DECODED_SHARE * declared:
            raise InputError(f"{path}: truncated video (decoded {decoded} of {declared} frames)")
    finally:
        capture.release()


def plan_units(num_frames: int, config: FramesConfig) -> list[WorkUnit]:
    """Units of `unit_frames` owned frames, `unit_warmup` frames before and `unit_overlap` after."""
    if config.unit_overlap < 0 or config.unit_warmup < 0 or config.unit_frames <= 0:
        raise InputError("unit_frames must be positive, unit_overlap and unit_warmup non-negative")
    owned = [
        [own_start, min(own_start + config.unit_frames, num_frames)]
        for own_start in range(0, num_frames, config.unit_frames)
    ]
    # A tiny tail cannot be reconstructed alone: the unit before it owns it too.
    if len(owned) > 1 and owned[-1][1] - owned[-1][0] < config.min_frames:
        tail_stop = owned.pop()[1]
        owned[-1][1] = tail_stop
    return [
        WorkUnit(
            index,
            max(own_start - config.unit_warmup, 0),
            own_start,
            own_stop,
            min(own_stop + config.unit_overlap, num_frames),
        )
        for index, (own_start, own_stop) in enumerate(owned)
    ]
