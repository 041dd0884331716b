"""Which training recipe finds the path on real footage it has never seen?

Labels real and rendered clips into one store with the product path
(`ghost_tasks.pipeline.label_video`, what `ghost label` runs), trains named variants (network,
ImageNet or random init, resolution, with or without the rendered clips), each once per seed,
on CPU, and scores every run with `ghost evaluate --truth` (`ghost_tasks.evaluate.evaluate_masks`)
against truth that does not come from ghost labels, beside three image-blind baselines of the
run's own training store: the mean mask, the straight ribbon (both from evaluate_masks) and the
mean mask thresholded at the loss's eps (`loss_optimal_constant`: what the asymmetric loss
itself prefers when the image is ignored).

The KITTI-03 split (all 801 frames: 0-299 PNG in ../shared/data/kitti_odometry_03, 300-800
JPEG in ../shared/data/kitti_odometry_03_300_800):

- held out: frames 0-249 (`--kitti-test 0:250`), truth masks from the GT poses, K and the
  1.65 m height (`benchmarks.common.kitti_truth`, the labels' ribbon code): a straight start,
  the 75 degree right turn of frames 50-125 and the bends up to 249 (whose futures reach 299).
- training: frames 300-800 (`--kitti-train 300:801`), labeled by ghost (SfM, no GT); its last
  50 frames have no 5 s future (status no_future), so frames 300-750 are trained on.
- why there: the held-out stretch's last window ends at frame 299 and the first training image
  is frame 300, so no 5 s window holds frames of both sides. The held-out stretch is the one
  with the sharp turn, chosen before any run was trained: on a nearly straight stretch
  (600-750, tried first) the straight-ribbon prior alone scores 0.72, so beating it there says
  little about reading the image; here the network meets a turn it never trained on (the
  training stretch is a long left curve with bends, no sharp turn). `main` refuses splits whose
  windows overlap.

Inputs: KITTI-03 300-800, the Udacity highway clip and two rendered clips (`ghost synth`: a left
turn; a right turn with a 25-frame stop). Every video trains (`VAL_FRACTION` 0: the last
checkpoint is scored on held-out truth, so a validation split would only take the Udacity clip
out); each run records its videos. A third rendered clip (`turn=s`, another seed) is never
labeled nor trained on and is scored with its rendered truth (every second frame).

Without the rendered clips: TrainConfig has no video filter, so the `_no_synth` variants train
on a second store holding only the real videos, made by hard-linking the main store's committed
files of those videos (the same label version, the same labels byte for byte: relabeling KITTI
with SfM would take minutes and could give other labels). `--skip-synth` neither labels nor
trains on the rendered training clips (every variant becomes its `_no_synth` form).

Variants (`--variants`, a comma list; default all, see VARIANTS), each trained once per seed in
`--seeds` (default 0,1): unet-effnet-lite0 ImageNet / random init, unet-mobilenetv2 ImageNet /
random init, the paper's unet-resnet34 from random init (the reference), lite0 ImageNet at
640x192, its control at 320x96 with the same (fewer) epochs, and lite0 ImageNet without the
rendered clips. Each variant is tested for "ranges apart" on the held-out KITTI stretch: its min
over seeds against the three baselines, its random-init counterpart's max, and the max of the
variants it differs from in one setting.

Epochs: `--epochs 10` for the 320x96 variants, 4 (0.4 of it) for 640x192. Measured here
(EPOCH_TIMING: 2 cores shared with two other CPU-bound jobs, torch 1 thread, batch 8): an Adam
step takes 1.23 s for lite0 and MobileNetV2 at 320x96, 2.02 s for ResNet34, 5.82 s for lite0
at 640x192 (4.7x), and the loader ~0.06 s per batch. An epoch is 86 steps (688 ok frames:
KITTI 500, rendered 100 + 88; Udacity was then the validation video) or 62 without the rendered
clips, so on one core: lite0 / MobileNetV2 320x96 ~115 s per epoch, 10 epochs ~19 min; ResNet34
~30 min; lite0 640x192 ~510 s per epoch, 4 epochs ~34 min; the 4-epoch control ~8 min; each plus
~1 min of evaluation. Two free cores should be faster (docs/training.md measured ResNet34 at
0.95 s per step with 2 threads alone on them); with the cores shared, 2 threads were 5-9x
slower per step than 1, so pass `--threads 1` then. `--max-steps` caps batches per epoch (smoke).

    .venv/bin/python benchmarks/learn_real.py --work /tmp/lr_work --label-only   # label once
    .venv/bin/python benchmarks/learn_real.py --work /tmp/lr_work --threads 1    # every variant, seeds 0,1
    .venv/bin/python benchmarks/learn_real.py --work /tmp/lr_smoke --epochs 1 --max-steps 2 \\
        --size 160x64 --seeds 0 --variants effnet_lite0_imagenet,effnet_lite0_random --json /tmp/lr.json

Prints a table per run and, at the end, one markdown table per held-out clip (mean [min, max]
over seeds per variant, and the baselines) and the ranges-apart lines; writes
benchmarks/results/learn_real.json after every run (atomically). `--work DIR` keeps the store,
so a later run reuses the labels; `--resume` keeps the runs the JSON already holds with the
same recipe (arch, init, size, epochs, training videos...) on the same labels.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks.common

from benchmarks.common import (
    UDACITY,
    add_json_argument,
    command,
    frames_folder,
    kitti_folder,
    kitti_images,
    kitti_truth,
    synthetic_clip,
    write_json,
)
from ghost_tasks.config import LabelConfig, parse_size
from ghost_tasks.evaluate import MaskEvalConfig, evaluate_masks
from ghost_tasks.evaluate.baselines import store_baselines
from ghost_tasks.evaluate.metrics import binary_from_mask, mean_or_none, soft_iou
from ghost_tasks.train import LossConfig, ModelConfig, TrainConfig, train
from ghost_tasks.train.data import split_by_video
from storage import open_store

# Training clips rendered by `ghost synth`: a turn each way, one with a stop (stationary frames).
SYNTH_TRAIN = {
    "synth_left": dict(turn="left", seed=11),
    "synth_right_stop": dict(turn="right", seed=12, stop_frames=25),
}
SYNTH_TEST = {"synth_heldout_s": dict(turn="s", seed=13)}  # never labeled, never trained on
KITTI_TRAIN_NAME = "kitti_03_train"
KITTI_TEST_NAME = "kitti_03_heldout"
NO_SYNTH = "_no_synth"
STORES = {"all": "store", "real": "store_no_synth"}  # training store per video set, under --work


@dataclass(frozen=True)
class Variant:
    """One recipe of the comparison; unset fields take the command line's values."""

    arch: str
    pretrained: bool  # ImageNet encoder weights (from installed PyPI packages) or random init
    size: str | None = None  # WxH; None: --size (320x96)
    synth: bool = True  # train on the rendered clips too
    # Share of --epochs (at least 1): 640x192 costs 4.7x a 320x96 step, so it trains fewer epochs.
    epochs_fraction: float = 1.0
    counterpart: str | None = None  # the random-init variant its seeds must be apart from
    versus: tuple[str, ...] = ()  # further variants to test ranges against (the one thing changed)


SHORT = 0.4  # the 640x192 run's share of --epochs: 4 of 10 fit 45 min on one core (EPOCH_TIMING)
VARIANTS: dict[str, Variant] = {
    "effnet_lite0_imagenet": Variant("unet-effnet-lite0", True, counterpart="effnet_lite0_random"),
    "effnet_lite0_random": Variant("unet-effnet-lite0", False, counterpart="resnet34_random"),
    "resnet34_random": Variant("unet-resnet34", False),  # the paper's network, from scratch: the reference
    "mobilenetv2_imagenet": Variant("unet-mobilenetv2", True, counterpart="mobilenetv2_random"),
    "mobilenetv2_random": Variant("unet-mobilenetv2", False, counterpart="resnet34_random"),
    "effnet_lite0_imagenet_640x192": Variant(
        "unet-effnet-lite0",
        True,
        size="640x192",
        epochs_fraction=SHORT,
        counterpart="effnet_lite0_random",
        versus=("effnet_lite0_imagenet_short", "effnet_lite0_imagenet"),
    ),
    # The resolution variant's control: 320x96 at the 640x192 run's epochs (only the size differs).
    "effnet_lite0_imagenet_short": Variant("unet-effnet-lite0", True, epochs_fraction=SHORT),
    "effnet_lite0_imagenet_no_synth": Variant(
        "unet-effnet-lite0",
        True,
        synth=False,
        counterpart="effnet_lite0_random",
        versus=("effnet_lite0_imagenet",),
    ),
}

# What `--epochs` was chosen from (2026-12-16, this machine: 2 cores, "Intel Xeon Processor", both
# shared with two other engineers' CPU-bound jobs, load average 3-9). One Adam step, batch 8,
# random weights, a resident batch, torch 1 thread: 6 steps each, min / median seconds. Loader
# (store decode of a 1242x375 frame + resize, workers 0): 0.007-0.008 s per image.
EPOCH_TIMING = {
    "unet-effnet-lite0@320x96": (1.18, 1.23),
    "unet-mobilenetv2@320x96": (1.17, 1.25),
    "unet-resnet34@320x96": (1.87, 2.02),
    "unet-effnet-lite0@640x192": (5.69, 5.82),
    # With 2 torch threads on the same shared cores the steps took 6-45 s (median 11.1 s for
    # lite0 at 320x96): oversubscribed OpenMP threads wait on each other. Share the cores only
    # with --threads 1.
}


def kitti_train_folder(work: Path, frames: str) -> Path:
    """KITTI-03 frames START..STOP-1 linked into one folder (a re-run keeps it, and so its video id)."""
    start, stop = kitti_range(frames)
    folder = work / KITTI_TRAIN_NAME
    wanted = [path.name for path in kitti_images()[start:stop]]
    if folder.is_dir() and sorted(p.name for p in folder.iterdir()) != wanted:
        shutil.rmtree(folder)  # links only: another --kitti-train
    if not folder.is_dir():
        kitti_folder(folder, stop - start, start)
    return folder


def label_inputs(args: argparse.Namespace, work: Path) -> list[tuple[str, Path]]:
    """(name, source) of everything to label: KITTI frames 0..N-1 as a folder, the clips as files."""
    inputs = [(KITTI_TRAIN_NAME, kitti_train_folder(work, args.kitti_train))]
    if not args.skip_udacity:
        inputs.append(("udacity", UDACITY))
    if not args.skip_synth:
        for name, settings in SYNTH_TRAIN.items():
            inputs.append((name, rendered(work, name, args.synth_frames, settings)))
    return inputs


def rendered(work: Path, name: str, frames: int, settings: dict) -> Path:
    clip = work / "synth" / name
    if not (clip / "video.mp4").is_file():
        synthetic_clip(clip, frames=frames, **settings)
    return clip / "video.mp4"


def label_store(store: str, inputs: list[tuple[str, Path]], size: tuple[int, int] | None = None) -> dict:
    """Label every input into `store` at `size` (None: native; a re-run finds them labeled and
    reuses them)."""
    from ghost_tasks.pipeline import label_video

    config = LabelConfig()
    config = dataclasses.replace(config, frames=dataclasses.replace(config.frames, size=size))
    labeled = {}
    for name, source in inputs:
        started = time.perf_counter()
        summary = label_video(str(source), store, config)
        labeled[name] = {
            "video_id": summary.video_id,
            "frames": summary.frames,
            "counts": summary.counts,
            "yield": summary.yield_,
            "reused": summary.reused,
            "seconds": time.perf_counter() - started,
        }
        state = "reused" if summary.reused else f"{labeled[name]['seconds']:.0f}s"
        print(f"labeled {name:24s} {summary.frames:4d} frames, {summary.counts} [{state}]", flush=True)
    return labeled


def subset_store(source_uri: str, target: Path, videos: set[str]) -> str:
    """A store holding only `videos` of `source_uri`: their committed manifests and shards, hard-linked.

    The files are immutable once committed, so links share the bytes; the label version (a
    hash of the labeling config) and every label stay the same. Rebuilt on every call."""
    from storage.names import STORE_MARKER, Layout

    source = open_store(source_uri)
    shutil.rmtree(target, ignore_errors=True)
    files = {STORE_MARKER}
    for video in sorted(videos & set(source.videos())):
        manifest = source.frames_manifest(video)
        files |= {Layout.frames_manifest(video), *(entry["path"] for entry in manifest["shards"])}
    for version in source.label_versions(complete_only=False):
        kept = source.labelled_videos(version) & videos
        if kept:
            files.add(Layout.version_record(version))
        for video in kept:
            files.add(Layout.labels_manifest(video, version))
            for entry in source.labels_manifest(video, version)["shards"]:
                files.add(entry["path"])
                if entry.get("models"):
                    files.add(entry["models"]["path"])
    for rel in sorted(files):
        src, dst = Path(source.backend.full(rel)), target / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)  # another file system
    return str(target.resolve())


# Every video trains: the last checkpoint is scored on the held-out truth, so validation would
# only take a video (by hash it was the Udacity clip) out of the training set.
VAL_FRACTION = 0.0


def kitti_range(text: str) -> tuple[int, int]:
    start, stop = (int(value) for value in text.split(":"))
    return start, stop


def check_split(args: argparse.Namespace, horizon: int) -> None:
    """No training image's window may reach a held-out frame (nor the other way round), and every
    held-out frame needs a future."""
    start, stop = kitti_range(args.kitti_test)
    train_start, train_stop = kitti_range(args.kitti_train)
    total = len(kitti_images())
    if not 0 <= train_start < train_stop <= total:
        raise SystemExit(f"--kitti-train {args.kitti_train}: must lie within 0:{total}")
    before = stop - 1 + horizon < train_start  # the held-out stretch's windows end before training
    after = train_stop - 1 + horizon < start  # the training images' windows end before it
    if start > stop - 1 or not (before or after):
        raise SystemExit(
            f"--kitti-test {args.kitti_test} and --kitti-train {args.kitti_train}: their frames must be "
            f"more than the {horizon}-frame horizon apart, and the held-out stretch must hold a frame"
        )
    if stop - 1 + horizon > total - 1:
        raise SystemExit(
            f"--kitti-test {args.kitti_test}: frame {stop - 1} has no {horizon}-frame future in the"
            f" {total}-frame sequence; stop at {total - horizon} at most"
        )


def write_truth(args: argparse.Namespace, truth_dir: Path, work: Path) -> dict[str, int]:
    """The held-out truth in the `ghost export` layout: masks from GT poses, frames beside them
    (linked from ../shared with their real suffix: .png for 0-299, .jpg for 300-800)."""
    start, stop = kitti_range(args.kitti_test)
    horizon = LabelConfig().horizon_frames
    truth = kitti_truth(stop - start + horizon, horizon, first=start)  # keyed from 0 = frame `start`
    images = kitti_images()
    folder = truth_dir / KITTI_TEST_NAME
    shutil.rmtree(folder, ignore_errors=True)  # another --kitti-test leaves nothing behind
    for sub in ("masks", "frames"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    for index in range(start, stop):
        image = images[index]
        assert image.stem == f"{index:06d}", image
        cv2.imwrite(str(folder / "masks" / f"{index:06d}.png"), truth[index - start])
        (folder / "frames" / f"{index:06d}{image.suffix}").symlink_to(image)
    counts = {KITTI_TEST_NAME: stop - start}
    for name, settings in SYNTH_TEST.items():
        clip = rendered(work, name, args.synth_frames, settings).parent
        folder = truth_dir / name
        shutil.rmtree(folder, ignore_errors=True)
        (folder / "masks").mkdir(parents=True)
        # Every n-th frame that has a truth mask, with its mask beside it.
        kept = {
            int(path.stem)
            for path in (clip / "masks").glob("*.png")
            if int(path.stem) % args.synth_test_every == 0
        }
        frames = frames_folder(clip / "video.mp4", folder / "frames", keep=kept.__contains__)
        for frame in frames:
            (folder / "masks" / frame.name).write_bytes((clip / "masks" / frame.name).read_bytes())
        counts[name] = len(frames)
    return counts


def loss_optimal_constant(store: str, truth_dir: Path, eps: float) -> dict:
    """The image-blind prediction the asymmetric loss itself prefers, scored per held-out clip.

    Per pixel the loss -(y - eps) log p of a constant p is smallest at p = 1 where the mean
    label exceeds eps, and at the clip where it does not, so a network that ignores the image
    converges to the mean mask thresholded at eps (broader than the mean mask)."""
    masks = sorted(truth_dir.glob("*/masks/*.png"))
    sizes = {(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE).shape[::-1]) for p in masks}
    baselines = store_baselines(store, None, sizes)
    per_video: dict[str, list[float]] = {}
    for path in masks:
        truth = binary_from_mask(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE))
        prior = (baselines.mean_masks[truth.shape[::-1]] > eps).astype(np.float32)
        per_video.setdefault(path.parent.parent.name, []).append(soft_iou(truth, prior))
    scores = {video: mean_or_none(values) for video, values in per_video.items()}
    return scores | {"all": mean_or_none(value for values in per_video.values() for value in values)}


def effective_variants(args: argparse.Namespace) -> dict[str, Variant]:
    """The variants --variants names; with --skip-synth each as its `_no_synth` form (deduplicated,
    and the variants it is compared with renamed alike)."""
    names = list(VARIANTS) if args.variants in (None, "", "all") else args.variants.split(",")
    unknown = [name for name in names if name not in VARIANTS]
    if unknown:
        raise SystemExit(f"unknown variant(s) {', '.join(unknown)}; choose from {', '.join(VARIANTS)}")

    def renamed(name: str) -> str:
        return name + NO_SYNTH if args.skip_synth and VARIANTS[name].synth else name

    chosen: dict[str, Variant] = {}
    for name in names:
        variant = VARIANTS[name]
        if args.skip_synth:
            variant = dataclasses.replace(
                variant,
                synth=False,
                counterpart=variant.counterpart and renamed(variant.counterpart),
                versus=tuple(renamed(other) for other in variant.versus if renamed(other) != renamed(name)),
            )
        chosen.setdefault(renamed(name), variant)
    return chosen


def train_config(
    args: argparse.Namespace, store: str, run_dir: Path, variant: Variant, seed: int
) -> TrainConfig:
    """The recipe of one run of `variant` at `seed`."""
    width, height = (int(v) for v in (variant.size or args.size).split("x"))
    return TrainConfig(
        store=store,
        run_dir=str(run_dir),
        model=ModelConfig(arch=variant.arch, pretrained=variant.pretrained),
        epochs=max(1, round(args.epochs * variant.epochs_fraction)),
        size=(width, height),
        batch_size=args.batch_size,
        device="cpu",
        workers=0,
        max_steps=args.max_steps,
        statuses=("ok", "stationary") if args.stationary else ("ok",),
        photometric=args.photometric,
        seed=seed,
        val_fraction=VAL_FRACTION,
    )


def video_sets(store: str, label_version: str, val_fraction: float, names: dict[str, str]) -> dict:
    """The training and validation videos `train` will use: its own split, by video hash."""
    table = open_store(store).labels(label_version)
    ok = [v for v, s in zip(table["video_id"].to_pylist(), table["status"].to_pylist()) if s == "ok"]
    split = split_by_video(ok, val_fraction)
    return {
        "train": sorted(names.get(video, video) for video in split.train),
        "validation": sorted(names.get(video, video) for video in split.val),
        "val_is_train": split.val_is_train,
        "train_ids": sorted(split.train),
    }


def same_recipe(previous: dict, config: TrainConfig, label_version: str, videos: dict) -> bool:
    """A finished run `--resume` keeps: the same recipe (its run folder aside: arch, init, size,
    epochs, seed...) on the same labels and the same training videos."""
    recipe = {key: value for key, value in config.to_dict().items() if key != "run_dir"}
    before = {key: value for key, value in previous.get("train_config", {}).items() if key != "run_dir"}
    versions = {epoch.get("label_version") for epoch in previous.get("epochs", [])}
    return (
        json.loads(json.dumps(before, default=str)) == json.loads(json.dumps(recipe, default=str))
        and versions == {label_version}
        and previous.get("videos", {}).get("train_ids") == videos["train_ids"]
    )


def train_and_score(args: argparse.Namespace, config: TrainConfig, truth_dir: Path) -> dict:
    """One training run and its --truth evaluation."""
    import torch

    torch.set_num_threads(args.threads)
    store, run_dir = config.store, Path(config.run_dir)
    started = time.perf_counter()
    result = train(config, progress=False)
    train_seconds = time.perf_counter() - started
    metrics = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    # The last epoch's weights: the validation video (one, by hash) is not the held-out truth.
    checkpoint = Path(result.last_checkpoint)
    started = time.perf_counter()
    evaluation = evaluate_masks(
        MaskEvalConfig(
            truth_dir=truth_dir,
            store=store,
            checkpoint=checkpoint,
            device="cpu",
            json_path=run_dir / "evaluation.json",
        )
    )
    steps_per_epoch = [int(np.ceil(epoch["train_images"] / config.batch_size)) for epoch in metrics]
    steps = sum(steps_per_epoch)
    return {
        "train_config": config.to_dict(),
        "train_seconds": train_seconds,
        "epoch_seconds": [epoch["seconds"] for epoch in metrics],
        "steps_per_epoch": steps_per_epoch[-1] if steps_per_epoch else 0,
        "seconds_per_step": sum(epoch["seconds"] for epoch in metrics) / max(steps, 1),
        "eval_seconds": time.perf_counter() - started,
        "epochs": metrics,
        "checkpoint": str(checkpoint),
        "evaluation": evaluation.summary,
    }


def cell(value) -> str:
    return "-" if value is None else f"{value:.3f}"


def run_table(run: dict, diagnostic: dict) -> list[str]:
    summary = run["evaluation"]
    mean_mask, ribbon = summary["baselines"]["mean_mask"], summary["baselines"]["straight_ribbon"]
    lines = [
        "| clip (held out) | frames | model | mean mask | straight ribbon | mean mask > eps |",
        "|---|---|---|---|---|---|",
    ]
    for video, values in summary["per_video"].items():
        lines.append(
            f"| {video} | {values['frames']} | {cell(values['soft_iou'])} "
            f"| {cell(mean_mask['per_video'].get(video, {}).get('soft_iou'))} "
            f"| {cell(ribbon['per_video'].get(video, {}).get('soft_iou'))} | {cell(diagnostic.get(video))} |"
        )
    lines.append(
        f"| all | {summary['frames']} | {cell(summary['soft_iou'])} | {cell(mean_mask['soft_iou'])} "
        f"| {cell(ribbon['soft_iou'])} | {cell(diagnostic.get('all'))} |"
    )
    return lines


def over_seeds(runs: dict[str, dict]) -> dict[str, dict[str, dict]]:
    """Per variant and held-out clip (and `all`): the Soft IoU's mean, min and max over seeds."""
    scores: dict[str, dict[str, list[float]]] = {}
    for key, run in runs.items():
        summary = run["evaluation"]
        per_clip = {video: values["soft_iou"] for video, values in summary["per_video"].items()}
        for video, value in (per_clip | {"all": summary["soft_iou"]}).items():
            scores.setdefault(key.split("/")[0], {}).setdefault(video, []).append(value)
    return {
        name: {
            video: {"mean": float(np.mean(values)), "min": min(values), "max": max(values), "values": values}
            for video, values in clips.items()
        }
        for name, clips in scores.items()
    }


def baselines_of(runs: dict[str, dict], name: str, diagnostics: dict, store_key: str) -> dict:
    """Per clip (and `all`): the three baselines of the store variant `name` trained on."""
    run = next(run for key, run in runs.items() if key.split("/")[0] == name)
    summary = run["evaluation"]["baselines"]
    result = {}
    for clip in [*run["evaluation"]["per_video"], "all"]:
        result[clip] = {
            kind: summary[kind]["soft_iou"]
            if clip == "all"
            else summary[kind]["per_video"].get(clip, {}).get("soft_iou")
            for kind in ("mean_mask", "straight_ribbon")
        } | {"mean_mask_above_eps": diagnostics[store_key].get(clip)}
    return result


BASELINE_NAMES = {
    "mean_mask": "mean mask",
    "straight_ribbon": "straight ribbon",
    "mean_mask_above_eps": "mean mask > eps",
}


def apart_line(figures: dict, name: str, variant: Variant, base: dict, clip: str) -> str:
    """Does `name`'s min over seeds on `clip` beat the three baselines and its random-init
    counterpart's max (then its seeds are apart from them), and the max of each `versus` variant?"""
    low, seeds = figures[name][clip]["min"], len(figures[name][clip]["values"])
    baselines = [
        (f"{BASELINE_NAMES[kind]} {value:.3f}", low > value)
        for kind, value in base.get(clip, {}).items()
        if value is not None
    ]
    ran = [other for other in [variant.counterpart, *variant.versus] if other in figures]
    missing = [other for other in [variant.counterpart, *variant.versus] if other and other not in figures]
    others = [
        (f"{other} max {figures[other][clip]['max']:.3f}", low > figures[other][clip]["max"]) for other in ran
    ]
    counterpart = variant.counterpart if variant.counterpart in figures else None
    verdict = all(ok for _, ok in baselines) and (
        counterpart is None or low > figures[counterpart][clip]["max"]
    )
    text = f"- {name}: min {low:.3f} over {seeds} seed(s); beats " + ", ".join(
        f"{label} {'yes' if ok else 'no'}" for label, ok in baselines + others
    )
    if missing:
        text += f"; not run: {', '.join(missing)}"
    against = "the baselines" + (f" and {counterpart}" if counterpart else "")
    return (
        text
        + f" -> {'APART from' if verdict else 'not apart from'} {against}"
        + (" (one seed: no range)" if seeds < 2 else "")
    )


def summary_lines(results: dict, variants: dict[str, Variant]) -> list[str]:
    """The final markdown: a table per held-out clip, the ranges-apart lines, the best on KITTI."""
    figures = results["over_seeds"]
    ran = [name for name in variants if name in figures]
    if not ran:
        return []
    lines = []
    bases = {
        name: baselines_of(
            results["runs"],
            name,
            results["diagnostic_mean_mask_above_eps"],
            results["variants"][name]["store"],
        )
        for name in ran
    }
    clips = list(next(iter(figures.values())))
    for clip in clips:
        lines += [
            "",
            f"**{clip}** (Soft IoU; mean [min, max] over seeds)",
            "",
            "| variant | arch | init | size | epochs | trained on | seeds | model "
            "| mean mask | straight ribbon | mean mask > eps |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for name in ran:
            info, value, base = results["variants"][name], figures[name].get(clip), bases[name].get(clip, {})
            model = "-" if value is None else f"{value['mean']:.3f} [{value['min']:.3f}, {value['max']:.3f}]"
            init = "ImageNet" if info["pretrained"] else "random"
            seeds = len(value["values"]) if value else 0
            lines.append(
                f"| {name} | {info['arch']} | {init} | {info['size']} | {info['epochs']} "
                f"| {', '.join(info['videos']['train'])} | {seeds} | {model} | {cell(base.get('mean_mask'))} "
                f"| {cell(base.get('straight_ribbon'))} | {cell(base.get('mean_mask_above_eps'))} |"
            )
    lines += ["", f"Ranges apart on {KITTI_TEST_NAME} (a variant's min over seeds against each value):", ""]
    lines += [apart_line(figures, name, variants[name], bases[name], KITTI_TEST_NAME) for name in ran]
    best = max(ran, key=lambda name: figures[name][KITTI_TEST_NAME]["mean"])
    others = [name for name in ran if name != best]
    runner = max(others, key=lambda name: figures[name][KITTI_TEST_NAME]["mean"]) if others else None
    line = f"\nBest mean on {KITTI_TEST_NAME}: {best} ({figures[best][KITTI_TEST_NAME]['mean']:.3f})"
    if runner is not None:
        separated = figures[best][KITTI_TEST_NAME]["min"] > figures[runner][KITTI_TEST_NAME]["max"]
        line += (
            f"; runner-up {runner} ({figures[runner][KITTI_TEST_NAME]['mean']:.3f}),"
            f" ranges {'apart' if separated else 'overlap'}"
        )
    if min(len(figures[name][KITTI_TEST_NAME]["values"]) for name in ran) < 2:
        line += " (fewer than 2 seeds for some variant: a range of one run decides nothing)"
    return lines + [line]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--work", type=Path, default=None, help="keep store, clips and runs here (default: temp)"
    )
    parser.add_argument(
        "--kitti-train", default="300:801", help="KITTI-03 frames START:STOP labeled, trained on"
    )
    parser.add_argument("--kitti-test", default="0:250", help="KITTI-03 held-out frames START:STOP")
    parser.add_argument("--synth-frames", type=int, default=150, help="frames per synthetic clip")
    parser.add_argument("--synth-test-every", type=int, default=2, help="every n-th held-out synthetic frame")
    parser.add_argument("--skip-udacity", action="store_true")
    parser.add_argument(
        "--skip-synth", action="store_true", help="neither label nor train on the rendered training clips"
    )
    parser.add_argument(
        "--variants", default="all", help=f"comma list of {', '.join(VARIANTS)} (default: all)"
    )
    parser.add_argument(
        "--size", default="320x96", help="base training WxH, multiples of 32 (KITTI is 3.3:1)"
    )
    parser.add_argument(
        "--epochs", type=int, default=10, help="epochs of a 320x96 variant (640x192: 0.4 of it)"
    )
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument(
        "--label-size", default="native", help="WxH the clips are labeled at (smoke runs; default native)"
    )
    parser.add_argument("--max-steps", type=int, default=None, help="cap batches per epoch (smoke runs)")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="torch threads")
    parser.add_argument("--seeds", default="0,1", help="comma list: each variant once per seed")
    parser.add_argument(
        "--stationary", action="store_true", help="also train on stationary frames (empty masks)"
    )
    parser.add_argument(
        "--photometric", type=float, default=TrainConfig.photometric, help="jitter strength, 0 off"
    )
    parser.add_argument("--label-only", action="store_true", help="stop after labeling and writing the truth")
    add_json_argument(parser, __file__)
    parser.add_argument(
        "--resume",
        action="store_true",
        help="keep the runs --json already holds that used the same recipe on the same labels",
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    variants = effective_variants(args)
    seeds = [int(value) for value in args.seeds.split(",")]
    check_split(args, LabelConfig().horizon_frames)

    work = args.work or Path(tempfile.mkdtemp(prefix="ghost-learn-real-"))
    work.mkdir(parents=True, exist_ok=True)
    store = str((work / STORES["all"]).resolve())
    started = time.perf_counter()
    labeled = label_store(store, label_inputs(args, work), parse_size(args.label_size))
    label_seconds = time.perf_counter() - started
    names = {entry["video_id"]: name for name, entry in labeled.items()}
    foreign = sorted(set(open_store(store).videos()) - set(names))
    if foreign:  # they would be trained on, and keep the latest label version from being complete
        raise SystemExit(f"{store} also holds {', '.join(foreign)} (an older run?): use a fresh --work")
    real = {entry["video_id"] for name, entry in labeled.items() if name not in SYNTH_TRAIN}
    stores = {"all": store}
    if any(not variant.synth for variant in variants.values()):
        stores["real"] = subset_store(store, work / STORES["real"], real)
    truth_dir = work / "truth"
    truth_frames = write_truth(args, truth_dir, work)
    eps = LossConfig().eps
    diagnostics = {key: loss_optimal_constant(uri, truth_dir, eps) for key, uri in stores.items()}
    print(
        f"labeled in {label_seconds:.0f}s; truth frames {truth_frames}; mean mask > eps {diagnostics}",
        flush=True,
    )
    if args.label_only:
        return

    label_version = open_store(store).latest_version()
    test_start, test_stop = kitti_range(args.kitti_test)
    videos = {key: video_sets(uri, label_version, VAL_FRACTION, names) for key, uri in stores.items()}
    for key, split in videos.items():
        trains, validates = ", ".join(split["train"]), ", ".join(split["validation"])
        print(f"store {key}: trains on {trains}; validates on {validates}")
    results = {
        "settings": {
            key: str(value) if isinstance(value, Path) else value for key, value in vars(args).items()
        },
        "split": {
            "kitti_train_frames": f"{args.kitti_train} labeled by ghost (the last "
            f"{LabelConfig().horizon_frames} have no future: no_future, not trained on)",
            "kitti_test_frames": f"{test_start}-{test_stop - 1} (GT-pose truth)",
            "synth_test": list(SYNTH_TEST),
        },
        "labeled": labeled,
        "label_seconds": label_seconds,
        "label_version": label_version,
        "stores": stores,
        "truth_frames": truth_frames,
        "diagnostic_mean_mask_above_eps": diagnostics,
        "epoch_timing_s_per_step_min_median": EPOCH_TIMING,
        "variants": {},
        "runs": {},
    }
    finished = json.loads(args.json.read_text()).get("runs", {}) if args.resume and args.json.exists() else {}
    # Seed by seed, so an interrupted sweep keeps every variant of the seeds it finished.
    for seed in seeds:
        for name, variant in variants.items():
            store_key = "all" if variant.synth else "real"
            key = f"{name}/seed{seed}"
            run_dir = work / "runs" / f"{name}-seed{seed}-{time.strftime('%Y%m%d-%H%M%S')}"
            config = train_config(args, stores[store_key], run_dir, variant, seed)
            results["variants"][name] = {
                "arch": variant.arch,
                "pretrained": variant.pretrained,
                "size": "x".join(str(v) for v in config.size),
                "epochs": config.epochs,
                "synth": variant.synth,
                "store": store_key,
                "videos": videos[store_key],
                "counterpart": variant.counterpart,
                "versus": list(variant.versus),
            }
            if key in finished and same_recipe(finished[key], config, label_version, videos[store_key]):
                results["runs"][key] = finished[key] | {"resumed_from": str(args.json)}
                print(f"\n{key}: kept from {args.json} (same recipe and labels)")
                continue
            run = train_and_score(args, config, truth_dir)
            run |= {"variant": name, "videos": videos[store_key], "command": command()}
            results["runs"][key] = run
            init = "ImageNet" if variant.pretrained else "random"
            epochs = ", ".join(f"{seconds:.0f}" for seconds in run["epoch_seconds"])
            print(
                f"\n{name} (seed {seed}): {variant.arch}, {init} init, {config.epochs} epochs at"
                f" {results['variants'][name]['size']}, batch {config.batch_size}, {run['steps_per_epoch']}"
                f" steps/epoch, trained on {', '.join(videos[store_key]['train'])};"
                f" train {run['train_seconds']:.0f}s (epochs {epochs} s,"
                f" {run['seconds_per_step']:.2f} s/step), eval {run['eval_seconds']:.0f}s"
            )
            print("\n".join(run_table(run, diagnostics[store_key])), flush=True)
            results["over_seeds"] = over_seeds(results["runs"])
            write_results(args.json, results, started)
    results["over_seeds"] = over_seeds(results["runs"])
    for name, figures in results["over_seeds"].items():
        print(
            f"{name}: "
            + ", ".join(
                f"{video} {value['mean']:.3f} ({value['min']:.3f}-{value['max']:.3f})"
                for video, value in figures.items()
            )
            + f" over {len(next(iter(figures.values()))['values'])} seed(s)"
        )
    results["summary_markdown"] = summary_lines(results, variants)
    print("\n".join(results["summary_markdown"]))
    write_results(args.json, results, started)
    print(f"wrote {args.json} ({results['total_seconds']:.0f}s in all; work folder {work})")


def write_results(path: Path, results: dict, started: float) -> None:
    results["total_seconds"] = time.perf_counter() - started
    write_json(path, results)


if __name__ == "__main__":
    main()
