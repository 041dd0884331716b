"""A tiny OpenLaneV2 split in the exact on-disk layout, with a map whose answers are known.

Global map (metres, x forward, y left); the ego drives straight along +x at 10 m/s, so
every usable frame has a 50 m budget:

    A  ego lane        (-10, 0) -> (32, 0)        A -> B, C, F
    B  straight on     (32, 0)  -> (62, 0)        B -> D
    C  right fork      (32, 0)  -> (62, -10)      dead end
    F  left fork       (32, 0)  -> (62, 10)       dead end
    D  far lane        (62, 0)  -> (200, 0)       too far from the first frames
    O  oncoming        (200, 3.5) -> (-10, 3.5)   O -> A (a U-turn into A): never reachable from A

Keyframes every 0.5 s for 10 s (21 frames): t > 5 s has no full 5 s future (10 skipped).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

SPEED = 10.0
KEYFRAME_STEP_S = 0.5
FRAME_COUNT = 21
FIRST_TIMESTAMP_US = 1531883530412470  # nuScenes-style microseconds
SEGMENT = "11000"
SPLIT = "val"
K = [[1266.0, 0.0, 816.0], [0.0, 1266.0, 491.0], [0.0, 0.0, 1.0]]
CAMERA_HEIGHT = 1.5
CAMERA_FORWARD = 1.7
# Camera -> ego: camera z (forward) = ego x, camera x (right) = ego -y, camera y (down) = ego -z.
CAMERA_TO_EGO = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]

LANES_GLOBAL = {
    "A": [(-10.0, 0.0), (11.0, 0.0), (32.0, 0.0)],
    "B": [(32.0, 0.0), (62.0, 0.0)],
    "C": [(32.0, 0.0), (62.0, -10.0)],
    "F": [(32.0, 0.0), (62.0, 10.0)],
    "D": [(62.0, 0.0), (120.0, 0.0), (200.0, 0.0)],
    "O": [(200.0, 3.5), (-10.0, 3.5)],
}
EDGES = [("A", "B"), ("A", "C"), ("A", "F"), ("B", "D"), ("O", "A")]
LANE_IDS = {name: 100 + index for index, name in enumerate(LANES_GLOBAL)}


def timestamp(index: int) -> str:
    return str(FIRST_TIMESTAMP_US + int(round(index * KEYFRAME_STEP_S * 1e6)))


def ego_x(index: int) -> float:
    return SPEED * index * KEYFRAME_STEP_S


def frame_json(index: int, lanes: dict[str, list[tuple[float, float]]] = LANES_GLOBAL) -> dict:
    """One info JSON as OpenLaneV2 writes it (centerlines in the ego frame, lclc row -> column)."""
    names = list(lanes)
    x = ego_x(index)
    topology = [[int((a, b) in EDGES) for b in names] for a in names]
    return {
        "version": "v1.0",
        "segment_id": SEGMENT,
        "meta_data": {"source": "nuscenes", "source_id": "scene-test"},
        "timestamp": int(timestamp(index)),
        "sensor": {
            "CAM_FRONT": {
                "image_path": f"{SPLIT}/{SEGMENT}/image/CAM_FRONT/{timestamp(index)}.jpg",
                "extrinsic": {"rotation": CAMERA_TO_EGO, "translation": [CAMERA_FORWARD, 0.0, CAMERA_HEIGHT]},
                "intrinsic": {"K": K, "distortion": [0.0, 0.0, 0.0]},
            },
            "CAM_BACK": {
                "image_path": f"{SPLIT}/{SEGMENT}/image/CAM_BACK/{timestamp(index)}.jpg",
                "extrinsic": {"rotation": np.eye(3).tolist(), "translation": [0.0, 0.0, 1.5]},
                "intrinsic": {"K": K, "distortion": [0.0, 0.0, 0.0]},
            },
        },
        "pose": {"rotation": np.eye(3).tolist(), "translation": [x, 0.0, 0.0]},
        "annotation": {
            "lane_centerline": [
                {
                    "id": LANE_IDS[name],
                    "points": [[px - x, py, 0.0] for px, py in lanes[name]],
                    "is_intersection_or_connector": False,
                }
                for name in names
            ],
            "traffic_element": [],
            "topology_lclc": topology,
            "topology_lcte": [[] for _ in names],
        },
    }


@dataclass(frozen=True)
class OpenLaneFixture:
    root: Path
    info_dir: Path

    def info_path(self, index: int) -> Path:
        return self.info_dir / f"{timestamp(index)}.json"


def write_split(root: Path, images: tuple[int, int] | None = None) -> OpenLaneFixture:
    info_dir = root / SPLIT / SEGMENT / "info"
    info_dir.mkdir(parents=True)
    # Written out of order: the reader must sort by timestamp, not by listing order.
    for index in reversed(range(FRAME_COUNT)):
        (info_dir / f"{timestamp(index)}.json").write_text(json.dumps(frame_json(index)))
        if images is not None:
            image_dir = root / SPLIT / SEGMENT / "image" / "CAM_FRONT"
            image_dir.mkdir(parents=True, exist_ok=True)
            photo = np.full((images[1], images[0], 3), 90, np.uint8)
            cv2.imwrite(str(image_dir / f"{timestamp(index)}.jpg"), photo)
    # A map-element-bucket file sits beside the info files in the real layout; it is not a frame.
    (info_dir / f"{timestamp(0)}-ls.json").write_text("{}")
    return OpenLaneFixture(root, info_dir)


@pytest.fixture
def openlane(tmp_path: Path) -> OpenLaneFixture:
    return write_split(tmp_path / "OpenLane-V2")


@pytest.fixture
def openlane_with_images(tmp_path: Path) -> OpenLaneFixture:
    return write_split(tmp_path / "OpenLane-V2", images=(800, 450))
