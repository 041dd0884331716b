"""The one module the benchmarks share: where the data lies, clips and KITTI-03 with their truth,
labels scored against it (in memory or read from a store), and the results files.

Scores of `store_*` are computed on what `ghost label` committed (the store's masks), so a
benchmark using them measures the product path: ingest, work units, SfM, height, masks, QC and
storage; `label_folder` + `unit_scores` label one work unit in memory (the sweeps' diagnoses).

Every benchmark imports it the same way, which works both as `python benchmarks/x.py` and as
`import benchmarks.x`: the checkout first on sys.path, then `from benchmarks.common import ...`.
Importing this module has no side effects: it leaves sys.path alone and imports only numpy and
OpenCV up front (the pipeline's modules are imported by the functions that use them), so tests
take the shared-data paths from here (`from benchmarks.common import SHARED`).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import hashlib
import json
import os
import resource
import shlex
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from ghost_tasks.camera import Camera
    from ghost_tasks.config import LabelConfig
    from ghost_tasks.labeling import UnitLabels

ROOT = Path(__file__).resolve().parents[1]
# The data the benchmarks and the real-footage tests read: $GHOST_SHARED_DATA, else ../shared/data
# beside the checkout (where CI lays it).
SHARED = Path(os.environ.get("GHOST_SHARED_DATA") or ROOT.parent / "shared" / "data").expanduser().absolute()
KITTI = SHARED / "kitti_odometry_03"  # frames 0-299: the tuning stretch every default was chosen on
KITTI_REST = SHARED / "kitti_odometry_03_300_800"  # frames 300-800: never tuned on
KITTI_FORWARD = SHARED / "kitti_forward_straight"  # 51 frames of pure forward motion (never tuned on)
UDACITY = SHARED / "udacity_dashcam" / "solidWhiteRight.mp4"  # real dashcam, lane truth (tuning)
INTERSTATE = SHARED / "dashcam_interstate" / "driving.mp4"  # real dashcam, lane truth (never tuned on)
LANES = ROOT / "tests" / "data" / "lanes"  # the ego-lane truth drawn on the two dashcam clips
KITTI_HEIGHT = 1.65  # metres, KITTI's published camera mounting height
KITTI_K = (721.5377, 721.5377, 609.5593, 172.854)  # K.txt, rectified pinhole
RESULTS = ROOT / "benchmarks" / "results"  # <benchmark>.json: the figures docs/results.md shows

# The middle clip; every sweep clip changes one of these (the hard case three).
MIDDLE = dict(fov_deg=90.0, camera_height=1.5, speed=8.0, distortion=0.0, turn="left", stop_frames=0)
# Barrel is k < 0 (x_d = x (1 + k r^2) pulls the corners in). At FOV 90 on 16:9 the corner sits
# at r = 1.15; SIMPLE_RADIAL folds at r = 1 / sqrt(-3k), so k = -0.1 (13 % at the corner, the
# distortion folding just past it) is the strongest barrel this model can render without
# blank corners; the sweep spans pinhole (the middle clip) to this strong barrel.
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
    # The known hard case (narrow, low, slow): 150 frames, 100 of them with a future.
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
# Renders a change was designed on, so not held out: the default render 1200 frames long, four
# units, whose straight last one self-calibration leaves with no model (docs/labeling.md,
# "Correct before discarding"; the same clip as `label_scaling.py --synth-frames 1200`).
DESIGN_RENDERS = {"render_720p_1200": dict(frames=1200, width=1280, height=720)}


# -- results files and the arguments every benchmark shares -----------------------------------------


def command() -> str:
    """This process's command line as a benchmark records it: `benchmarks/x.py --flag value`,
    quoted as a shell needs it (`--clips ''`), so the results page's commands run as printed."""
    return shlex.join(sys.argv)


def write_json(path: Path, data: dict, indent: int = 2) -> None:
    """Write a results file whole or not at all (a benchmark killed mid-write keeps the last one).

    The file records the command that made it and the UTC time it was written (`command`, `date`,
    first; a value `data` already holds is kept), which docs/results.md shows beside its figures."""
    data = {"command": command(), "date": datetime.now(UTC).isoformat(timespec="seconds")} | data
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(path.suffix + ".partial")
    partial.write_text(json.dumps(data, indent=indent, default=str) + "\n")
    partial.replace(path)


def add_json_argument(parser: argparse.ArgumentParser, benchmark: str, *aliases: str) -> None:
    """`--json PATH` (and `aliases`, older names of it): the results file, by default
    benchmarks/results/<name>.json for the benchmark whose file is `benchmark` (its `__file__`)."""
    default = RESULTS / f"{Path(benchmark).stem}.json"
    parser.add_argument(
        "--json", *aliases, dest="json", type=Path, default=default, help=f"results file (default {default})"
    )


def add_sfm_argument(parser: argparse.ArgumentParser) -> None:
    """`--sfm FIELD=VALUE` (repeatable): one SfmConfig field per use, so a lever is measured, not edited."""
    parser.add_argument(
        "--sfm",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override one SfmConfig field (Python literal), e.g. relaxed_init_first=False",
    )


def sfm_overrides(args: argparse.Namespace) -> dict:
    pairs = (item.partition("=") for item in args.sfm)
    return {name: ast.literal_eval(value) for name, _, value in pairs}


# -- clips, frames and truth ---------------------------------------------------------------------------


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


def frames_folder(
    source: Path | str,
    out: Path,
    start: int = 0,
    frames: int | None = None,
    *,
    keep: Callable[[int], bool] | None = None,
    renumber: bool = False,
    suffix: str = ".png",
) -> list[Path]:
    """A video file's frames (or an image folder's images, in name order) as image files in `out`.

    Frames `start` .. `start + frames - 1` (all from `start` when `frames` is None) that
    `keep(index)` accepts are written as <index:06d><suffix>, numbered by their index in the
    source, or from 0 at `start` with `renumber`; ".png" is lossless, ".jpg" writes JPEG. The
    frames are OpenCV's decoding of the video, so they carry the codec's artefacts. Returns the
    paths written, in frame order."""
    out.mkdir(parents=True, exist_ok=True)
    stop = None if frames is None else start + frames
    written = []
    for index, image in enumerate(source_images(source)):
        if stop is not None and index >= stop:
            break
        if index < start or (keep is not None and not keep(index)):
            continue
        path = out / f"{index - start if renumber else index:06d}{suffix}"
        cv2.imwrite(str(path), image)
        written.append(path)
    return written


def source_images(source: Path | str) -> Iterator[np.ndarray]:
    """The BGR images of a video file, or of an image folder in name order."""
    if Path(source).is_dir():
        for path in sorted(Path(source).iterdir()):
            yield cv2.imread(str(path))
        return
    capture = cv2.VideoCapture(str(source))
    try:
        while True:
            ok, image = capture.read()
            if not ok:
                return
            yield image
    finally:
        capture.release()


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


def kitti_folder(out: Path, frames: int, first: int = 0, from_zero: bool = False) -> Path:
    """KITTI-03 frames first .. first + frames - 1, linked (the data stays in ../shared) under their
    own names, or `from_zero` as 000000... for `label_folder` (SfM numbers a frame by its name)."""
    out.mkdir(parents=True, exist_ok=True)
    for index, path in enumerate(kitti_images()[first : first + frames]):
        (out / (f"{index:06d}{path.suffix}" if from_zero else path.name)).symlink_to(path)
    return out


def kitti_camera() -> Camera:
    """KITTI-03's rectified pinhole camera (K.txt) at its frames' size."""
    from ghost_tasks.camera import Camera

    height, width = cv2.imread(str(kitti_images()[0])).shape[:2]
    return Camera("PINHOLE", width, height, KITTI_K)


def kitti_truth(frames: int, horizon: int = 50, first: int = 0) -> dict[int, np.ndarray]:
    """Truth masks of frames first .. first + frames - 1 (keyed from 0, as `ghost label` numbers
    them), from the GT poses and the 1.65 m height, through the labels' ribbon code."""
    from ghost_tasks.synth import truth_masks

    rotations, translations = kitti_all_poses()
    window = slice(first, first + frames)
    return dict(truth_masks(rotations[window], translations[window], kitti_camera(), KITTI_HEIGHT, horizon))


# -- one work unit labeled in memory, scored against true poses (label_accuracy, label_sweep) ----------


@dataclasses.dataclass(frozen=True)
class CaseWithTruth:
    """A clip as image files (what `ghost label` sees) with its true poses, camera and height."""

    frames_dir: Path
    frame_count: int
    rotations: np.ndarray  # (N, 3, 3) true world -> camera
    translations: np.ndarray  # (N, 3)
    camera: Camera  # true intrinsics
    camera_height: float  # true height, metres


def synthetic_case(scratch: Path, **settings) -> CaseWithTruth:
    """Render a clip (`synthetic_clip`'s settings) under `scratch` and decode its video to PNG frames.

    Frames come from the mp4, not the renderer, so the labels see the codec's artefacts."""
    from ghost_tasks.camera import Camera

    clip_dir = synthetic_clip(scratch / "clip", **settings)
    truth = json.loads((clip_dir / "truth.json").read_text())
    rotations, translations = kitti_poses(clip_dir / "poses.txt")
    camera = Camera(
        truth["camera"]["model"], truth["width"], truth["height"], tuple(truth["camera"]["params"])
    )
    frames = frames_folder(clip_dir / "video.mp4", scratch / "frames")
    return CaseWithTruth(
        scratch / "frames", len(frames), rotations, translations, camera, float(truth["camera_height"])
    )


def label_folder(image_dir: Path, frame_count: int, config: LabelConfig) -> tuple[UnitLabels, float]:
    """The first `frame_count` frames (images, by name) of a folder labeled as one work unit, and
    its seconds."""
    from ghost_tasks.frames import IMAGE_SUFFIXES, WorkUnit
    from ghost_tasks.labeling import label_unit

    paths = sorted(path for path in image_dir.iterdir() if path.suffix.lower() in IMAGE_SUFFIXES)
    paths = paths[:frame_count]
    unit = WorkUnit(0, 0, 0, len(paths), len(paths))
    with tempfile.TemporaryDirectory() as work:
        started = time.perf_counter()
        result = label_unit(paths, unit, len(paths), Path(work), config)
        return result, time.perf_counter() - started


def unit_scores(
    result: UnitLabels, rotations, translations, camera: Camera, camera_height: float, horizon: int
) -> dict:
    """A unit's labels against truth masks from the true poses, camera and height: IoU, yield,
    the height after a similarity alignment of the largest model to the true trajectory."""
    from ghost_tasks import geometry
    from ghost_tasks.config import QcConfig
    from ghost_tasks.synth import truth_masks

    labels = result.labels
    with_future = [label for label in labels if label.status != "no_future"]
    truth = dict(truth_masks(rotations, translations, camera, camera_height, horizon))
    # Frames whose true path is visible at all (a car stopping short of the visible road has none).
    visible = [
        label
        for label in with_future
        if label.frame_index in truth
        and np.count_nonzero(truth[label.frame_index])
        >= QcConfig().min_mask_fraction * truth[label.frame_index].size
    ]
    ious = [
        geometry.mask_iou(label.mask, truth[label.frame_index])
        for label in with_future
        if label.status == "ok"
    ]
    ious = np.asarray(ious)
    height_error = None
    heights_m = []
    for model in result.sfm.models:
        estimate = result.heights[model.model_id].camera_height
        if estimate is None or model.num_frames < 3:
            continue
        sfm_centers = geometry.camera_centers(model.rotations, model.translations)
        true_centers = geometry.camera_centers(
            rotations[model.frame_indices], translations[model.frame_indices]
        )
        scale, _, _ = geometry.umeyama_similarity(sfm_centers, true_centers)
        heights_m.append(scale * estimate)
    if heights_m:
        height_error = float(abs(heights_m[0] - camera_height) / camera_height)
    counts: dict[str, int] = {}
    for label in labels:
        counts[label.status] = counts.get(label.status, 0) + 1
    return {
        "mean_iou": float(ious.mean()) if ious.size else 0.0,
        "p10_iou": float(np.percentile(ious, 10)) if ious.size else 0.0,
        "yield": len(ious) / max(len(with_future), 1),
        "yield_visible": sum(label.status == "ok" for label in visible) / max(len(visible), 1),
        "frames_visible": len(visible),
        "ok_frames": int(len(ious)),
        "frames_with_future": len(with_future),
        "height_m_after_scale_alignment": heights_m,
        "height_relative_error": height_error,
        "camera_model": result.sfm.camera_model,
        "camera": dataclasses.asdict(result.sfm.models[0].camera) if result.sfm.models else None,
        "models": [model.num_frames for model in result.sfm.models],
        "counts": counts,
        "notes": list(result.sfm.notes),
    }


# -- labels read from a store ---------------------------------------------------------------------------


def store_scores(
    store_uri: str,
    truth: dict[int, np.ndarray],
    unit_starts: list[int] | None = None,
    boundary_frames: int = 10,
) -> dict:
    """Mask IoU of the store's ok labels against truth; yield over frames with truth.

    With `unit_starts`, IoU is also split into frames within `boundary_frames` of a unit
    boundary and the rest (a boundary frame should score within 0.02 of the interior)."""
    import storage
    from ghost_tasks import geometry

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


# -- labeling runs: their stage times and digests of what they stored ----------------------------------


def digest(*parts) -> str:
    sha = hashlib.sha256()
    for part in parts:
        sha.update(part if isinstance(part, bytes) else repr(part).encode())
    return sha.hexdigest()[:16]


def stage_digests(store_uri: str) -> dict:
    """One digest per stage's stored output: frames (decode, resize, JPEG), SfM models, heights,
    labels (statuses and masks)."""
    import storage

    store = storage.open_store(store_uri)
    (video_id,) = store.videos()
    version = store.latest_version()
    models = store.models(video_id, version)
    rows = store.label_rows(video_id, version)
    masks = [store.read_mask(video_id, version, frame) or b"" for frame in rows["frame_index"].to_pylist()]
    return {
        "frames": digest(*(data for _, data in store.iter_frames(video_id, 0, None))),
        "models": digest(
            *(
                f"{name}/{file}".encode() + data
                for name in sorted(models)
                for file, data in sorted(models[name].items())
            )
        ),
        "heights": digest(rows["camera_height"].to_pylist()),
        "labels": digest(rows["status"].to_pylist(), *masks),
    }


def label_with_stages(source: str, store_uri: str, config: LabelConfig, workers: int | None = None) -> dict:
    """`ghost label`'s path (ingest, units, commit) with wall seconds per stage (SfM's own apart,
    each unit's summed over the units): {"ingest", "outcomes", "summary", "stages_s"}."""
    from ghost_tasks.pipeline import commit_video_labels, ingest_video, label_units
    from ghost_tasks.settings import UNIT_WORKERS

    stages: dict[str, float] = {}
    with Timer() as timer:
        ingest = ingest_video(source, store_uri, config.frames)
    stages["ingest"] = timer.seconds
    outcomes = label_units(
        store_uri, ingest, config, workers=UNIT_WORKERS if workers is None else workers, reuse_staged=False
    )
    for outcome in outcomes:
        for stage, seconds in outcome.stage_seconds.items():
            stages[stage] = stages.get(stage, 0.0) + seconds
    with Timer() as timer:
        summary = commit_video_labels(store_uri, ingest, config, outcomes)
    stages["commit"] = timer.seconds
    return {"ingest": ingest, "outcomes": outcomes, "summary": summary, "stages_s": stages}


# -- what a run costs -----------------------------------------------------------------------------------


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
