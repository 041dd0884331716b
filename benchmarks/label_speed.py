"""Labeling speed: `ghost label` against the bare paper recipe on the same frames, side by side.

- factory: `ghost_tasks.pipeline.label_video` with the defaults a user gets (camera model
  `auto`, JPEG frames, work units): decode, ingest into a store, keyframes, SfM, camera
  height, masks, QC, shard writes, commit;
- bare: what a user would run instead, the paper's recipe in pycolmap with COLMAP's defaults
  and the paper's three settings (1000 SIFT features, ratio 0.7, 30 inliers), SIMPLE_RADIAL,
  no calibration passes: extract_features + match_sequential + incremental_mapping on the
  same decoded frames as PNG files (their decoding is not timed: the baseline's favour).
Both on the CPU, same thread count, registered frames recorded on both sides; the factory's
mask IoU against the clip's truth. Prints a table, writes benchmarks/results/label_speed.json.

    .venv/bin/python benchmarks/label_speed.py [--synth-frames 150] [--kitti-frames 0] [--threads 2] \\
        [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks.common

from benchmarks.common import (
    Timer,
    add_json_argument,
    clip_truth,
    frames_folder,
    kitti_folder,
    kitti_truth,
    store_scores,
    synthetic_clip,
    write_json,
)
from ghost_tasks.config import LabelConfig, SfmConfig, parse_size
from ghost_tasks.pipeline import label_video


def bare_recipe(image_dir: Path, work: Path, threads: int) -> dict:
    """The paper's three COLMAP calls, COLMAP defaults otherwise (a deliberate copy of the recipe)."""
    import pycolmap

    paper = SfmConfig()
    pycolmap.logging.minloglevel = 2  # as quiet as the factory: logging to a file costs time too
    names = sorted(path.name for path in image_dir.iterdir())
    database = work / "bare.db"
    stages = {}
    with Timer() as timer:
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = "SIMPLE_RADIAL"
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.sift.max_num_features = paper.max_num_features
        extraction.num_threads = threads
        pycolmap.extract_features(
            database,
            image_dir,
            image_names=names,
            camera_mode=pycolmap.CameraMode.SINGLE,
            reader_options=reader,
            extraction_options=extraction,
            device=pycolmap.Device.cpu,
        )
    stages["extract"] = timer.seconds
    with Timer() as timer:
        matching = pycolmap.FeatureMatchingOptions()
        matching.sift.max_ratio = paper.max_ratio
        matching.num_threads = threads
        verification = pycolmap.TwoViewGeometryOptions()
        verification.min_num_inliers = paper.min_num_inliers
        pycolmap.match_sequential(
            database, matching_options=matching, verification_options=verification, device=pycolmap.Device.cpu
        )
    stages["match"] = timer.seconds
    with Timer() as timer:
        options = pycolmap.IncrementalPipelineOptions()
        options.num_threads = threads
        (work / "bare_sparse").mkdir()
        reconstructions = pycolmap.incremental_mapping(database, image_dir, work / "bare_sparse", options)
    stages["map"] = timer.seconds
    registered = max((rec.num_reg_images() for rec in reconstructions.values()), default=0)
    return {
        "seconds": sum(stages.values()),
        "stages_s": stages,
        "registered_largest_model": registered,
        "models": sorted((rec.num_reg_images() for rec in reconstructions.values()), reverse=True),
    }


def measure(name: str, source: str, truth: dict, threads: int, repeats: int) -> dict:
    """`repeats` pairs, factory then bare, on the same frames: COLMAP's multi-threaded mapping
    varies run to run (the bare mapping took 29-181 s on one clip), so one pair decides little."""
    base = LabelConfig()
    config = dataclasses.replace(
        base,
        frames=dataclasses.replace(base.frames, size=None),
        sfm=dataclasses.replace(base.sfm, num_threads=threads, device="cpu"),
    )
    factories, bares = [], []
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        images = work / "png"  # the frames as a user would hand them to COLMAP: every one, lossless
        frames_folder(source, images)
        for repeat in range(repeats):
            store = str(work / f"store{repeat}")
            with Timer() as timer:
                summary = label_video(source, store, config)
            factory = {
                "seconds": timer.seconds,
                "frames": summary.frames,
                "counts": summary.counts,
                "camera_models": summary.notes[-1:] if summary.notes else [],
                "models": summary.models,
            }
            factory |= store_scores(store, truth)
            bare_work = work / f"bare{repeat}"
            bare_work.mkdir()
            bare = bare_recipe(images, bare_work, threads)
            print(
                f"{name:10s} frames {factory['frames']} pair {repeat + 1}/{repeats}: ghost label "
                f"{factory['seconds']:.1f}s, bare recipe {bare['seconds']:.1f}s -> "
                f"{factory['seconds'] / bare['seconds']:.2f}x; registered: bare "
                f"{bare['registered_largest_model']} (largest model); ghost ok "
                f"{factory['counts'].get('ok', 0)}, IoU {factory['mean_iou']:.3f} (p10 "
                f"{factory['p10_iou']:.3f})",
                flush=True,
            )
            print(
                "    bare stages: "
                + ", ".join(f"{key} {value:.1f}s" for key, value in bare["stages_s"].items())
            )
            factories.append(factory)
            bares.append(bare)
    factory_s = float(np.median([run["seconds"] for run in factories]))
    bare_s = float(np.median([run["seconds"] for run in bares]))
    print(
        f"{name:10s} median of {repeats}: ghost label {factory_s:.1f}s, bare {bare_s:.1f}s "
        f"-> {factory_s / bare_s:.2f}x"
    )
    return {
        "factory_runs": factories,
        "bare_runs": bares,
        "ratio": factory_s / bare_s,
        "ratios_per_pair": [f["seconds"] / b["seconds"] for f, b in zip(factories, bares)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--synth-frames", type=int, default=150)
    parser.add_argument(
        "--synth-size", default=None, help="rendered clip WxH (default: ghost synth's; labeled at native)"
    )
    parser.add_argument(
        "--kitti-frames", type=int, default=0, help="also KITTI-03's first N frames (0: skip)"
    )
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=1, help="factory/bare pairs; the ratio of medians")
    add_json_argument(parser, __file__)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    results = {"settings": {key: str(value) for key, value in vars(args).items()}}
    with tempfile.TemporaryDirectory() as scratch:
        if args.synth_frames:
            size = parse_size(args.synth_size) if args.synth_size else None
            shape = dict(zip(("width", "height"), size)) if size else {}
            clip = synthetic_clip(Path(scratch) / "clip", frames=args.synth_frames, **shape)
            results["synthetic"] = measure(
                "synthetic", str(clip / "video.mp4"), clip_truth(clip), args.threads, args.repeats
            )
        if args.kitti_frames:
            folder = kitti_folder(Path(scratch) / "kitti", args.kitti_frames)
            results["kitti_03"] = measure(
                "kitti_03", str(folder), kitti_truth(args.kitti_frames), args.threads, args.repeats
            )
    write_json(args.json, results)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
