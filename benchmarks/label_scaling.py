"""Labeling at scale: per-frame time, memory, scratch and store bytes, IoU vs clip and unit length.

Each case runs in its own process (so peak RSS is that case's) through the product path
(ingest -> `label_units`, `--workers` units at a time -> commit), with its scratch folder
watched for its peak size:
- synthetic clips of 150, 300, 600, 1200 frames (`--synth-size`, by default ghost label's
  1280x720) at the default unit length, each
  its own road (the renderer centres its turn on the clip's travel); with `--same-road` every
  shorter case is instead the longest clip cut into consecutive videos of that length, so
  both sides label the very same frames and only the video length differs;
- KITTI-03 (300 real frames, native 1242x375) at several unit lengths (`--kitti-units`),
  scored against masks from the ground-truth poses and the 1.65 m height.
Prints a table and writes benchmarks/results/label_scaling.json.

    .venv/bin/python benchmarks/label_scaling.py [--synth-frames 150,300,600,1200] [--kitti-units 100,150,300]
        [--same-road] [--clips DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks.common

from benchmarks.common import (
    UDACITY,
    FolderPeak,
    Timer,
    add_json_argument,
    clip_truth,
    cpu_seconds,
    frames_folder,
    kitti_folder,
    kitti_truth,
    label_with_stages,
    peak_rss_bytes,
    store_bytes,
    store_scores,
    synthetic_clip,
    write_json,
)
from ghost_tasks.config import LabelConfig, format_size, parse_size
from ghost_tasks.settings import UNIT_WORKERS


def run_case(case: dict) -> dict:
    """One labeling run in this process; returns its figures.

    `case`: kind ("synthetic" | "kitti"), frames, unit_frames (0: default), threads,
    image_format, and for synthetic cases the source (a video or image folder) and the rendered
    clip whose masks are its truth, frame `start` of the source being the case's frame 0."""
    base = LabelConfig()
    frames_config = dataclasses.replace(
        base.frames,
        size=None,
        image_format=case["image_format"],
        unit_frames=case["unit_frames"] or base.frames.unit_frames,
    )
    config = dataclasses.replace(
        base,
        frames=frames_config,
        sfm=dataclasses.replace(base.sfm, num_threads=case["threads"], device="cpu"),
    )
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        if case["kind"] == "synthetic":
            source = case["source"]
        else:
            source = str(kitti_folder(work / "kitti", case["frames"]))
        tempfile.tempdir = str(work / "tmp")  # the units' scratch goes here, watched
        Path(tempfile.tempdir).mkdir()
        store = str(work / "store")
        cpu_before = cpu_seconds()
        with FolderPeak(work / "tmp") as scratch_peak, Timer() as total:
            run = label_with_stages(source, store, config, case["workers"])
        ingest, outcomes, stages = run["ingest"], run["outcomes"], run["stages_s"]
        labeling_cpu_seconds = cpu_seconds() - cpu_before
        tempfile.tempdir = None
        # The labeling's own peak, read before the truth masks are loaded for scoring (2400 of
        # them are ~550 MB: loaded first, they were most of the long clips' "peak RSS").
        labeling_peak_rss = peak_rss_bytes()
        if case["kind"] == "synthetic":
            truth = shifted(clip_truth(Path(case["truth"])), case["start"], case["frames"])
        else:
            truth = kitti_truth(case["frames"])
        scores = store_scores(store, truth, [unit.own_start for unit in ingest.units])
        sizes = store_bytes(store)
    num = ingest.num_frames
    return {
        "kind": case["kind"],
        "frames": num,
        "unit_frames": config.frames.unit_frames,
        "units": len(ingest.units),
        "seconds": total.seconds,
        "seconds_per_frame": total.seconds / num,
        "workers": case["workers"],
        "cpu_seconds_per_frame": labeling_cpu_seconds / num,
        "stage_seconds_per_frame": {stage: seconds / num for stage, seconds in stages.items()},
        "peak_rss_bytes": labeling_peak_rss,
        "peak_scratch_bytes": scratch_peak.peak,
        "store_bytes_per_frame": sizes["total_bytes"] / num,
        "frame_bytes_per_frame": sizes["frame_bytes"] / num,
        "camera_models": sorted({outcome.camera_model for outcome in outcomes}),
        "units_detail": [
            {
                "unit": unit.index,
                "sfm_frames": unit.stop - unit.start,
                "seconds": outcome.seconds,
                "stage_seconds": outcome.stage_seconds,
                "notes": list(outcome.notes),
            }
            for unit, outcome in zip(ingest.units, outcomes)
        ],
        **scores,
    }


def shifted(truth: dict[int, np.ndarray], start: int, frames: int) -> dict[int, np.ndarray]:
    """Truth of source frames start..start+frames-1, keyed by the case's own frame index."""
    return {index - start: mask for index, mask in truth.items() if start <= index < start + frames}


def combined(rows: list[dict]) -> dict:
    """Several videos as one case: times and bytes summed, peaks the largest, IoU over all frames."""
    frames = sum(row["frames"] for row in rows)
    scored = sum(row["ok_with_truth"] for row in rows)
    stage_names = {stage for row in rows for stage in row["stage_seconds_per_frame"]}

    def weighted(key: str) -> float:
        return sum(row[key] * row["ok_with_truth"] for row in rows) / max(scored, 1)

    return {
        "kind": rows[0]["kind"],
        "frames": frames,
        "videos": len(rows),
        "unit_frames": rows[0]["unit_frames"],
        "units": sum(row["units"] for row in rows),
        "seconds": sum(row["seconds"] for row in rows),
        "seconds_per_frame": sum(row["seconds"] for row in rows) / frames,
        "workers": rows[0]["workers"],
        "cpu_seconds_per_frame": sum(row["cpu_seconds_per_frame"] * row["frames"] for row in rows) / frames,
        "stage_seconds_per_frame": {
            stage: sum(row["stage_seconds_per_frame"].get(stage, 0.0) * row["frames"] for row in rows)
            / frames
            for stage in sorted(stage_names)
        },
        "peak_rss_bytes": max(row["peak_rss_bytes"] for row in rows),
        "peak_scratch_bytes": max(row["peak_scratch_bytes"] for row in rows),
        "store_bytes_per_frame": sum(row["store_bytes_per_frame"] * row["frames"] for row in rows) / frames,
        "frame_bytes_per_frame": sum(row["frame_bytes_per_frame"] * row["frames"] for row in rows) / frames,
        "camera_models": sorted({name for row in rows for name in row["camera_models"]}),
        "units_detail": [unit for row in rows for unit in row["units_detail"]],
        "mean_iou": weighted("mean_iou"),
        "p10_iou": min(row["p10_iou"] for row in rows),
        "ok_with_truth": scored,
        "frames_with_truth": sum(row["frames_with_truth"] for row in rows),
        "yield": scored / max(sum(row["frames_with_truth"] for row in rows), 1),
        "frames_labeled": sum(row["frames_labeled"] for row in rows),
        "frames_unique": sum(row["frames_unique"] for row in rows),
        "pieces": rows,
    }


def frame_bytes_720p(work: Path) -> dict:
    """Stored bytes per 1280x720 frame, JPEG vs PNG: the real Udacity dashcam clip (960x540,
    upscaled as `--size 1280x720` does) and a rendered synthetic clip."""
    from ghost_tasks.config import FramesConfig
    from ghost_tasks.pipeline import ingest_video
    from storage import open_store

    sources = {
        "udacity_dashcam": str(UDACITY),
        "synthetic": str(synthetic_clip(work / "clip720", frames=40, width=1280, height=720) / "video.mp4"),
    }
    out = {}
    for name, source in sources.items():
        for image_format in ("jpeg", "png"):
            store = open_store(str(work / f"bytes-{name}-{image_format}"))
            result = ingest_video(
                source, store.uri, FramesConfig(size=(1280, 720), image_format=image_format)
            )
            out[f"{name}_{image_format}"] = store_bytes(store.uri)["frame_bytes"] / result.num_frames
    return out


def in_subprocess(case: dict) -> dict:
    command = [sys.executable, __file__, "--case", json.dumps(case)]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"case {case} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def synthetic_rows(
    lengths: list[int], same_road: bool, work: Path, common_case: dict, cache: Path | None, shape: dict
) -> list[tuple[str, dict]]:
    """One row per clip length: its own rendered road, or (`same_road`) pieces of the longest."""
    rows = []
    if not same_road:
        for frames in lengths:
            clip = synthetic_clip(work / f"clip{frames}", cache, frames=frames, **shape)
            case = common_case | {"source": str(clip / "video.mp4"), "truth": str(clip)}
            rows.append((f"synthetic {frames}", in_subprocess(case | {"frames": frames, "start": 0})))
            show(*rows[-1])  # as each case ends: a later case that dies does not take it along
        return rows
    longest = max(lengths)
    clip = synthetic_clip(work / f"clip{longest}", cache, frames=longest, **shape)
    for frames in lengths:
        pieces = []
        for start in range(0, longest - frames + 1, frames):
            # The video's own frames, lossless: cut pieces and the whole clip ingest the same pixels.
            folder = work / f"piece{frames}-{start}"
            frames_folder(clip / "video.mp4", folder, start, frames, renumber=True)
            case = common_case | {"source": str(folder), "truth": str(clip)}
            pieces.append(in_subprocess(case | {"frames": frames, "start": start}))
            shutil.rmtree(folder)
        name = f"{longest}-road as {len(pieces)}x{frames}" if len(pieces) > 1 else f"{longest}-road whole"
        rows.append((name, combined(pieces) if len(pieces) > 1 else pieces[0]))
        show(*rows[-1])
    return rows


def show(name: str, row: dict) -> None:
    stages = ", ".join(
        f"{stage} {seconds * 1000:.0f}" for stage, seconds in row["stage_seconds_per_frame"].items()
    )
    boundary = (
        f" boundary {row['boundary_iou']:.3f} vs interior {row['interior_iou']:.3f}"
        if row.get("boundary_iou") is not None
        else ""
    )
    print(
        f"{name:22s} {row['frames']:5d} fr {row['units']:2d} unit(s): {row['seconds_per_frame']:.3f} s/frame "
        f"(CPU {row['cpu_seconds_per_frame']:.3f} s) "
        f"[{stages} ms]; RSS {row['peak_rss_bytes'] / 2**20:.0f} MiB, scratch "
        f"{row['peak_scratch_bytes'] / 2**20:.0f} MiB, "
        f"store {row['store_bytes_per_frame'] / 1024:.0f} KiB/frame (frames "
        f"{row['frame_bytes_per_frame'] / 1024:.0f}); "
        f"IoU {row['mean_iou']:.3f} p10 {row['p10_iou']:.3f} yield {row['yield']:.1%}{boundary}; "
        f"labeled {row['frames_labeled']} unique {row['frames_unique']}",
        flush=True,
    )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--case":
        logging.basicConfig(level=logging.WARNING)
        print(json.dumps(run_case(json.loads(sys.argv[2]))))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--synth-frames", default="150,300,600,1200")
    parser.add_argument(
        "--synth-size",
        default=format_size(LabelConfig().frames.size),
        help="rendered clips' WxH, labeled at that size (default: ghost label's, %(default)s)",
    )
    parser.add_argument(
        "--synth-unit", type=int, default=0, help="unit length for the synthetic clips (0: default)"
    )
    parser.add_argument(
        "--same-road",
        action="store_true",
        help="cut the longest synthetic clip into videos of each shorter length (same frames)",
    )
    parser.add_argument("--kitti-units", default="100,150,300", help="KITTI-03 unit lengths ('' to skip)")
    parser.add_argument("--kitti-frames", type=int, default=300)
    parser.add_argument("--frame-format", default="jpeg")
    parser.add_argument(
        "--clips", type=Path, default=None, help="keep the rendered clips here and reuse them"
    )
    parser.add_argument("--threads", type=int, default=2, help="COLMAP threads, shared by the workers")
    parser.add_argument(
        "--workers",
        type=int,
        default=UNIT_WORKERS,
        help=f"units labeled side by side, as ghost label --workers (default {UNIT_WORKERS}; 1: in turn)",
    )
    add_json_argument(parser, __file__)
    args = parser.parse_args()
    results: dict = {
        "settings": {key: str(value) for key, value in vars(args).items()},
        "synthetic": [],
        "kitti_03": [],
    }
    common_case = {
        "unit_frames": args.synth_unit,
        "threads": args.threads,
        "workers": args.workers,
        "image_format": args.frame_format,
    }
    lengths = [int(value) for value in args.synth_frames.split(",") if value]
    size = parse_size(args.synth_size)
    shape = dict(zip(("width", "height"), size)) if size else {}
    with tempfile.TemporaryDirectory() as scratch:
        for _name, row in synthetic_rows(
            lengths, args.same_road, Path(scratch), common_case | {"kind": "synthetic"}, args.clips, shape
        ):
            results["synthetic"].append(row)
    for unit in [int(value) for value in args.kitti_units.split(",") if value]:
        case = common_case | {"kind": "kitti", "frames": args.kitti_frames, "unit_frames": unit, "start": 0}
        row = in_subprocess(case)
        results["kitti_03"].append(row)
        show(f"kitti_03 unit {unit}", row)
    if len(results["synthetic"]) > 1:
        first, last = results["synthetic"][0], results["synthetic"][-1]
        results["per_frame_ratio_longest_vs_shortest"] = (
            last["seconds_per_frame"] / first["seconds_per_frame"]
        )
        results["cpu_per_frame_ratio_longest_vs_shortest"] = (
            last["cpu_seconds_per_frame"] / first["cpu_seconds_per_frame"]
        )
        shortest = first.get("videos", 1)
        what = f"as {shortest} videos of {first['frames'] // shortest}" if shortest > 1 else "frames"
        print(
            f"per-frame time {last['frames']} frames as one video vs {first['frames']} {what}: "
            f"{results['per_frame_ratio_longest_vs_shortest']:.2f}x "
            f"(CPU seconds per frame {results['cpu_per_frame_ratio_longest_vs_shortest']:.2f}x)"
        )
    with tempfile.TemporaryDirectory() as scratch:
        results["frame_bytes_720p"] = frame_bytes_720p(Path(scratch))
    print(
        "bytes per 1280x720 frame: "
        + ", ".join(f"{key} {value / 1024:.0f} KiB" for key, value in results["frame_bytes_720p"].items())
    )
    write_json(args.json, results)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
