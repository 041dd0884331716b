"""Labeling accuracy off the tuning set: a synthetic sweep, real checks and a diagnosis.

The synthetic clips vary one factor at a time around a middle clip (FOV 90 deg, 1.5 m, 8 m/s,
pinhole, left turn): field of view, camera height, speed, lens distortion, turns with a stop,
plus the known hard case (FOV 53 deg, 1.0 m, 6 m/s). Real: KITTI-03 frames 0-299
(the tuning set: every default was chosen on it), frames 300-800 (never tuned on; one unit of
501 JPEG frames) and kitti_forward_straight (never tuned on; 51 frames, so only frame 0 has a
5 s future).

Each case is scored with `common.unit_scores` (as label_accuracy's are), plus the focal chosen
vs the true one and the trajectory error after similarity alignment. Four cheap diagnoses run on
every case, by re-drawing the same labels with one source of error removed (`labeling.label_frames`):
- true_height: the estimated poses and camera, the height replaced by the true one in the
  model's units (true height / the model's similarity scale to the true trajectory);
- truth_poses: true poses, camera and height through the labels' drawing and QC: the ceiling
  that drawing (the current camera's down axis) and QC leave;
- true_rotations, true_centres: one half of each pose made true in the model's frame (the other
  half, the camera and the height the model's own): whether rotation or position errors cost IoU.
The `--diagnose` worst cases are labeled again with the true intrinsics fixed (true_K) and
true_K + true height. `--mappings N` labels each case once more with the remap ladder N
mappings long (the first mapping, then the remaps a bent unit gets from its features and matches,
with more seeds), every mapping taken as bent so all are tried, and `label_unit` keeping one by
most ok labels: is that the mapping whose masks score best? `--clips` also takes the held-out renders
(`common.HELDOUT_RENDERS`, at their own settings). Prints a table; writes
benchmarks/results/label_sweep.json after every case, so a stopped run keeps what it measured.

    .venv/bin/python benchmarks/label_sweep.py                     # everything (30 min, 2 cores)
    .venv/bin/python benchmarks/label_sweep.py --clips fov45,hard --real "" --frames 60  # smoke
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import logging
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks.common

from benchmarks.common import (
    HELDOUT_RENDERS,
    KITTI,
    KITTI_FORWARD,
    KITTI_HEIGHT,
    KITTI_REST,
    MIDDLE,
    SWEEP,
    CaseWithTruth,
    add_json_argument,
    add_sfm_argument,
    kitti_camera,
    kitti_folder,
    kitti_poses,
    label_folder,
    sfm_overrides,
    synthetic_case,
    unit_scores,
    write_json,
)
from ghost_tasks import geometry, labeling
from ghost_tasks.camera import Camera
from ghost_tasks.camera_height import HeightEstimate
from ghost_tasks.config import LabelConfig, SfmConfig
from ghost_tasks.labeling import UnitLabels, label_frames
from ghost_tasks.sfm import SfmResult, SparseModel, remap_variants, remap_while_bent
from ghost_tasks.sfm import strategy as sfm_strategy

FORWARD_K = (707.0912, 707.0912, 601.8873, 183.1104)  # calib.txt P0 (KITTI seqs 04-12)

REAL = ("kitti03_tuning", "kitti03_heldout", "forward_straight_heldout")


def real_case(name: str, scratch: Path) -> CaseWithTruth:
    """The real sequences as image folders with their GT poses, K and KITTI's 1.65 m height."""
    if name == "kitti03_tuning":
        frames_dir, poses, frames, camera = KITTI / "image_0", KITTI / "poses_gt.txt", 300, kitti_camera()
    elif name == "kitti03_heldout":  # frames 300-800 (JPEG), the poses file of that stretch
        frames_dir, poses, frames, camera = scratch / name, KITTI_REST / "poses_gt.txt", 501, kitti_camera()
        kitti_folder(frames_dir, frames, first=300, from_zero=True)
    else:
        frames_dir, poses, frames = KITTI_FORWARD / "image_l", KITTI_FORWARD / "poses.txt", 51
        height, width = cv2.imread(str(min(frames_dir.glob("*.png")))).shape[:2]
        camera = Camera("PINHOLE", width, height, FORWARD_K)
    rotations, translations = kitti_poses(poses)
    return CaseWithTruth(frames_dir, frames, rotations[:frames], translations[:frames], camera, KITTI_HEIGHT)


def model_and_true_centers(model: SparseModel, case: CaseWithTruth) -> tuple[np.ndarray, np.ndarray]:
    """The model's camera centres and the true ones of the same frames."""
    rows = model.frame_indices
    return (
        geometry.camera_centers(model.rotations, model.translations),
        geometry.camera_centers(case.rotations[rows], case.translations[rows]),
    )


def model_scale(model: SparseModel, case: CaseWithTruth) -> float:
    """Metres per model unit: the similarity that best maps the model's centres onto the truth's."""
    return geometry.umeyama_similarity(*model_and_true_centers(model, case))[0]


def camera_and_pose_errors(result: UnitLabels, case: CaseWithTruth) -> dict:
    """Focal chosen vs true, and the largest model's trajectory error after similarity alignment."""
    if not result.sfm.models:
        return {"focal_px": None, "true_focal_px": float(np.mean(case.camera.focal_xy))}
    model = result.sfm.models[0]
    sfm_centers, true_centers = model_and_true_centers(model, case)
    scale, rotation, translation = geometry.umeyama_similarity(sfm_centers, true_centers)
    errors = np.linalg.norm(scale * sfm_centers @ rotation.T + translation - true_centers, axis=1)
    focal, true_focal = float(np.mean(model.camera.focal_xy)), float(np.mean(case.camera.focal_xy))
    return {
        "focal_px": focal,
        "true_focal_px": true_focal,
        "focal_relative_error": focal / true_focal - 1.0,
        "height_spread": result.heights[model.model_id].spread,  # the model's, beside the windows QC reads
        "camera_params": list(model.camera.params),
        "ate_mean_m": float(errors.mean()),
        "ate_max_m": float(errors.max()),
        "path_m": float(np.linalg.norm(np.diff(true_centers, axis=0), axis=1).sum()),
    }


def full_keyframe_of(result: UnitLabels, frame_count: int) -> np.ndarray:
    keyframe_of = np.arange(frame_count, dtype=np.int64)
    keyframe_of[result.unit.start : result.unit.stop] = result.keyframe_of
    return keyframe_of


def with_true_height(result: UnitLabels, case: CaseWithTruth, config: LabelConfig) -> UnitLabels:
    """The same poses and camera, each model's height replaced by the true one in its units."""
    heights = {
        model.model_id: dataclasses.replace(
            result.heights[model.model_id], camera_height=case.camera_height / model_scale(model, case)
        )
        for model in result.sfm.models
    }
    return redrawn(result, case, config, result.sfm.models, heights)


def redrawn(
    result: UnitLabels,
    case: CaseWithTruth,
    config: LabelConfig,
    models: tuple[SparseModel, ...],
    heights: dict[int, HeightEstimate],
) -> UnitLabels:
    """The unit's labels drawn again from `models` and `heights` (its keyframes kept)."""
    unit = result.unit
    labels = label_frames(
        range(unit.own_start, unit.own_stop),
        case.frame_count,
        full_keyframe_of(result, case.frame_count),
        models,
        heights,
        config,
    )
    return dataclasses.replace(result, labels=labels, heights=heights)


def with_truth_poses(result: UnitLabels, case: CaseWithTruth, config: LabelConfig) -> UnitLabels:
    """True poses, camera and height through the labels' drawing and QC (no SfM, no keyframes)."""
    count = case.frame_count
    no_observations = np.zeros(0, np.int64)
    model = SparseModel(
        model_id=0,
        camera=case.camera,
        frame_indices=np.arange(count),
        rotations=case.rotations,
        translations=case.translations,
        points_xyz=np.zeros((0, 3)),
        observation_frame=no_observations,
        observation_point=no_observations,
        observation_xy=np.zeros((0, 2)),
        mean_reprojection_error=0.0,
    )
    heights = {0: HeightEstimate(case.camera_height, {}, 0, 0.0, 0.0)}
    keyframe_of = np.arange(count, dtype=np.int64)
    labels = label_frames(
        range(result.unit.own_start, result.unit.own_stop), count, keyframe_of, (model,), heights, config
    )
    sfm = SfmResult((model,), case.camera.model, (), ("truth poses",))
    return UnitLabels(result.unit, labels, sfm, heights, keyframe_of, {})


def true_pose_part(model: SparseModel, case: CaseWithTruth, part: str) -> SparseModel:
    """The model with its rotations (`part` "rotations") or its centres ("centres") replaced by the
    true ones, carried into the model's frame by the similarity that maps its centres onto the truth's."""
    centres, true_centres = model_and_true_centers(model, case)
    scale, rotation, translation = geometry.umeyama_similarity(centres, true_centres)
    rotations = model.rotations
    if part == "rotations":  # model -> true world, then the true world -> camera
        rotations = case.rotations[model.frame_indices] @ rotation
    elif part == "centres":
        centres = (true_centres - translation) @ rotation / scale
    else:
        raise ValueError(f"unknown pose part {part!r}")
    translations = -np.einsum("nij,nj->ni", rotations, centres)
    return dataclasses.replace(model, rotations=rotations, translations=translations)


def with_true_pose_part(
    result: UnitLabels, case: CaseWithTruth, config: LabelConfig, part: str
) -> UnitLabels:
    """The labels drawn again from `true_pose_part` models, with the models' own camera and heights."""
    models = tuple(true_pose_part(model, case, part) for model in result.sfm.models)
    return redrawn(result, case, config, models, result.heights)


def measure(case: CaseWithTruth, config: LabelConfig) -> tuple[dict, UnitLabels]:
    result, seconds = label_folder(case.frames_dir, case.frame_count, config)
    horizon = config.horizon_frames
    row = unit_scores(result, case.rotations, case.translations, case.camera, case.camera_height, horizon)
    row |= camera_and_pose_errors(result, case) | {"seconds": seconds}
    return row, result


def comparison_ladder(config: SfmConfig, mappings: int) -> SfmConfig:
    """`config` with a remap ladder `mappings` long, the first mapping included: the other
    initial pair, then more seeds (`remap_variants`)."""
    return dataclasses.replace(config, remap_seeds=max(mappings - 2, 0), remap_attempts=mappings - 1)


def compare_mappings(case: CaseWithTruth, config: LabelConfig, mappings: int) -> dict | None:
    """Label the case once with the pipeline's remap ladder `mappings` long, told that every
    mapping is bent (so it tries them all): whether the one `label_unit` keeps, by most ok
    labels, is the one whose masks score best counting unlabeled frames as 0 (the issue's
    measure), and by how much it falls short where not. The remaps are the pipeline's own:
    mapped again from the first mapping's features and matches (`reconstruct(features=)`)."""
    horizon = config.horizon_frames
    ladder = comparison_ladder(config.sfm, mappings)
    names = ["first mapping"] + [name for name, _ in remap_variants(ladder)]
    tried, started = [], time.perf_counter()
    clock = {"since": started}

    def every_mapping_bent(first, map_again, *, bent, frames, **kwargs):
        def recorded(mapping):
            now = time.perf_counter()
            tried.append((mapping, now - clock["since"]))
            clock["since"] = now
            name = names[len(tried) - 1]
            print(f"  mapped: {name}, {mapping.ok} ok, {now - started:.0f}s so far", flush=True)
            return mapping

        recorded(first)
        return remap_while_bent(
            first,
            lambda retry, sfm: recorded(map_again(retry, sfm)),
            bent=lambda mapping: frames,
            frames=frames,
            **kwargs,
        )

    quiet = logging.getLogger(sfm_strategy.__name__)
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # its remap warnings would report the all-bent stand-in above
    try:
        with mock.patch.object(labeling, "remap_while_bent", every_mapping_bent):
            ladder_config = dataclasses.replace(config, sfm=ladder)
            result, _ = label_folder(case.frames_dir, case.frame_count, ladder_config)
    finally:
        quiet.setLevel(level)
    if not tried:  # SfM failed outright: no features to map again from, nothing to compare
        return None
    rows = []
    for name, (mapping, seconds) in zip(names, tried):
        mapped = dataclasses.replace(result, labels=mapping.labels, sfm=mapping.sfm, heights=mapping.heights)
        scores = unit_scores(
            mapped, case.rotations, case.translations, case.camera, case.camera_height, horizon
        )
        rows.append(
            {
                "mapping": name,
                "ok": mapping.ok,
                "implausible": mapping.implausible,
                "mean_iou": scores["mean_iou"],
                "mean_iou_unlabeled_as_0": scores["mean_iou"] * scores["yield"],
                "focal_px": camera_and_pose_errors(mapped, case)["focal_px"],
                "seconds": seconds,
                "sfm_notes": list(mapping.sfm.notes),  # which initial pair, model, fallback it took
            }
        )
        row = rows[-1]
        print(
            f"  {name:18s} ok {row['ok']:>4d} implausible {row['implausible']:>3d} IoU {row['mean_iou']:.3f}"
            f" (unlabeled as 0: {row['mean_iou_unlabeled_as_0']:.3f}) {seconds:.0f}s",
            flush=True,
        )
    [kept] = [row for row, (mapping, _) in zip(rows, tried) if mapping.labels is result.labels]
    target = "mean_iou_unlabeled_as_0"
    best = max(rows, key=lambda row: row[target])
    return {
        "mappings": rows,
        "kept": kept["mapping"],
        "best": best["mapping"],
        "kept_iou_unlabeled_as_0": kept[target],
        "best_iou_unlabeled_as_0": best[target],
        "shortfall": best[target] - kept[target],
        "iou_range_unlabeled_as_0": [min(row[target] for row in rows), best[target]],
    }


CHEAP_DIAGNOSES = {  # name: the labels drawn again with that source of error removed
    "true_height": with_true_height,
    "truth_poses": with_truth_poses,
    "true_rotations": functools.partial(with_true_pose_part, part="rotations"),
    "true_centres": functools.partial(with_true_pose_part, part="centres"),
}
TABLE_COLUMNS = {  # every diagnosis (cheap, then `--diagnose`'s): its column in the printed table
    "true_height": "true_h",
    "truth_poses": "truth",
    "true_rotations": "true_R",
    "true_centres": "true_C",
    "true_K": "true_K",
    "true_K_true_height": "K+h",
}


def diagnose_cheap(result: UnitLabels, case: CaseWithTruth, config: LabelConfig) -> dict:
    horizon = config.horizon_frames
    out = {}
    for name, relabel in CHEAP_DIAGNOSES.items():
        if name != "truth_poses" and not result.sfm.models:
            continue
        relabeled = relabel(result, case, config)
        out[name] = unit_scores(
            relabeled, case.rotations, case.translations, case.camera, case.camera_height, horizon
        )
    return out


def diagnose_true_k(case: CaseWithTruth, config: LabelConfig) -> dict:
    """Labels with the true intrinsics fixed in SfM, then also with the true height."""
    camera = case.camera
    true_k = dataclasses.replace(config.sfm, camera_model=camera.model, intrinsics=tuple(camera.params))
    fixed = dataclasses.replace(config, sfm=true_k)
    row, result = measure(case, fixed)
    relabeled = with_true_height(result, case, fixed) if result.sfm.models else result
    both = unit_scores(
        relabeled, case.rotations, case.translations, case.camera, case.camera_height, fixed.horizon_frames
    )
    return {"true_K": row, "true_K_true_height": both}


def height_text(row: dict) -> str:
    height = row["height_relative_error"]
    return "-" if height is None else f"{height:+.1%}"


def spread_text(row: dict) -> str:
    spread = row.get("height_spread")
    return "-" if spread is None else f"{spread:.1%}"


def focal_text(row: dict) -> str:
    return f"{row['focal_px']:.0f}/{row['true_focal_px']:.0f}" if row.get("focal_px") else "-"


def describe(row: dict) -> str:
    """One progress line per labeling run."""
    return (
        f"IoU {row['mean_iou']:.3f} p10 {row['p10_iou']:.3f} height err {height_text(row)} "
        f"spread {spread_text(row)} "
        f"yield {row['ok_frames']}/{row['frames_with_future']} focal {focal_text(row)} "
        f"{row['camera_model']} ATE {row.get('ate_mean_m', float('nan')):.2f} m"
    )


def print_table(results: dict) -> None:
    """Per case: the labels' scores, then the mean IoU of each diagnosis (- where not run)."""
    columns = " ".join(f"{column:>6s}" for column in TABLE_COLUMNS.values())
    print(
        f"\n{'case':26s} {'mean':>6s} {'p10':>6s} {'height':>7s} {'spread':>7s} {'yield':>8s} "
        f"{'focal est/true':>15s} {'model':14s} {columns}  counts"
    )
    for name, row in results["cases"].items():
        diagnosis = row.get("diagnosis", {})
        ious = " ".join(
            f"{diagnosis[key]['mean_iou']:6.3f}" if key in diagnosis else f"{'-':>6s}"
            for key in TABLE_COLUMNS
        )
        print(
            f"{name:26s} {row['mean_iou']:6.3f} {row['p10_iou']:6.3f} {height_text(row):>7s} "
            f"{spread_text(row):>7s} {row['ok_frames']:>4d}/{row['frames_with_future']:<3d} "
            f"{focal_text(row):>15s} "
            f"{row['camera_model']:14s} {ious}  {row['counts']}"
        )
    worst = min(results["cases"], key=lambda name: results["cases"][name]["mean_iou"])
    print(f"worst: {worst} ({results['cases'][worst]['mean_iou']:.3f})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--clips", default=",".join(SWEEP), help="synthetic clips (names in SWEEP or HELDOUT_RENDERS)"
    )
    parser.add_argument("--real", default=",".join(REAL), help=f"real cases, of {', '.join(REAL)}")
    parser.add_argument("--frames", type=int, default=180, help="frames per synthetic clip (hard: 150)")
    parser.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="renderings per synthetic clip (seeds 0..N-1; seed k > 0 is `clip@k`)",
    )
    parser.add_argument("--diagnose", type=int, default=3, help="worst cases to re-label with the true K")
    parser.add_argument(
        "--mappings",
        type=int,
        default=0,
        help="map each case this many ways and check the one kept by most ok labels (0: off)",
    )
    add_sfm_argument(parser)
    add_json_argument(parser, __file__)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    config = LabelConfig(sfm=SfmConfig(**sfm_overrides(args)))
    results: dict = {"settings": vars(args) | {"json": str(args.json)}, "middle": MIDDLE, "cases": {}}

    def save() -> None:
        write_json(args.json, results)

    cases: dict[str, CaseWithTruth] = {}
    with tempfile.TemporaryDirectory(prefix="label_sweep.") as scratch:
        clips = [name for name in args.clips.split(",") if name]
        seeded = [name if seed == 0 else f"{name}@{seed}" for name in clips for seed in range(args.seeds)]
        real = [name for name in args.real.split(",") if name]
        names = seeded + real
        unknown = sorted((set(clips) - set(SWEEP) - set(HELDOUT_RENDERS)) | (set(real) - set(REAL)))
        if unknown:
            parser.error(
                f"unknown case {', '.join(unknown)}; clips {', '.join([*SWEEP, *HELDOUT_RENDERS])}; "
                f"real {', '.join(REAL)}"
            )
        if args.mappings == 1 or args.mappings < 0:
            parser.error("--mappings: 0 (off) or at least 2 to compare")
        for name in names:
            clip, _, seed = name.partition("@")
            if clip in SWEEP:
                settings = MIDDLE | {"frames": args.frames} | SWEEP[clip] | {"seed": int(seed or 0)}
                settings["frames"] = min(
                    settings["frames"], args.frames
                )  # a smoke run shortens the hard case
                (Path(scratch) / name).mkdir()
                case = synthetic_case(Path(scratch) / name, width=640, height=360, **settings)
                kind = {"kind": "synthetic", "settings": settings}
            elif clip in HELDOUT_RENDERS:  # its own settings (size, length, scene), never tuned on
                settings = dict(HELDOUT_RENDERS[clip]) | ({"seed": int(seed)} if seed else {})
                (Path(scratch) / name).mkdir()
                case = synthetic_case(Path(scratch) / name, **settings)
                kind = {"kind": "synthetic", "tuning": False, "settings": settings}
            else:
                case = real_case(name, Path(scratch))
                kind = {"kind": "real", "tuning": name == "kitti03_tuning"}
            cases[name] = case
            row, result = measure(case, config)
            diagnosis = diagnose_cheap(result, case, config)
            row |= kind | {"true_height_m": case.camera_height, "diagnosis": diagnosis}
            results["cases"][name] = row
            print(f"{name:26s} {describe(row)} {row['seconds']:.0f}s", flush=True)
            save()
            if args.mappings:
                compared = compare_mappings(case, config, args.mappings)
                if compared is None:
                    print(f"{name:26s} SfM failed: no mappings to compare", flush=True)
                    continue
                row["mappings"] = compared
                print(
                    f"{name:26s} kept the {compared['kept']} "
                    f"({compared['kept_iou_unlabeled_as_0']:.3f}), best the {compared['best']} "
                    f"({compared['best_iou_unlabeled_as_0']:.3f})",
                    flush=True,
                )
                save()
        worst = sorted(results["cases"], key=lambda name: results["cases"][name]["mean_iou"])[: args.diagnose]
        for name in worst:
            diagnosis = results["cases"][name]["diagnosis"]
            diagnosis |= diagnose_true_k(cases[name], config)
            print(f"{name:26s} true K: {describe(diagnosis['true_K'])}", flush=True)
            save()
    print_table(results)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
