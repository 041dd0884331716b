"""Shared by the labeling benchmarks: clips with truth, KITTI-03 truth, and scores read from a store.

Scores are computed on what `ghost label` committed (the store's masks), so every benchmark
measures the product path: ingest, work units, SfM, height, masks, QC and storage.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ghost_tasks import geometry  # noqa: E402
from ghost_tasks.camera import Camera  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
KITTI = SHARED / "kitti_odometry_03"  # frames 0-299: the tuning stretch every default was chosen on
KITTI_REST = SHARED / "kitti_odometry_03_300_800"  # frames 300-800: never tuned on
UDACITY = SHARED / "udacity_dashcam" / "solidWhiteRight.mp4"  # real dashcam, lane truth (tuning)
INTERSTATE = SHARED / "dashcam_interstate" / "driving.mp4"  # real dashcam, lane truth (never tuned on)
LANES = ROOT / "tests" / "data" / "lanes"  # the ego-lane truth drawn on the two dashcam clips
KITTI_HEIGHT = 1.65  # metres, KITTI's published camera mounting height
KITTI_K = (721.5377, 721.5377, 609.5593, 172.854)  # K.txt, rectified pinhole
RESULTS = ROOT / "benchmarks" / "results"

# The middle clip; every sweep clip changes one of these (the hard case three).
MIDDLE = dict(fov_deg=90.0, camera_height=1.5, speed=8.0, distortion=0.0, turn="left", stop_frames=0)
# Barrel is k < 0 (x_d = x (1 + k r^2) pulls the corners in). At FOV 90 on 16:9 the corner sits
# at r = 1.15; SIMPLE_RADIAL folds at r = 1 / sqrt(-3k), so k = -0.1 (13 % at the corner, the
# distortion folding just past it) is the strongest barrel this model can render without
# blank corners; issue 14 asks for "pinhole to strong barrel", the middle clip is the pinhole.
BARREL_K = -0.1
SWEEP = {
    "middle": {},
    "fov45": dict(fov_deg=45.0),
    "fov60": dict(fov_deg=60.0),
    "fov120": dict(fov_deg=120.0),
    "height0.8": dict(camera_height=0.8),
    "height2.5": dict(camera_height=2.5),
    "speed2": dict(speed=2.0),
    "speed20": dict(speed=20.0),
    "barrel": dict(distortion=BARREL_K),
    "s_bend_stop": dict(turn="s", stop_frames=25),
    # Issue 14's held-out clip: 150 frames (its "100/100 frames with a future").
    "hard": dict(fov_deg=53.0, camera_height=1.0, speed=6.0, frames=150),
}
# Rendered with scene settings the sweep never used (other ground textures, roadside widths and
# building heights, lens, height and speed together): no setting was chosen on these.
HELDOUT_RENDERS = {
    "ho_narrow_low_slow": dict(
        fov_deg=50.0,
        camera_height=0.9,
        speed=5.0,
        turn="right",
        seed=21,
        frames=150,
        layout_overrides=dict(lanes_left=2, sidewalk_width=4.0),
        min_turn_radius=20.0,
        building_height_range=(3.0, 8.0),
        ground_texel=0.03,
    ),
    "ho_fov71_curve": dict(
        fov_deg=71.0,
        camera_height=1.3,
        speed=8.0,
        turn="left",
        turn_angle_deg=60.0,
        seed=22,
        frames=150,
        layout_overrides=dict(verge_width=3.0),
        building_height_range=(10.0, 25.0),
        fog_distance=120.0,
    ),
    "ho_wide_fast_pitch": dict(
        fov_deg=105.0,
        camera_height=2.0,
        speed=14.0,
        turn="s",
        pitch_deg=4.0,
        seed=23,
        frames=150,
        distortion=-0.05,
        ground_texel=0.015,
        layout_overrides=dict(lanes_left=0, curb_width=0.4),
    ),
    "ho_720p_default": dict(frames=150, width=1280, height=720),
}


def synthetic_clip(out: Path, cache: Path | None = None, **settings) -> Path:
    """A rendered clip folder (video.mp4, masks/<frame>.png truth); see `ghost synth`.

    With `cache`, the clip is kept there under its settings and reused (a 1200-frame clip takes
    minutes to render); it is renamed into place only once whole."""
    from ghost_tasks.synth import SynthConfig, write_synthetic_clip
    from ghost_tasks.synth.config import RoadLayout

    layout = settings.pop("layout_overrides", None)
    if layout is not None:
        settings["layout"] = RoadLayout(**layout)
    config = SynthConfig(**settings)
    if cache is None:
        return write_synthetic_clip(out, config, progress=False)
    kept = cache / hashlib.sha256(repr(config).encode()).hexdigest()[:16]
    if not kept.is_dir():
        cache.mkdir(parents=True, exist_ok=True)
        partial = kept.with_name(kept.name + ".partial")
        shutil.rmtree(partial, ignore_errors=True)
        write_synthetic_clip(partial, config, progress=False)
        partial.rename(kept)
    return kept


def write_json(path: Path, data: dict, indent: int = 2) -> None:
    """Write a results file whole or not at all (a benchmark killed mid-write keeps the last one)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(path.suffix + ".partial")
    partial.write_text(json.dumps(data, indent=indent, default=str) + "\n")
    partial.replace(path)


def clip_truth(clip_dir: Path) -> dict[int, np.ndarray]:
    return {
        int(path.stem): cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        for path in sorted((clip_dir / "masks").glob("*.png"))
    }


def kitti_poses(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """World->camera rotations and translations from KITTI camera->world 3x4 rows."""
    rows = np.loadtxt(path).reshape(-1, 3, 4)
    rotations = np.transpose(rows[:, :, :3], (0, 2, 1))
    translations = -np.einsum("nij,nj->ni", rotations, rows[:, :, 3])
    return rotations, translations


def kitti_images() -> list[Path]:
    """All 801 KITTI-03 frames in order (PNG 0-299, JPEG 300-800)."""
    return sorted((KITTI / "image_0").glob("*.png")) + sorted((KITTI_REST / "image_0").glob("*.jpg"))


def kitti_all_poses() -> tuple[np.ndarray, np.ndarray]:
    """GT world->camera poses of all 801 frames (both files share one world frame)."""
    first, rest = kitti_poses(KITTI / "poses_gt.txt"), kitti_poses(KITTI_REST / "poses_gt.txt")
    return np.concatenate([first[0], rest[0]]), np.concatenate([first[1], rest[1]])


def kitti_folder(out: Path, frames: int, first: int = 0) -> Path:
    """KITTI-03 frames first .. first + frames - 1, linked (the data stays in ../shared)."""
    out.mkdir(parents=True, exist_ok=True)
    for path in kitti_images()[first : first + frames]:
        (out / path.name).symlink_to(path)
    return out


def kitti_truth(frames: int, horizon: int = 50, first: int = 0) -> dict[int, np.ndarray]:
    """Truth masks of frames first .. first + frames - 1 (keyed from 0, as `ghost label` numbers
    them), from the GT poses and the 1.65 m height, through the labels' ribbon code."""
    from ghost_tasks.synth import truth_masks

    rotations, translations = kitti_all_poses()
    window = slice(first, first + frames)
    first_image = cv2.imread(str(kitti_images()[0]))
    camera = Camera("PINHOLE", first_image.shape[1], first_image.shape[0], KITTI_K)
    return dict(truth_masks(rotations[window], translations[window], camera, KITTI_HEIGHT, horizon))


def store_scores(
    store_uri: str,
    truth: dict[int, np.ndarray],
    unit_starts: list[int] | None = None,
    boundary_frames: int = 10,
) -> dict:
    """Mask IoU of the store's ok labels against truth; yield over frames with truth.

    With `unit_starts`, IoU is also split into frames within `boundary_frames` of a unit
    boundary and the rest (issue 10: boundaries within 0.02 of the interior)."""
    import storage

    store = storage.open_store(store_uri)
    labels = store.labels()
    ious: dict[int, float] = {}
    statuses: dict[str, int] = {}
    for video_id, frame_index, status in zip(
        *(labels[name].to_pylist() for name in ("video_id", "frame_index", "status"))
    ):
        statuses[status] = statuses.get(status, 0) + 1
        if status == "ok" and frame_index in truth:
            mask = cv2.imdecode(
                np.frombuffer(store.read_mask(video_id, store.latest_version(), frame_index), np.uint8),
                cv2.IMREAD_GRAYSCALE,
            )
            ious[frame_index] = geometry.mask_iou(mask, at_size(truth[frame_index], mask.shape))
    values = np.array(list(ious.values())) if ious else np.zeros(0)
    # Frames with truth that got no mask are scored as an empty mask: 0 against a visible true
    # path (fewer labels must not look better), 1 where the true path is empty too (a stop).
    every = np.array(
        [ious.get(frame, geometry.mask_iou(np.zeros_like(mask), mask)) for frame, mask in truth.items()]
    )
    frames = labels["frame_index"].to_pylist()
    result = {
        "mean_iou": float(values.mean()) if values.size else 0.0,
        "p10_iou": float(np.percentile(values, 10)) if values.size else 0.0,
        "mean_iou_unlabeled_0": float(every.mean()) if every.size else 0.0,
        "p10_iou_unlabeled_0": float(np.percentile(every, 10)) if every.size else 0.0,
        "ok_with_truth": len(ious),
        "frames_with_truth": len(truth),
        "yield": len(ious) / max(len(truth), 1),
        "statuses": statuses,
        "frames_labeled": len(frames),
        "frames_unique": len(set(frames)),
    }
    if unit_starts:
        near = [
            iou
            for frame, iou in ious.items()
            if any(abs(frame - start) < boundary_frames for start in unit_starts[1:])
        ]
        far = [
            iou
            for frame, iou in ious.items()
            if not any(abs(frame - start) < boundary_frames for start in unit_starts[1:])
        ]
        result["boundary_iou"] = float(np.mean(near)) if near else None
        result["interior_iou"] = float(np.mean(far)) if far else None
        result["boundary_frames"] = len(near)
    return result


def at_size(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A truth mask at the labels' size: `ghost label` fits frames into its box (1280x720 by
    default), truth is drawn at the source's size."""
    if mask.shape == shape:
        return mask
    return cv2.resize(mask, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)


def store_lane_scores(store_uri: str, lanes_path: Path) -> dict:
    """How many of the store's ok masks lie in the drawn ego lane (frames with a drawn lane)."""
    import storage
    from ghost_tasks.evaluate.lane_truth import LaneScoreConfig, load_lane_truth, score_in_lane

    truth, config = load_lane_truth(lanes_path), LaneScoreConfig()
    store = storage.open_store(store_uri)
    labels = store.labels()
    scores = []
    for video_id, frame_index, timestamp, status in zip(
        *(labels[name].to_pylist() for name in ("video_id", "frame_index", "timestamp_s", "status"))
    ):
        lane = truth.at(timestamp)
        if status != "ok" or lane is None:
            continue
        mask = cv2.imdecode(
            np.frombuffer(store.read_mask(video_id, store.latest_version(), frame_index), np.uint8),
            cv2.IMREAD_GRAYSCALE,
        )
        scores.append(score_in_lane(mask, lane, (truth.width, truth.height), config))
    statuses = labels["status"].to_pylist()
    with_future = sum(status != "no_future" for status in statuses)
    return {
        "ok": statuses.count("ok"),
        "yield": statuses.count("ok") / max(with_future, 1),
        "scored": len(scores),
        "in_lane": sum(score.in_lane(config) for score in scores),
        "min_inside_share": min((score.inside_share for score in scores), default=None),
        "max_centre_offset": max((score.max_centre_offset for score in scores), default=None),
    }


def store_masks(store_uri: str) -> dict[int, np.ndarray]:
    """Every ok mask of the store's latest version, by frame (one video per store)."""
    import storage

    store = storage.open_store(store_uri)
    labels = store.labels()
    masks = {}
    for video_id, frame_index, status in zip(
        *(labels[name].to_pylist() for name in ("video_id", "frame_index", "status"))
    ):
        if status == "ok":
            data = store.read_mask(video_id, store.latest_version(), frame_index)
            masks[frame_index] = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    return masks


def store_bytes(store_uri: str) -> dict:
    import storage

    store = storage.open_store(store_uri)
    files = store.backend.list_files()
    frames = sum(entry.size for entry in files if entry.path.startswith("frames/"))
    labels = sum(entry.size for entry in files if entry.path.startswith(("labels/", "models/")))
    return {"frame_bytes": frames, "label_bytes": labels, "total_bytes": sum(entry.size for entry in files)}


def peak_rss_bytes() -> int:
    """This process's peak RSS: Linux's VmHWM, which starts afresh at exec (getrusage's
    ru_maxrss carries the parent's peak into a child started by fork + exec)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux reports KiB


def cpu_seconds() -> float:
    """User + system CPU seconds of this process so far, all its threads together."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


class FolderPeak:
    """Largest total size a folder reached while this context ran (polled every 0.5 s)."""

    def __init__(self, folder: Path) -> None:
        self.folder, self.peak = folder, 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _size(self) -> int:
        total = 0
        for directory, _, names in os.walk(self.folder):
            for name in names:
                try:
                    total += os.lstat(os.path.join(directory, name)).st_size
                except OSError:
                    pass
        return total

    def _run(self) -> None:
        while not self.stop.wait(0.5):
            self.peak = max(self.peak, self._size())

    def __enter__(self) -> FolderPeak:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join()


class Timer:
    def __enter__(self) -> Timer:
        self.started = time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.seconds = time.perf_counter() - self.started
