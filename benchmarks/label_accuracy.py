"""Mask accuracy of the labeling pipeline against ground truth: synthetic clips and KITTI-03.

Truth masks are drawn from true poses with the true height by `ghost_tasks.synth.truth_masks`
(each future centre dropped along its own down axis), through the same ribbon code as the
labels, so the IoU measures poses, camera model and height, not drawing.
Prints a table and writes benchmarks/results/label_accuracy.json.

    .venv/bin/python benchmarks/label_accuracy.py                 # everything
    .venv/bin/python benchmarks/label_accuracy.py --only kitti    # KITTI-03, both modes
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import logging
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ghost_tasks import geometry  # noqa: E402
from ghost_tasks.camera import Camera  # noqa: E402
from ghost_tasks.config import LabelConfig, QcConfig, SfmConfig  # noqa: E402
from ghost_tasks.frames import Chunk  # noqa: E402
from ghost_tasks.labeling import ChunkLabels, label_chunk  # noqa: E402
from ghost_tasks.synth import truth_masks  # noqa: E402

KITTI = ROOT.parent / "shared" / "data" / "kitti_odometry_03"
KITTI_HEIGHT = 1.65  # metres, KITTI's published camera mounting height
RESULTS = ROOT / "benchmarks" / "results"

# Synthetic clips: different heights, fields of view, a turn and a stop.
SYNTH_CLIPS = {
    "low_wide_left": dict(camera_height=1.0, fov_deg=100.0, turn="left", frames=200),
    "mid_right_stop": dict(camera_height=1.5, fov_deg=90.0, turn="right", frames=200, stop_frames=25),
    "high_narrow_s": dict(camera_height=2.2, fov_deg=70.0, turn="s", frames=200),
}


def kitti_poses(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """World->camera rotations and translations from KITTI camera->world 3x4 rows."""
    rows = np.loadtxt(path).reshape(-1, 3, 4)
    rotations = np.transpose(rows[:, :, :3], (0, 2, 1))
    translations = -np.einsum("nij,nj->ni", rotations, rows[:, :, 3])
    return rotations, translations


def score(
    result: ChunkLabels, rotations, translations, camera: Camera, camera_height: float, horizon: int
) -> dict:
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


def run_folder(image_dir: Path, frame_count: int, config: LabelConfig) -> tuple[ChunkLabels, float]:
    paths = sorted(image_dir.glob("*.png"))[:frame_count]
    chunk = Chunk(0, 0, 0, len(paths), len(paths))
    with tempfile.TemporaryDirectory() as work:
        started = time.perf_counter()
        result = label_chunk(paths, chunk, len(paths), Path(work), config)
        return result, time.perf_counter() - started


def bench_kitti(frame_count: int, modes: list[str], sfm_overrides: dict) -> dict:
    rotations, translations = kitti_poses(KITTI / "poses_gt.txt")
    first = cv2.imread(str(KITTI / "image_0" / "000000.png"))
    camera = Camera("PINHOLE", first.shape[1], first.shape[0], (721.5377, 721.5377, 609.5593, 172.854))
    out = {}
    for mode in modes:
        sfm = SfmConfig(**sfm_overrides)
        if mode == "with_K":
            sfm = dataclasses.replace(sfm, camera_model="PINHOLE", intrinsics=camera.params)
        config = LabelConfig(sfm=sfm)
        result, seconds = run_folder(KITTI / "image_0", frame_count, config)
        out[mode] = score(result, rotations, translations, camera, KITTI_HEIGHT, config.horizon_frames)
        out[mode]["seconds"] = seconds
        print(
            f"KITTI-03 {mode:13s} IoU {out[mode]['mean_iou']:.3f} (p10 {out[mode]['p10_iou']:.3f}) "
            f"yield {out[mode]['yield']:.1%} (visible path {out[mode]['yield_visible']:.1%}) height err "
            f"{out[mode]['height_relative_error']} "
            f"model {out[mode]['camera_model']} {seconds:.0f}s",
            flush=True,
        )
    return out


@dataclasses.dataclass(frozen=True)
class CaseWithTruth:
    """A clip as image files (what `ghost label` sees) with its true poses, camera and height."""

    frames_dir: Path
    frame_count: int
    rotations: np.ndarray  # (N, 3, 3) true world -> camera
    translations: np.ndarray  # (N, 3)
    camera: Camera  # true intrinsics
    camera_height: float  # true height, metres


def synthetic_case(scratch: Path, synth_config) -> CaseWithTruth:
    """Render `synth_config` (a SynthConfig) under `scratch` and decode its video to PNG frames.

    Frames come from the mp4, not the renderer, so the labels see the codec's artefacts."""
    from ghost_tasks.synth import write_synthetic_clip

    clip_dir = write_synthetic_clip(scratch / "clip", synth_config, progress=False)
    truth = json.loads((clip_dir / "truth.json").read_text())
    rotations, translations = kitti_poses(clip_dir / "poses.txt")
    camera = Camera(
        truth["camera"]["model"], truth["width"], truth["height"], tuple(truth["camera"]["params"])
    )
    frames_dir = scratch / "frames"
    frames_dir.mkdir()
    capture = cv2.VideoCapture(str(clip_dir / "video.mp4"))
    index = 0
    while True:
        ok, image = capture.read()
        if not ok:
            break
        cv2.imwrite(str(frames_dir / f"{index:06d}.png"), image)
        index += 1
    return CaseWithTruth(frames_dir, index, rotations, translations, camera, float(truth["camera_height"]))


def bench_synthetic(sfm_overrides: dict, size: str, clips: list[str]) -> dict:
    from ghost_tasks.synth import SynthConfig

    out = {}
    width, height = (int(value) for value in size.split("x"))
    for name in clips:
        settings = SYNTH_CLIPS[name]
        with tempfile.TemporaryDirectory() as scratch:
            case = synthetic_case(Path(scratch), SynthConfig(width=width, height=height, **settings))
            config = LabelConfig(sfm=SfmConfig(**sfm_overrides))
            result, seconds = run_folder(case.frames_dir, case.frame_count, config)
            out[name] = score(
                result,
                case.rotations,
                case.translations,
                case.camera,
                case.camera_height,
                config.horizon_frames,
            )
            out[name]["seconds"] = seconds
            print(
                f"synthetic {name:16s} IoU {out[name]['mean_iou']:.3f} (p10 {out[name]['p10_iou']:.3f}) "
                f"yield {out[name]['yield']:.1%} (visible path {out[name]['yield_visible']:.1%}) height "
                f"err {out[name]['height_relative_error']} {seconds:.0f}s",
                flush=True,
            )
    return out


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=["kitti", "synthetic"], default=None)
    parser.add_argument("--kitti-frames", type=int, default=300)
    parser.add_argument("--modes", default="uncalibrated,with_K")
    parser.add_argument("--camera-model", default="auto")
    parser.add_argument("--mapper", default="incremental")
    parser.add_argument("--synth-size", default="640x360")
    parser.add_argument("--clips", default=",".join(SYNTH_CLIPS), help="synthetic clips to run")
    add_sfm_argument(parser)
    parser.add_argument("--json", type=Path, default=RESULTS / "label_accuracy.json")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    overrides = {"camera_model": args.camera_model, "mapper": args.mapper} | sfm_overrides(args)
    results: dict = {"settings": vars(args) | {"json": str(args.json)}}
    if args.only in (None, "synthetic"):
        results["synthetic"] = bench_synthetic(overrides, args.synth_size, args.clips.split(","))
    if args.only in (None, "kitti"):
        results["kitti_03"] = bench_kitti(args.kitti_frames, args.modes.split(","), overrides)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=2, default=str))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
