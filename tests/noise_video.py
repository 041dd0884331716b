"""A factory for tests that need a video in a store but never reach SfM: random-noise frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ghost_tasks import pipeline
from ghost_tasks.config import FramesConfig, LabelConfig


def ingested_noise_video(root: Path, frames: int, size: tuple[int, int]):
    """(store URI, LabelConfig, IngestResult) of `frames` WxH noise PNGs ingested at native size."""
    folder = root / "frames"
    folder.mkdir()
    rng = np.random.default_rng(0)
    width, height = size
    for index in range(frames):
        noise = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        cv2.imwrite(str(folder / f"{index:06d}.png"), noise)
    store_uri = str(root / "store")
    config = LabelConfig(frames=FramesConfig(size=None))
    return store_uri, config, pipeline.ingest_video(str(folder), store_uri, config.frames)
