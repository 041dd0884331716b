"""Tiny synthetic videos for store tests; also a writer process for crash/concurrency tests.

python -m tests.storage.synthetic STORE_URI NAME [NAME ...]   # writes each video, then "done"
"""

from __future__ import annotations

import hashlib
import sys
from dataclasses import dataclass

import cv2
import numpy as np

import storage
from storage.schema import LabelRow

VERSION = "v1-test"
CONFIG = {"mask_width": 1.5, "window": 50}


@dataclass(frozen=True)
class SyntheticVideo:
    name: str
    shards: int = 3
    frames_per_shard: int = 5
    height: int = 12
    width: int = 16

    @property
    def video_id(self) -> str:
        return storage.video_id_from_digest(hashlib.sha256(self.name.encode()).hexdigest(), self.name)

    @property
    def num_frames(self) -> int:
        return self.shards * self.frames_per_shard

    def frame_indices(self, shard: int) -> range:
        return range(shard * self.frames_per_shard, (shard + 1) * self.frames_per_shard)

    def image(self, frame_index: int) -> np.ndarray:
        """Deterministic RGB content, distinct per video and frame."""
        seed = int(hashlib.sha256(f"{self.name}/{frame_index}".encode()).hexdigest()[:8], 16)
        return np.random.default_rng(seed).integers(0, 256, (self.height, self.width, 3), dtype=np.uint8)

    def mask(self, frame_index: int) -> np.ndarray:
        mask = np.zeros((self.height, self.width), np.uint8)
        mask[self.height // 2 :, : 1 + frame_index % self.width] = 255
        return mask

    def status(self, frame_index: int) -> str:
        return "null" if frame_index % 4 == 3 else "ok"


def png(array: np.ndarray) -> bytes:
    """PNG bytes of an RGB (HxWx3) or grey (HxW) array."""
    if array.ndim == 3:
        array = cv2.cvtColor(array, cv2.COLOR_RGB2BGR)
    return cv2.imencode(".png", array)[1].tobytes()


def frame_rows(video: SyntheticVideo, shard: int) -> list[dict]:
    return [
        {"frame_index": i, "timestamp_s": i / 10, "image": png(video.image(i))}
        for i in video.frame_indices(shard)
    ]


def label_rows(video: SyntheticVideo, shard: int) -> list[LabelRow]:
    rows = []
    for i in video.frame_indices(shard):
        ok = video.status(i) == "ok"
        rows.append(
            LabelRow(
                frame_index=i,
                timestamp_s=i / 10,
                status=video.status(i),
                reason="" if ok else "no trajectory",
                camera_height=1.4 + shard / 10 if ok else None,
                model_id=shard,
                mask=video.mask(i) if ok else None,
                extra={"shard": shard},
            )
        )
    return rows


def model_files(shard: int) -> dict[int, dict[str, bytes]]:
    """WorkUnit `shard`'s one SfM model, numbered like the shard (stored as model_name(shard, shard))."""
    return {
        shard: {name: f"{name}:{shard}".encode() for name in ("cameras.bin", "images.bin", "points3D.bin")}
    }


def write_video(store, video: SyntheticVideo, version: str = VERSION) -> None:
    """What the labeling pipeline does per video, skipping whatever is already committed."""
    if not store.has_frames(video.video_id):
        uris = [
            store.write_frame_shard(video.video_id, shard, frame_rows(video, shard))
            for shard in range(video.shards)
        ]
        meta = {
            "source_name": video.name,
            "fps": 10.0,
            "width": video.width,
            "height": video.height,
            "num_frames": video.num_frames,
        }
        store.commit_frames(video.video_id, meta, uris)
    if not store.has_labels(video.video_id, version):
        uris = [
            store.write_unit_labels(
                video.video_id, version, shard, label_rows(video, shard), model_files(shard)
            )
            for shard in range(video.shards)
        ]
        summary = {
            "frames": video.num_frames,
            "ok": sum(video.status(i) == "ok" for i in range(video.num_frames)),
        }
        store.commit_labels(video.video_id, version, CONFIG, summary, uris)


def main(argv: list[str]) -> int:
    store = storage.open_store(argv[0])
    print("ready", flush=True)
    for name in argv[1:]:
        write_video(store, SyntheticVideo(name))
    print("done", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
