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
import dataclasses
import logging
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks.common

from benchmarks.common import (
    KITTI,
    KITTI_HEIGHT,
    add_json_argument,
    add_sfm_argument,
    kitti_camera,
    kitti_poses,
    label_folder,
    sfm_overrides,
    synthetic_case,
    unit_scores,
    write_json,
)
from ghost_tasks.config import LabelConfig, SfmConfig

# Synthetic clips: different heights, fields of view, a turn and a stop.
SYNTH_CLIPS = {
    "low_wide_left": dict(camera_height=1.0, fov_deg=100.0, turn="left", frames=200),
    "mid_right_stop": dict(camera_height=1.5, fov_deg=90.0, turn="right", frames=200, stop_frames=25),
    "high_narrow_s": dict(camera_height=2.2, fov_deg=70.0, turn="s", frames=200),
}


def bench_kitti(frame_count: int, modes: list[str], sfm_overrides: dict) -> dict:
    rotations, translations = kitti_poses(KITTI / "poses_gt.txt")
    camera = kitti_camera()
    out = {}
    for mode in modes:
        sfm = SfmConfig(**sfm_overrides)
        if mode == "with_K":
            sfm = dataclasses.replace(sfm, camera_model="PINHOLE", intrinsics=camera.params)
        config = LabelConfig(sfm=sfm)
        result, seconds = label_folder(KITTI / "image_0", frame_count, config)
        out[mode] = unit_scores(result, rotations, translations, camera, KITTI_HEIGHT, config.horizon_frames)
        out[mode]["seconds"] = seconds
        print(
            f"KITTI-03 {mode:13s} IoU {out[mode]['mean_iou']:.3f} (p10 {out[mode]['p10_iou']:.3f}) "
            f"yield {out[mode]['yield']:.1%} (visible path {out[mode]['yield_visible']:.1%}) height err "
            f"{out[mode]['height_relative_error']} "
            f"model {out[mode]['camera_model']} {seconds:.0f}s",
            flush=True,
        )
    return out


def bench_synthetic(sfm_overrides: dict, size: str, clips: list[str]) -> dict:
    out = {}
    width, height = (int(value) for value in size.split("x"))
    for name in clips:
        settings = SYNTH_CLIPS[name]
        with tempfile.TemporaryDirectory() as scratch:
            case = synthetic_case(Path(scratch), width=width, height=height, **settings)
            config = LabelConfig(sfm=SfmConfig(**sfm_overrides))
            result, seconds = label_folder(case.frames_dir, case.frame_count, config)
            out[name] = unit_scores(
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
    add_json_argument(parser, __file__)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    overrides = {"camera_model": args.camera_model, "mapper": args.mapper} | sfm_overrides(args)
    results: dict = {"settings": vars(args) | {"json": str(args.json)}}
    if args.only in (None, "synthetic"):
        results["synthetic"] = bench_synthetic(overrides, args.synth_size, args.clips.split(","))
    if args.only in (None, "kitti"):
        results["kitti_03"] = bench_kitti(args.kitti_frames, args.modes.split(","), overrides)
    write_json(args.json, results)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
