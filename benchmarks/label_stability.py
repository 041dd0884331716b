"""The same footage labeled again and again: are the labels the same, and how right are they?

Every clip is labeled `--runs` times (default 5) with the CLI's defaults (`ghost label`'s
path: ingest, work units side by side, commit), each run into a fresh store. Per clip: yield and
mean / p10 IoU (min, median, max over the runs; IoU also with every unlabeled frame that has a
future counted as 0), how many runs differ from the first, and which stage's outputs differed
(frames, SfM models, camera heights, labels). Dashcam clips have no poses: their ok masks are
scored against the ego lane drawn on them (tests/data/lanes) and against each other.

Which clips were tuned on (docs/labeling.md, "What is tuned and what is held out"): the sweep,
KITTI-03 0-299, the Udacity clip and both dashcam clips at their own size (`*_native`, labeled with
`--size native`) and the 1200-frame render the video-camera retry was built on (`DESIGN_RENDERS`);
never tuned on: KITTI-03 300-800, the interstate clip (enlarged to 1280x720, the default) and the
held-out renders. Prints a table; writes benchmarks/results/label_stability.json.

    .venv/bin/python benchmarks/label_stability.py                          # everything, 5 runs
    .venv/bin/python benchmarks/label_stability.py --clips udacity,ho_narrow_low_slow --runs 2
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks.common

from benchmarks.common import (
    DESIGN_RENDERS,
    HELDOUT_RENDERS,
    INTERSTATE,
    LANES,
    MIDDLE,
    SWEEP,
    UDACITY,
    add_json_argument,
    add_sfm_argument,
    clip_truth,
    command,
    kitti_folder,
    kitti_truth,
    sfm_overrides,
    stage_digests,
    store_lane_scores,
    store_masks,
    store_scores,
    synthetic_clip,
    write_json,
)
from ghost_tasks import geometry

SWEEP_FRAMES = 180  # the sweep's clip length (benchmarks/label_sweep.py), every clip thinned
# The dashcam clips labeled at their own size (`ghost label --size native`: 640x360 and 960x540)
# instead of enlarged to 1280x720. `sfm.reconstruct`'s small-frame retry was designed on the
# interstate clip at its own size, so both count as tuned on.
NATIVE = ("interstate_native", "udacity_native")
TUNED = {f"sweep_{name}" for name in SWEEP} | {"kitti03_0_299", "udacity", *NATIVE, *DESIGN_RENDERS}
CLIPS = (
    [f"sweep_{name}" for name in SWEEP]
    + ["kitti03_0_299", "kitti03_300_800", "udacity", "interstate", *NATIVE]
    + list(HELDOUT_RENDERS)
    + list(DESIGN_RENDERS)
)


def clip_source(name: str, work: Path, frames: int = 0) -> tuple[str, dict]:
    """(source to label, how to score it) for a clip name; `frames` shortens a rendered clip."""
    length = {"frames": frames} if frames else {}
    if name.startswith("sweep_"):
        settings = {**MIDDLE, "frames": SWEEP_FRAMES, **SWEEP[name.removeprefix("sweep_")], **length}
        clip = synthetic_clip(work / "clip", cache=work / "clips", **settings)
        return str(clip / "video.mp4"), {"truth": clip_truth(clip)}
    renders = HELDOUT_RENDERS | DESIGN_RENDERS
    if name in renders:
        clip = synthetic_clip(work / "clip", cache=work / "clips", **(dict(renders[name]) | length))
        return str(clip / "video.mp4"), {"truth": clip_truth(clip)}
    if name.startswith("kitti03_"):
        first, last = (int(part) for part in name.removeprefix("kitti03_").split("_"))
        count = last - first + 1
        folder = work / "kitti" / name
        if not folder.is_dir():
            kitti_folder(folder, count, first)
        return str(folder), {"truth": kitti_truth(count, first=first)}
    lanes = {
        "udacity": (UDACITY, "udacity_solidWhiteRight.json"),
        "interstate": (INTERSTATE, "dashcam_interstate_driving.json"),
    }
    video, fixture = lanes[name.removesuffix("_native")]
    return str(video), {"lanes": LANES / fixture}


def run_once(source: str, store_uri: str, sfm: dict | None = None, native: bool = False) -> float:
    """`ghost label`'s defaults (`--size native` with `native`), with `sfm` (SfmConfig fields)
    changed where a lever is measured."""
    from dataclasses import replace

    from ghost_tasks.pipeline import label_video
    from ghost_tasks.settings import label_config

    config = label_config({"size": "native"} if native else {})
    config = replace(config, sfm=replace(config.sfm, **(sfm or {})))
    started = time.perf_counter()
    label_video(source, store_uri, config)
    return time.perf_counter() - started


def spread(values: list[float]) -> dict:
    values = [value for value in values if value is not None]
    if not values:
        return {"min": None, "median": None, "max": None}
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def measure_clip(name: str, runs: int, work: Path, frames: int = 0, sfm: dict | None = None) -> dict:
    source, scoring = clip_source(name, work, frames)
    results, first_masks = [], None
    for run in range(runs):
        store = work / "stores" / name / f"run{run}"
        shutil.rmtree(store, ignore_errors=True)
        seconds = run_once(source, str(store), sfm, name in NATIVE)
        row = {"seconds": seconds, "digests": stage_digests(str(store))}
        if "truth" in scoring:
            row |= store_scores(str(store), scoring["truth"])
        else:
            row |= store_lane_scores(str(store), scoring["lanes"])
        masks = store_masks(str(store))
        if first_masks is None:
            first_masks = masks
        common = sorted(set(masks) & set(first_masks))
        row["iou_vs_first_run"] = (
            float(np.mean([geometry.mask_iou(masks[f], first_masks[f]) for f in common])) if common else None
        )
        row["ok_frames_vs_first_run"] = (len(masks), len(first_masks), len(common))
        results.append(row)
        print(f"  {name} run {run + 1}/{runs}: {summary_line(row)}", flush=True)
    first = results[0]["digests"]
    differ = {stage: sum(row["digests"][stage] != first[stage] for row in results[1:]) for stage in first}
    keys = (
        "yield",
        "mean_iou",
        "p10_iou",
        "mean_iou_unlabeled_0",
        "p10_iou_unlabeled_0",
        "in_lane",
        "iou_vs_first_run",
        "seconds",
    )
    return {
        "clip": name,
        "tuned_on": name in TUNED,
        "runs": results,
        "runs_differing_from_first": sum(row["digests"] != first for row in results[1:]),
        "stages_differing": differ,
        **{
            key: spread([row.get(key) for row in results])
            for key in keys
            if any(key in row for row in results)
        },
    }


def summary_line(row: dict) -> str:
    if "mean_iou" in row:
        return (
            f"yield {row['yield']:.1%} IoU {row['mean_iou']:.3f} (p10 {row['p10_iou']:.3f}; unlabeled as 0: "
            f"{row['mean_iou_unlabeled_0']:.3f}, p10 {row['p10_iou_unlabeled_0']:.3f}) {row['seconds']:.0f}s"
        )
    return (
        f"yield {row['yield']:.1%} ok {row['ok']}, {row['in_lane']}/{row['scored']} drawn frames in lane "
        f"(min inside {row['min_inside_share'] or 0:.2f}, "
        f"max centre offset {row['max_centre_offset'] or 0:.2f}) "
        f"{row['seconds']:.0f}s"
    )


def table(clips: list[dict]) -> str:
    def text(spread_: dict | None, fmt: str = "{:.3f}") -> str:
        if not spread_ or spread_["median"] is None:
            return "-"
        return f"{fmt.format(spread_['median'])} [{fmt.format(spread_['min'])}, {fmt.format(spread_['max'])}]"

    lines = [
        f"{'clip':22s} {'tuned':5s} {'runs':4s} {'yield median [min, max]':24s} {'mean IoU':22s} "
        f"{'p10 IoU':22s} {'IoU, unlabeled 0':22s} {'vs run 1':8s} {'differ':6s} stages"
    ]
    for clip in clips:
        iou = (
            text(clip.get("mean_iou"))
            if "mean_iou" in clip
            else f"in lane {text(clip.get('in_lane'), '{:.0f}')}"
        )
        lines.append(
            f"{clip['clip']:22s} {'yes' if clip['tuned_on'] else 'no':5s} {len(clip['runs']):4d} "
            f"{text(clip['yield'], '{:.1%}'):24s} "
            f"{iou:22s} {text(clip.get('p10_iou')):22s} {text(clip.get('mean_iou_unlabeled_0')):22s} "
            f"{text(clip.get('iou_vs_first_run'), '{:.2f}'):8s} {clip['runs_differing_from_first']:6d} "
            + ",".join(f"{stage} {count}" for stage, count in clip["stages_differing"].items() if count)
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", default=",".join(CLIPS), help=f"comma-separated, of: {', '.join(CLIPS)}")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--work", type=Path, default=Path("/tmp/ghost_stability"), help="clips and stores")
    parser.add_argument(
        "--frames", type=int, default=0, help="render each synthetic clip this long (smoke runs; 0: its own)"
    )
    add_sfm_argument(parser)
    add_json_argument(parser, __file__)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    names = [name for name in args.clips.split(",") if name]
    unknown = sorted(set(names) - set(CLIPS))
    if unknown:
        parser.error(f"unknown clips {', '.join(unknown)}; known: {', '.join(CLIPS)}")
    # Clips measured before are kept unless measured again; each says how many runs it had.
    clips = []
    if args.json.exists():
        clips = [clip for clip in json.loads(args.json.read_text())["clips"] if clip["clip"] not in names]
    for name in names:
        print(f"{name}:", flush=True)
        clips.append(
            measure_clip(name, args.runs, args.work, args.frames, sfm_overrides(args))
            | {"command": command()}
        )
        # The clips kept from the file were measured by earlier commands: it records each of them.
        commands = list(dict.fromkeys(clip["command"] for clip in clips if "command" in clip))
        write_json(
            args.json, {"command": commands if len(commands) > 1 else command(), "clips": clips}, indent=1
        )
    print(table(clips))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
