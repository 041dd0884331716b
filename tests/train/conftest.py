"""Fixtures: a tiny store of synthetic road clips, written through storage's writer API."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing here may download weights

FRAME_SIZE = (320, 160)  # stored frames (width, height); training resizes to 256x128
LABEL_VERSION = "test-v1"


def synthetic_frame(index: int, seed: int, size: tuple[int, int] = FRAME_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """A road-like RGB frame (sky gradient, grey ground) and its trapezoid path mask (0/255).

    The path is painted a little darker than the ground and moves with the frame, so a
    network can learn it from the image alone within a few steps.
    """
    width, height = size
    rng = np.random.default_rng(seed * 1000 + index)
    rows = np.linspace(0, 1, height, dtype=np.float32)[:, None, None]
    sky = np.array((120, 170, 230), np.float32) * (1 - 0.5 * rows)
    ground = np.array((110, 110, 105), np.float32) + 20 * rows
    horizon = height // 2
    image = np.where(np.arange(height)[:, None, None] < horizon, sky, ground) * np.ones((1, width, 1), np.float32)
    image += rng.normal(0, 4, image.shape).astype(np.float32)
    centre = width / 2 + (index % 5 - 2) * width / 16 + (seed % 3 - 1) * width / 12
    polygon = np.array(
        [(centre - width * 0.05, horizon + 4), (centre + width * 0.05, horizon + 4), (centre + width * 0.3, height - 1), (centre - width * 0.3, height - 1)],
        np.int32,
    )
    mask = np.zeros((height, width), np.uint8)
    cv2.fillPoly(mask, [polygon], 255)
    image[mask > 0] -= 45
    return np.clip(image, 0, 255).astype(np.uint8), mask


def _png(array: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", array)
    assert ok
    return data.tobytes()


def write_store(uri: str, videos: dict[str, int], version: str = LABEL_VERSION) -> str:
    """Commit frames and one label version for `videos` (id -> frame count) into the store at `uri`."""
    from storage import open_store

    store = open_store(uri)
    for seed, (video_id, count) in enumerate(sorted(videos.items())):
        frames, labels = [], []
        for i in range(count):
            image, mask = synthetic_frame(i, seed)
            frames.append({"frame_index": i, "timestamp_s": i / 10, "image_png": _png(image[..., ::-1])})
            labels.append(
                {"frame_index": i, "timestamp_s": i / 10, "status": "ok", "reason": "", "camera_height": 1.5, "model_id": 0, "mask_png": _png(mask)}
            )
        store.commit_frames(video_id, {"source": "synthetic"}, [store.write_frame_chunk(video_id, 0, frames)])
        chunk = store.write_label_chunk(video_id, version, 0, labels, model_files={})
        store.commit_labels(video_id, version, config={"synthetic": True}, summary={}, chunk_uris=[chunk])
    return uri


@pytest.fixture(scope="session")
def store_uri(tmp_path_factory) -> str:
    """Two 6-frame videos: enough for a split by video and a few batches."""
    return write_store(str(tmp_path_factory.mktemp("store")), {"clip-a": 6, "clip-b": 6})
