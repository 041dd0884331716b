"""Labeling speed: `ghost label` against the bare paper recipe on the same frames, side by side.

- factory: `ghost label`'s path (ingest, work units, commit) with the defaults a user gets
  (camera model `auto`, JPEG frames, work units), on a clip rendered at `ghost label`'s default
  size (1280x720): decode, ingest into a store, keyframes, SfM, camera height, masks, QC, shard
  writes, commit; wall seconds per stage (SfM's extract, match, map, register apart) and CPU
  seconds per frame; each `--variant` (a lever: the release with some fields changed) likewise,
  with a digest of its labels (equal digests, equal labels);
- bare: what a user would run instead, the paper's recipe in pycolmap with COLMAP's defaults
  and the paper's three settings (1000 SIFT features, ratio 0.7, 30 inliers), SIMPLE_RADIAL,
  no calibration passes: extract_features + match_sequential + incremental_mapping on the
  same decoded frames as PNG files (their decoding is not timed: the baseline's favour).
Both on the CPU (`--device cuda`: both on the GPU, or a one-line refusal where pycolmap has no
CUDA), same thread count, registered frames recorded on both sides; the factory's mask IoU against
the clip's truth. Prints a table, writes benchmarks/results/label_speed.json.

    .venv/bin/python benchmarks/label_speed.py [--synth-frames 150] [--synth-size 1280x720] \\
        [--kitti-frames 0] [--threads 2] [--repeats 3] [--device cpu|cuda] [--skip-bare] \\
        [--variant NAME:sfm.FIELD=VALUE,...]   # a lever, beside the release (repeatable)
"""

from __future__ import annotations

import argparse
import ast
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
    cpu_seconds,
    frames_folder,
    kitti_folder,
    kitti_truth,
    label_with_stages,
    stage_digests,
    store_scores,
    synthetic_clip,
    write_json,
)
from ghost_tasks.config import LabelConfig, SfmConfig, format_size, parse_size


def bare_recipe(image_dir: Path, work: Path, threads: int, device: str = "cpu") -> dict:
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
            device=getattr(pycolmap.Device, device),
        )
    stages["extract"] = timer.seconds
    with Timer() as timer:
        matching = pycolmap.FeatureMatchingOptions()
        matching.sift.max_ratio = paper.max_ratio
        matching.num_threads = threads
        verification = pycolmap.TwoViewGeometryOptions()
        verification.min_num_inliers = paper.min_num_inliers
        pycolmap.match_sequential(
            database,
            matching_options=matching,
            verification_options=verification,
            device=getattr(pycolmap.Device, device),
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


def cuda_available() -> bool:
    import pycolmap

    return bool(pycolmap.has_cuda)


def parse_variant(text: str) -> tuple[str, dict]:
    """`name:section.field=value,...` -> (name, {section: {field: value}}); `release` has none.

    A lever is a change of the release's config measured on the same frames, never an edit."""
    name, _, assignments = text.partition(":")
    overrides: dict[str, dict] = {}
    for item in filter(None, assignments.split(",")):
        key, _, value = item.partition("=")
        section, _, name_of_field = key.partition(".")
        overrides.setdefault(section, {})[name_of_field] = ast.literal_eval(value)
    return name, overrides


def variant_config(overrides: dict, threads: int, device: str = "cpu") -> LabelConfig:
    """The release's config at the frames' own size (the clip is rendered at the size under test),
    on `device` with `threads`, with a variant's overrides on top."""
    base = LabelConfig()
    sections = {
        "frames": dataclasses.replace(base.frames, size=None),
        "sfm": dataclasses.replace(base.sfm, num_threads=threads, device=device),
    }
    for section, values in overrides.items():
        current = sections.get(section, getattr(base, section))
        sections[section] = dataclasses.replace(current, **values)
    return dataclasses.replace(base, **sections)


def label_timed(source: str, store: str, config: LabelConfig) -> dict:
    """`ghost label`'s path with wall seconds per stage, CPU seconds and the stored labels' digest."""
    cpu_before = cpu_seconds()
    with Timer() as total:
        run = label_with_stages(source, store, config)
    summary = run["summary"]
    frames = max(summary.frames, 1)
    digests = stage_digests(store)
    return {
        "seconds": total.seconds,
        "seconds_per_frame": total.seconds / frames,
        "cpu_seconds_per_frame": (cpu_seconds() - cpu_before) / frames,
        "stages_s": run["stages_s"],
        "frames": summary.frames,
        "counts": summary.counts,
        "camera_models": summary.notes[-1:] if summary.notes else [],
        "models": summary.models,
        "digests": digests,  # per stored stage, as label_stability compares them
        "label_digest": digests["labels"],  # statuses and masks: equal digests, equal labels
    }


def measure(
    name: str,
    source: str,
    truth: dict,
    threads: int,
    repeats: int,
    variants: list[str],
    bare: bool = True,
    device: str = "cpu",
) -> dict:
    """Each variant, then the bare recipe, `repeats` times on the same frames: COLMAP's
    multi-threaded mapping varies run to run (the bare mapping took 29-181 s on one clip), so one
    pair decides little; each variant's ratio is to the median bare run of the same process."""
    factories: dict[str, list[dict]] = {variant: [] for variant in variants}
    bares = []
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        images = work / "png"  # the frames as a user would hand them to COLMAP: every one, lossless
        frames_folder(source, images)
        for repeat in range(repeats):
            for variant in variants:
                label, overrides = parse_variant(variant)
                store = str(work / f"store-{variants.index(variant)}-{repeat}")
                factory = label_timed(source, store, variant_config(overrides, threads, device))
                factory |= store_scores(store, truth)
                factories[variant].append(factory)
                print(
                    f"{name:10s} {label:24s} run {repeat + 1}/{repeats}: {factory['seconds']:.1f}s "
                    f"({factory['seconds_per_frame']:.3f} s/frame, "
                    f"CPU {factory['cpu_seconds_per_frame']:.3f}); "
                    f"ok {factory['counts'].get('ok', 0)}, IoU {factory['mean_iou']:.3f} "
                    f"(p10 {factory['p10_iou']:.3f}); labels {factory['label_digest']}",
                    flush=True,
                )
                print(
                    "    stages: "
                    + ", ".join(f"{key} {value:.1f}s" for key, value in factory["stages_s"].items())
                )
            if not bare:
                continue
            bare_work = work / f"bare{repeat}"
            bare_work.mkdir()
            bare_run = bare_recipe(images, bare_work, threads, device)
            bares.append(bare_run)
            print(
                f"{name:10s} {'bare recipe':24s} run {repeat + 1}/{repeats}: {bare_run['seconds']:.1f}s; "
                f"registered {bare_run['registered_largest_model']} (largest model); stages: "
                + ", ".join(f"{key} {value:.1f}s" for key, value in bare_run["stages_s"].items()),
                flush=True,
            )
    bare_s = float(np.median([run["seconds"] for run in bares])) if bares else float("nan")
    results = {"bare_runs": bares, "bare_median_s": bare_s, "variants": {}}
    for variant, runs in factories.items():
        factory_s = float(np.median([run["seconds"] for run in runs]))
        label, overrides = parse_variant(variant)
        results["variants"][label] = {
            "overrides": overrides,
            "runs": runs,
            "median_s": factory_s,
            "median_s_per_frame": factory_s / max(runs[0]["frames"], 1),
            "ratio": factory_s / bare_s,
            "labels_differ_from_first": sum(run["label_digest"] != runs[0]["label_digest"] for run in runs),
        }
        print(
            f"{name:10s} {label:24s} median of {repeats}: {factory_s:.1f}s "
            f"({factory_s / max(runs[0]['frames'], 1):.3f} s/frame), bare {bare_s:.1f}s "
            f"-> {factory_s / bare_s:.2f}x"
        )
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--synth-frames", type=int, default=150)
    parser.add_argument(
        "--synth-size",
        default=format_size(LabelConfig().frames.size),
        help="rendered clip WxH, labeled at that size (default: ghost label's, %(default)s)",
    )
    parser.add_argument(
        "--kitti-frames", type=int, default=0, help="also KITTI-03's first N frames (0: skip)"
    )
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--device",
        choices=("cpu", "cuda"),
        default="cpu",
        help="where SIFT extraction and matching run, on both sides (cuda: pycolmap-cuda12, ghost[cuda])",
    )
    parser.add_argument("--repeats", type=int, default=1, help="runs of each side; the ratio of medians")
    parser.add_argument(
        "--variant",
        action="append",
        default=None,
        metavar="NAME:SECTION.FIELD=VALUE,...",
        help="a lever: the release's config with these fields changed (repeatable; default: release)",
    )
    parser.add_argument("--skip-bare", action="store_true", help="levers only: no bare recipe run")
    parser.add_argument("--clips", type=Path, default=None, help="keep rendered clips here and reuse them")
    add_json_argument(parser, __file__)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    if args.device == "cuda" and not cuda_available():
        parser.exit(
            1,
            "label_speed: --device cuda, but this pycolmap has no CUDA (no GPU build installed: "
            "pip install 'ghost[cuda]' on a machine with a GPU); nothing was measured\n",
        )
    variants = args.variant or ["release"]
    results = {"settings": {key: str(value) for key, value in vars(args).items()}}
    with tempfile.TemporaryDirectory() as scratch:
        if args.synth_frames:
            size = parse_size(args.synth_size)
            shape = dict(zip(("width", "height"), size)) if size else {}
            clip = synthetic_clip(Path(scratch) / "clip", args.clips, frames=args.synth_frames, **shape)
            results["synthetic"] = measure(
                "synthetic",
                str(clip / "video.mp4"),
                clip_truth(clip),
                args.threads,
                args.repeats,
                variants,
                not args.skip_bare,
                args.device,
            )
        if args.kitti_frames:
            folder = kitti_folder(Path(scratch) / "kitti", args.kitti_frames)
            results["kitti_03"] = measure(
                "kitti_03",
                str(folder),
                kitti_truth(args.kitti_frames),
                args.threads,
                args.repeats,
                variants,
                not args.skip_bare,
                args.device,
            )
    write_json(args.json, results)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
