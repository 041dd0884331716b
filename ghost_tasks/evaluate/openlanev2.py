"""Reading OpenLaneV2 `info/[timestamp].json` frames straight from the JSON (no devkit).

Conventions, from the OpenLaneV2 data README and devkit (`docs/evaluation.md` cites them):
- `pose` maps ego to global: p_global = R p_ego + t (3x3 `rotation`, 3-vector `translation`).
- `sensor[camera].extrinsic` maps camera to ego: p_ego = R p_cam + t; the camera frame is
  OpenCV's (x right, y down, z forward). `intrinsic.K` is the 3x3 pinhole matrix.
- `annotation.lane_centerline[i].points` is an (n, 3) polyline in the ego frame (x forward,
  y left, z up, origin on the ground), ordered in the driving direction.
- `annotation.topology_lclc[i][j] = 1`: the end of centerline i connects to the start of j.
The `openlanev2` pip package pins old scipy/ortools, hence this small reader.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ghost_tasks.camera import Camera
from ghost_tasks.errors import InputError

log = logging.getLogger(__name__)

FRONT_CAMERA = "CAM_FRONT"  # subset B (nuScenes); subset A calls it ring_front_center
# nuScenes CAM_FRONT images are 1600x900; the info JSON carries no image size.
DEFAULT_IMAGE_SIZE = (1600, 900)
# Subset B frame ids are nuScenes timestamps in microseconds (subset A: nanoseconds).
TIMESTAMP_SECONDS_SUBSET_B = 1e-6
# The official root carries the subset's split list beside the split folders.
SUBSET_B_DATA_DICT = "data_dict_subset_B.json"


@dataclass(frozen=True)
class Lane:
    """One annotated centerline: its id, ego-frame points (n, 3) in driving order."""

    lane_id: str
    points: np.ndarray


@dataclass(frozen=True)
class Frame:
    """What ground truth needs from one info JSON, with the frame conventions resolved."""

    split: str
    segment: str
    timestamp: str  # the file stem, kept as text: ids are up to 19 digits
    ego_rotation: np.ndarray  # ego -> global
    ego_translation: np.ndarray
    camera: Camera  # PINHOLE at the JSON's (or the default) image size
    camera_rotation: np.ndarray  # camera -> ego
    camera_translation: np.ndarray
    image_path: str  # relative to the OpenLaneV2 root
    lanes: tuple[Lane, ...]
    topology: np.ndarray  # (n, n) bool, row -> column

    @property
    def camera_height(self) -> float:
        """Camera height over the ego ground plane: the extrinsic's z (ego z up, origin on ground)."""
        return float(self.camera_translation[2])

    def time_seconds(self, unit_seconds: float) -> float:
        return int(self.timestamp) * unit_seconds


def _matrix(value: object, shape: tuple[int, ...], what: str, path: Path) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{path}: {what} is not numeric") from None
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise InputError(f"{path}: {what} must be finite with shape {shape}, got {array.shape}")
    return array


def _image_size(sensor: dict) -> tuple[int, int]:
    """Width and height if the JSON carries them (it usually does not), else nuScenes'."""
    for holder in (sensor, sensor.get("intrinsic", {})):
        if "width" in holder and "height" in holder:
            return int(holder["width"]), int(holder["height"])
    return DEFAULT_IMAGE_SIZE


def _camera_from_k(k: np.ndarray, size: tuple[int, int], path: Path) -> Camera:
    if abs(k[0, 1]) > 1e-6 * abs(k[0, 0]) or not np.allclose(k[2], [0.0, 0.0, 1.0]):
        raise InputError(f"{path}: intrinsic K is not a plain pinhole matrix: {k.tolist()}")
    return Camera("PINHOLE", size[0], size[1], (k[0, 0], k[1, 1], k[0, 2], k[1, 2]))


def read_frame(path: Path, split: str, segment: str, camera_name: str = FRONT_CAMERA) -> Frame:
    """Parse one info JSON; any missing key or bad shape is a one-line InputError."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"{path}: not readable JSON ({error})") from None
    cameras = data.get("sensor", {}) if isinstance(data, dict) else {}
    if isinstance(cameras, dict) and cameras and camera_name not in cameras:
        raise InputError(f"{path}: no camera {camera_name!r} (has {', '.join(sorted(cameras))})")
    try:
        pose = data["pose"]
        sensor = data["sensor"][camera_name]
        annotation = data["annotation"]
        raw_lanes = annotation["lane_centerline"]
        raw_topology = annotation["topology_lclc"]
        k = _matrix(sensor["intrinsic"]["K"], (3, 3), "intrinsic K", path)
        extrinsic = sensor["extrinsic"]
        camera_rotation = _matrix(extrinsic["rotation"], (3, 3), "extrinsic rotation", path)
        camera_translation = _matrix(extrinsic["translation"], (3,), "extrinsic translation", path)
        ego_rotation = _matrix(pose["rotation"], (3, 3), "pose rotation", path)
        ego_translation = _matrix(pose["translation"], (3,), "pose translation", path)
        image_path = str(sensor["image_path"])
        lanes = []
        for index, lane in enumerate(raw_lanes):
            points = np.asarray(lane["points"], dtype=float)
            if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
                raise InputError(
                    f"{path}: lane_centerline[{index}] points must be (n>=2, 3), got {points.shape}"
                )
            lanes.append(Lane(str(lane.get("id", index)), points))
        count = len(lanes)
        topology = np.asarray(raw_topology, dtype=float).reshape(-1) if count else np.zeros(0)
    except KeyError as error:
        raise InputError(f"{path}: missing key {error} (camera {camera_name!r})") from None
    except (AttributeError, TypeError, ValueError) as error:
        raise InputError(f"{path}: malformed field ({error})") from None
    if topology.size != count * count:
        raise InputError(f"{path}: topology_lclc must be {count}x{count} for {count} centerlines")
    if abs(float(np.linalg.det(camera_rotation)) - 1.0) > 1e-3:
        raise InputError(f"{path}: extrinsic rotation is not a rotation matrix")
    return Frame(
        split=split,
        segment=segment,
        timestamp=path.stem,
        ego_rotation=ego_rotation,
        ego_translation=ego_translation,
        camera=_camera_from_k(k, _image_size(sensor), path),
        camera_rotation=camera_rotation,
        camera_translation=camera_translation,
        image_path=image_path,
        lanes=tuple(lanes),
        topology=topology.reshape(count, count) > 0.5,
    )


def _listed_files(root: Path, split: str, data_dict: Path) -> dict[str, list[Path]]:
    """The split's frames as a `data_dict_*.json` lists them: {split: {segment: [name.json]}}."""
    try:
        listing = json.loads(data_dict.read_text())
        segments = listing[split]
        return {
            str(segment): [root / split / str(segment) / "info" / str(name) for name in names]
            for segment, names in segments.items()
        }
    except FileNotFoundError:
        raise InputError(f"{data_dict}: split list not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"{data_dict}: not readable JSON ({error})") from None
    except KeyError:
        raise InputError(f"{data_dict}: no split {split!r} in the split list") from None
    except (AttributeError, TypeError):
        raise InputError(f"{data_dict}: expected {{split: {{segment: [timestamp.json, ...]}}}}") from None


def _walked_files(root: Path, split: str) -> dict[str, list[Path]]:
    return {
        info_dir.parent.name: [p for p in info_dir.glob("*.json") if p.stem.isdigit()]
        for info_dir in sorted((root / split).glob("*/info"))
    }


def segment_info_files(root: Path, split: str, data_dict: Path | None = None) -> dict[str, list[Path]]:
    """`{segment: info JSONs sorted by timestamp}` for one split.

    Frames come from the split list (`data_dict`, or ROOT/data_dict_subset_B.json when it
    exists), because one OpenLaneV2 root can hold subset A segments too; without a list,
    every ROOT/split/*/info/<digits>.json (the `-ls.json` bucket files are not frames).
    """
    split_dir = root / split
    if not split_dir.is_dir():
        raise InputError(f"{split_dir}: no such split folder under the OpenLaneV2 root")
    if data_dict is None and (root / SUBSET_B_DATA_DICT).is_file():
        data_dict = root / SUBSET_B_DATA_DICT
    if data_dict is not None:
        log.info("frames of split %s from %s", split, data_dict)
        listed = _listed_files(root, split, data_dict)
    else:
        listed = _walked_files(root, split)
    segments = {
        segment: sorted(files, key=lambda p: int(p.stem))
        for segment, files in sorted(listed.items())
        if files
    }
    if not segments:
        raise InputError(f"{split_dir}: no [segment]/info/[timestamp].json files found")
    return segments


def iter_segments(
    root: Path, split: str, camera_name: str = FRONT_CAMERA, data_dict: Path | None = None
) -> Iterator[list[Frame]]:
    """Each segment's frames in time order; a segment is the unit that future poses need."""
    for segment, files in segment_info_files(root, split, data_dict).items():
        log.debug("segment %s: %d frames", segment, len(files))
        yield [read_frame(path, split, segment, camera_name) for path in files]


def read_rgb(root: Path, frame: Frame) -> np.ndarray:
    """The frame's camera image as RGB uint8 (image paths are relative to the root)."""
    import cv2

    path = root / frame.image_path
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise InputError(f"{path}: image missing or unreadable")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
