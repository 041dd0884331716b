"""Labeling speed: seconds per frame per stage, factory overhead vs bare pycolmap, mapper choice.

Side by side in one run on the same frames:
- factory: `ghost_tasks.pipeline.label_video` (ingest into a store, keyframes, SfM, height,
  masks, QC, shard writes, commit) with a fixed camera model, so it does the same SfM work as
- bare: the same pycolmap calls (extract_features, match_sequential, incremental_mapping)
  with the same options on the same PNG frames, nothing else;
- global: the chunk labeled with the GLOMAP mapper instead of the incremental one.
Prints a table and writes benchmarks/results/label_speed.json.

    .venv/bin/python benchmarks/label_speed.py [--kitti-frames 150] [--synth-frames 160]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ghost_tasks.config import FramesConfig, LabelConfig, SfmConfig  # noqa: E402
from ghost_tasks.frames import Chunk  # noqa: E402
from ghost_tasks.labeling import label_chunk  # noqa: E402
from ghost_tasks.pipeline import ingest_video, label_video_chunk, commit_video_labels  # noqa: E402

KITTI = ROOT.parent / "shared" / "data" / "kitti_odometry_03" / "image_0"
RESULTS = ROOT / "benchmarks" / "results"


def bare_pycolmap(image_dir: Path, work: Path, config: SfmConfig) -> float:
    """The paper's three COLMAP calls with the factory's options, timed."""
    import pycolmap

    names = sorted(path.name for path in image_dir.glob("*.png"))
    database = work / "bare.db"
    started = time.perf_counter()
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = config.camera_model
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = config.max_num_features
    extraction.num_threads = config.num_threads
    pycolmap.extract_features(database, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=extraction, device=pycolmap.Device.cpu)
    matching = pycolmap.FeatureMatchingOptions()
    matching.sift.max_ratio = config.max_ratio
    matching.num_threads = config.num_threads
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = config.overlap
    pairing.quadratic_overlap = config.quadratic_overlap
    verification = pycolmap.TwoViewGeometryOptions()
    verification.min_num_inliers = config.min_num_inliers
    verification.ransac.random_seed = config.random_seed
    pycolmap.match_sequential(database, matching_options=matching, pairing_options=pairing,
                              verification_options=verification, device=pycolmap.Device.cpu)
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = config.num_threads
    options.random_seed = config.random_seed
    options.min_model_size = config.min_model_frames
    (work / "bare_sparse").mkdir()
    pycolmap.incremental_mapping(database, image_dir, work / "bare_sparse", options)
    return time.perf_counter() - started


def factory(source: str, work: Path, config: LabelConfig) -> dict:
    store = str(work / "store")
    started = time.perf_counter()
    ingest = ingest_video(source, store, config.frames)
    ingest_seconds = time.perf_counter() - started
    outcomes = [label_video_chunk(store, ingest.video_id, chunk, ingest.num_frames, config) for chunk in ingest.chunks]
    commit_video_labels(store, ingest, config, outcomes)
    total = time.perf_counter() - started
    stages: dict[str, float] = {"ingest": ingest_seconds}
    for outcome in outcomes:
        for stage, seconds in outcome.stage_seconds.items():
            stages[stage] = stages.get(stage, 0.0) + seconds
    return {"total_s": total, "frames": ingest.num_frames, "stages_s": stages,
            "counts": {k: v for o in outcomes for k, v in o.counts.items()}}


def frames_folder(source: str, work: Path, frame_limit: int) -> Path:
    """The factory's own sampled frames, as PNG files for the bare run."""
    from storage import open_store

    store = open_store(str(work / "store"))
    (video_id,) = store.videos()
    folder = work / "frames"
    store.materialize_frames(video_id, 0, frame_limit, folder)
    return folder


def measure(name: str, source: str, frames_config: FramesConfig, frame_limit: int) -> dict:
    sfm = SfmConfig(camera_model="SIMPLE_RADIAL")
    config = LabelConfig(frames=frames_config, sfm=sfm)
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        result = factory(source, work, config)
        folder = frames_folder(source, work, frame_limit)
        bare_seconds = bare_pycolmap(folder, work, sfm)
        frames = result["frames"]
        chunk = Chunk(0, 0, frames, frames)
        paths = sorted(folder.glob("*.png"))
        started = time.perf_counter()
        global_result = label_chunk(paths, chunk, frames, work / "global", dataclasses.replace(config, sfm=dataclasses.replace(sfm, mapper="global")))
        global_seconds = time.perf_counter() - started
        shutil.rmtree(work / "global", ignore_errors=True)
    stages = result["stages_s"]
    sfm_seconds = stages.get("sfm", 0.0)
    post = stages.get("camera height", 0.0) + stages.get("masks", 0.0)
    out = {
        "frames": frames,
        "factory_total_s": result["total_s"],
        "bare_pycolmap_s": bare_seconds,
        "factory_overhead": result["total_s"] / bare_seconds - 1.0,
        "seconds_per_frame": {stage: seconds / frames for stage, seconds in stages.items()},
        "postprocessing_share_of_sfm": post / sfm_seconds if sfm_seconds else None,
        "incremental_sfm_s": sfm_seconds,
        "global_chunk_s": global_seconds,
        "global_registered": sum(model.num_frames for model in global_result.sfm.models),
        "global_ok": sum(label.status == "ok" for label in global_result.labels),
        "incremental_ok": result["counts"].get("ok", 0),
    }
    print(f"{name:10s} frames {frames}  factory {out['factory_total_s']:.1f}s  bare {bare_seconds:.1f}s  "
          f"overhead {out['factory_overhead']:+.1%}  post/SfM {out['postprocessing_share_of_sfm']:.1%}  "
          f"global {global_seconds:.1f}s ({out['global_ok']} ok vs {out['incremental_ok']})", flush=True)
    for stage, seconds in out["seconds_per_frame"].items():
        print(f"    {stage:14s} {seconds * 1000:8.1f} ms/frame")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kitti-frames", type=int, default=150)
    parser.add_argument("--synth-frames", type=int, default=160)
    parser.add_argument("--json", type=Path, default=RESULTS / "label_speed.json")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    results = {}
    with tempfile.TemporaryDirectory() as scratch:
        from ghost_tasks.synth import SynthConfig
        from storage.synthetic import write_synthetic_clip

        clip = write_synthetic_clip(Path(scratch) / "clip", SynthConfig(frames=args.synth_frames), progress=False)
        results["synthetic"] = measure("synthetic", str(clip / "video.mp4"), FramesConfig(size=None), args.synth_frames)
        kitti = Path(scratch) / "kitti"
        kitti.mkdir()
        for path in sorted(KITTI.glob("*.png"))[: args.kitti_frames]:
            (kitti / path.name).symlink_to(path)
        results["kitti_03"] = measure("kitti_03", str(kitti), FramesConfig(size=None), args.kitti_frames)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
