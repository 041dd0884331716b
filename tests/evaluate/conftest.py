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


# --------------------------------------------------------------------------- truth masks and a training store

TRUTH_SIZE = (160, 90)  # (width, height) of truth masks and of the store's frames
STRAIGHT_CAMERA = ("PINHOLE", 100.0, 100.0, 80.0, 45.0)  # model, fx, fy, cx, cy at TRUTH_SIZE
STRAIGHT_STEP = 0.5  # model units per frame, straight along the optical axis
STRAIGHT_HEIGHT = 1.5  # camera height in the same units
STRAIGHT_FRAMES = 60  # with the 50-frame horizon: frames 0-9 have a full future
STORE_VERSION = "truth-test-v1"


def write_truth(folder: Path, masks: dict[str, np.ndarray], images: bool = False) -> Path:
    """One video in the `ghost export` layout: masks/<name>.png (0/255) and, optionally, frames/<name>.png."""
    (folder / "masks").mkdir(parents=True, exist_ok=True)
    for name, mask in masks.items():
        cv2.imwrite(str(folder / "masks" / f"{name}.png"), mask)
        if images:
            (folder / "frames").mkdir(exist_ok=True)
            cv2.imwrite(str(folder / "frames" / f"{name}.png"), np.full((*mask.shape, 3), 90, np.uint8))
    return folder


def straight_poses(frames: int = STRAIGHT_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """World->camera poses of a camera driving straight ahead along its own z axis."""
    rotations = np.repeat(np.eye(3)[None], frames, axis=0)
    translations = -np.stack([np.zeros(frames), np.zeros(frames), STRAIGHT_STEP * np.arange(frames)], axis=1)
    return rotations, translations


def straight_camera():
    from ghost_tasks.camera import Camera

    return Camera(STRAIGHT_CAMERA[0], *TRUTH_SIZE, STRAIGHT_CAMERA[1:])


def colmap_model_files(rotations: np.ndarray, translations: np.ndarray, tmp_dir: Path) -> dict[str, bytes]:
    """A real COLMAP binary model (what `ghost label` stores) with one camera and these poses."""
    import pycolmap

    name, *params = STRAIGHT_CAMERA
    reconstruction = pycolmap.Reconstruction()
    reconstruction.add_camera_with_trivial_rig(
        pycolmap.Camera(model=name, width=TRUTH_SIZE[0], height=TRUTH_SIZE[1], params=params, camera_id=1)
    )
    for index, (rotation, translation) in enumerate(zip(rotations, translations)):
        image = pycolmap.Image(name=f"{index:06d}.jpg", camera_id=1, image_id=index + 1)
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(rotation), translation)
        reconstruction.add_image_with_trivial_frame(image, pose)
    tmp_dir.mkdir(parents=True, exist_ok=True)
    reconstruction.write_binary(str(tmp_dir))
    return {path.name: path.read_bytes() for path in tmp_dir.iterdir()}


def left_half_mask() -> np.ndarray:
    mask = np.zeros((TRUTH_SIZE[1], TRUTH_SIZE[0]), np.uint8)
    mask[:, : TRUTH_SIZE[0] // 2] = 255
    return mask


def write_straight_store(uri: str, tmp_dir: Path, with_model: bool = True) -> str:
    """A labeled store of one straight drive: ok frames 0-9 alternate a left-half and a full mask
    (mean mask: 1 on the left, 0.5 on the right), frame 10 is null, the rest have no future."""
    from ghost_tasks.config import LabelConfig
    from storage import open_store
    from storage.schema import LabelRow

    def png(array: np.ndarray) -> bytes:
        return cv2.imencode(".png", array)[1].tobytes()

    store = open_store(uri)
    video = "straight"
    frames, labels = [], []
    full = np.full((TRUTH_SIZE[1], TRUTH_SIZE[0]), 255, np.uint8)
    for index in range(STRAIGHT_FRAMES):
        frames.append(
            {
                "frame_index": index,
                "timestamp_s": index / 10,
                "image": png(np.full((TRUTH_SIZE[1], TRUTH_SIZE[0], 3), 90, np.uint8)),
            }
        )
        status = "ok" if index < 10 else "null" if index == 10 else "no_future"
        mask = (left_half_mask() if index % 2 == 0 else full) if status == "ok" else None
        labels.append(
            LabelRow(
                index,
                index / 10,
                status,
                camera_height=STRAIGHT_HEIGHT if status == "ok" else None,
                model_id=0,
                mask=mask,
                keyframe=index,
            )
        )
    store.commit_frames(video, {"source": "straight"}, [store.write_frame_shard(video, 0, frames)])
    models = {0: colmap_model_files(*straight_poses(), tmp_dir / "model")} if with_model else {}
    unit = store.write_unit_labels(video, STORE_VERSION, 0, labels, model_files=models)
    store.commit_labels(
        video,
        STORE_VERSION,
        config=LabelConfig().version_dict(),
        summary={"camera_heights": {"0/0": STRAIGHT_HEIGHT}},
        shard_uris=[unit],
    )
    return uri


@pytest.fixture
def straight_store(tmp_path: Path) -> str:
    return write_straight_store(str(tmp_path / "store"), tmp_path / "colmap")


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory) -> tuple[Path, str]:
    """A real (tiny, CPU, random-init: nothing downloaded) UNet trained one step on a synthetic store."""
    import torch

    from ghost_tasks.train import ModelConfig, TrainConfig, train
    from ghost_tasks.train.synthetic import write_synthetic_store

    torch.set_num_threads(1)  # a shared 2-core machine: see tests/train/conftest.py
    folder = tmp_path_factory.mktemp("tiny-model")
    store = write_synthetic_store(str(folder / "store"), {"clip-a": 4, "clip-b": 4}, (320, 160), "test-v1")
    result = train(
        TrainConfig(
            store=store,
            run_dir=str(folder / "run"),
            model=ModelConfig(pretrained=False),
            size=(256, 128),
            batch_size=2,
            epochs=1,
            max_steps=1,
            device="cpu",
            workers=0,
        )
    )
    return Path(result.best_checkpoint), store
