"""Synthetic road frames with a known path mask, for tests and benchmarks of training (no video needed).

The path is a trapezoid painted darker than the ground and shifted per frame, so a network
learns it from the image alone in a few steps; the noise makes PNGs about as costly to
decode as camera frames of the same size.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np


def road_sample(index: int, seed: int, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(RGB uint8 HxWx3, mask uint8 HxW 0/255) of frame `index` of synthetic video `seed`, size (W, H)."""
    import cv2
    import numpy as np

    width, height = size
    rng = np.random.default_rng(seed * 100_003 + index)
    rows = np.linspace(0, 1, height, dtype=np.float32)[:, None, None]
    sky = np.array((120, 170, 230), np.float32) * (1 - 0.5 * rows)
    ground = np.array((110, 110, 105), np.float32) + 20 * rows
    horizon = height // 2
    image = np.where(np.arange(height)[:, None, None] < horizon, sky, ground) * np.ones(
        (1, width, 1), np.float32
    )
    image += rng.normal(0, 4, image.shape).astype(np.float32)
    centre = width / 2 + (index % 5 - 2) * width / 16 + (seed % 3 - 1) * width / 12
    top, bottom = horizon + height // 40, height - 1
    polygon = np.array(
        [
            (centre - width * 0.05, top),
            (centre + width * 0.05, top),
            (centre + width * 0.3, bottom),
            (centre - width * 0.3, bottom),
        ],
        np.int32,
    )
    mask = np.zeros((height, width), np.uint8)
    cv2.fillPoly(mask, [polygon], 255)
    image[mask > 0] -= 45
    return np.clip(image, 0, 255).astype(np.uint8), mask


def write_synthetic_store(
    uri: str, videos: dict[str, int], size: tuple[int, int], version: str = "synthetic-v1"
) -> str:
    """Commit frames and one complete label version of synthetic `videos` (id -> frame count) at `uri`."""
    import cv2

    from storage import open_store
    from storage.schema import LabelRow

    def png(array: np.ndarray) -> bytes:
        ok, data = cv2.imencode(".png", array)
        if not ok:
            raise RuntimeError("PNG encoding failed")
        return data.tobytes()

    store = open_store(uri)
    for seed, (video_id, count) in enumerate(sorted(videos.items())):
        frames, labels = [], []
        for i in range(count):
            image, mask = road_sample(i, seed, size)
            frames.append({"frame_index": i, "timestamp_s": i / 10, "image": png(image[..., ::-1])})
            labels.append(
                LabelRow(
                    frame_index=i, timestamp_s=i / 10, status="ok", camera_height=1.5, model_id=0, mask=mask
                )
            )
        store.commit_frames(video_id, {"source": "synthetic"}, [store.write_frame_shard(video_id, 0, frames)])
        chunk = store.write_unit_labels(video_id, version, 0, labels, model_files={})
        store.commit_labels(video_id, version, config={"synthetic": True}, summary={}, shard_uris=[chunk])
    return uri
