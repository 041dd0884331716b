"""Shared by the labeling benchmarks: clips with truth, KITTI-03 truth, and scores read from a store.

Scores are computed on what `ghost label` committed (the store's masks), so every benchmark
measures the product path: ingest, work units, SfM, height, masks, QC and storage.
"""

from __future__ import annotations

import hashlib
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

KITTI = ROOT.parent / "shared" / "data" / "kitti_odometry_03"
UDACITY = ROOT.parent / "shared" / "data" / "udacity_dashcam" / "solidWhiteRight.mp4"
KITTI_HEIGHT = 1.65  # metres, KITTI's published camera mounting height
KITTI_K = (721.5377, 721.5377, 609.5593, 172.854)  # K.txt, rectified pinhole
RESULTS = ROOT / "benchmarks" / "results"


def synthetic_clip(out: Path, cache: Path | None = None, **settings) -> Path:
    """A rendered clip folder (video.mp4, masks/<frame>.png truth); see `ghost synth`.

    With `cache`, the clip is kept there under its settings and reused (a 1200-frame clip takes
    minutes to render); it is renamed into place only once whole."""
    from ghost_tasks.synth import SynthConfig, write_synthetic_clip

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


def kitti_folder(out: Path, frames: int) -> Path:
    """The first `frames` KITTI-03 images, linked (the data stays in ../shared)."""
    out.mkdir(parents=True, exist_ok=True)
    for path in sorted((KITTI / "image_0").glob("*.png"))[:frames]:
        (out / path.name).symlink_to(path)
    return out


def kitti_truth(frames: int, horizon: int = 50) -> dict[int, np.ndarray]:
    """Truth masks from the GT poses and the 1.65 m height, through the labels' ribbon code."""
    from ghost_tasks.synth import truth_masks

    rotations, translations = kitti_poses(KITTI / "poses_gt.txt")
    first = cv2.imread(str(KITTI / "image_0" / "000000.png"))
    camera = Camera("PINHOLE", first.shape[1], first.shape[0], KITTI_K)
    return dict(truth_masks(rotations[:frames], translations[:frames], camera, KITTI_HEIGHT, horizon))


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
            ious[frame_index] = geometry.mask_iou(mask, truth[frame_index])
    values = np.array(list(ious.values())) if ious else np.zeros(0)
    frames = labels["frame_index"].to_pylist()
    result = {
        "mean_iou": float(values.mean()) if values.size else 0.0,
        "p10_iou": float(np.percentile(values, 10)) if values.size else 0.0,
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
