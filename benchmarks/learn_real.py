"""Does a network trained on ghost labels of real footage find the path on unseen real footage?

Labels the real clips under ../shared/data (KITTI-03's first frames, the Udacity highway clip,
the KITTI forward excerpt) plus rendered synthetic clips into one store with the product path
(`ghost_tasks.pipeline.label_video`, what `ghost label` runs), trains UNet-ResNet34 from scratch
on CPU (random init: nothing is downloaded), and scores it with `ghost evaluate --truth`
(`ghost_tasks.evaluate.evaluate_masks`) against truth drawn from ground-truth poses, not from
ghost labels: KITTI-03 frames after the training part (GT poses, K, 1.65 m) and a held-out
synthetic clip (its rendered truth), beside both store baselines (mean mask, straight ribbon).

Why the KITTI test frames are 200-249 and not 250-299: the excerpt ends at frame 299, so only
frames 0-249 have the 5 s (50-frame) future a truth mask needs. Training labels frames
0-(train-1); the last 50 of those have no future and are not trained on (status no_future).

    .venv/bin/python benchmarks/learn_real.py --work /tmp/lr_work      # the docs/training.md table
    .venv/bin/python benchmarks/learn_real.py --epochs 1 --kitti-train-frames 70 \\
        --kitti-test 130:134 --synth-frames 70 --skip-udacity --skip-forward --size 160x64   # smoke
Prints a table and writes benchmarks/results/learn_real.json. `--work DIR` keeps the store,
so a second run (another --stationary / --photometric) reuses the labels. `--ablations --seeds
0,1` trains each variant once per seed (seed by seed, the JSON rewritten after every run) and
prints each variant's Soft IoU over the seeds: one random-init run does not decide a default.
`--resume` keeps the runs the JSON already holds with the same recipe on the same labels, so a
stopped sweep goes on where it was.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import KITTI, RESULTS, UDACITY, kitti_folder, kitti_truth, synthetic_clip  # noqa: E402
from ghost_tasks.config import LabelConfig  # noqa: E402
from ghost_tasks.evaluate import MaskEvalConfig, evaluate_masks  # noqa: E402
from ghost_tasks.evaluate.baselines import store_baselines  # noqa: E402
from ghost_tasks.evaluate.metrics import binary_from_mask, mean_or_none, soft_iou  # noqa: E402
from ghost_tasks.train import LossConfig, ModelConfig, TrainConfig, train  # noqa: E402
from storage import open_store  # noqa: E402

FORWARD = ROOT.parent / "shared" / "data" / "kitti_forward_straight" / "image_l"
# Training clips rendered by `ghost synth`: a turn each way, one with a stop (stationary frames).
SYNTH_TRAIN = {
    "synth_left": dict(turn="left", seed=11),
    "synth_right_stop": dict(turn="right", seed=12, stop_frames=25),
}
SYNTH_TEST = {"synth_heldout_s": dict(turn="s", seed=13)}  # never labeled, never trained on
KITTI_TEST_NAME = "kitti_03_heldout"


def label_inputs(args: argparse.Namespace, work: Path) -> list[tuple[str, Path]]:
    """(name, source) of everything to label: KITTI frames 0..N-1 as a folder, the clips as files."""
    kitti = work / "kitti_03_train"
    if not kitti.is_dir():  # a re-run with --work reuses the folder (and its labels)
        kitti_folder(kitti, args.kitti_train_frames)
    inputs = [("kitti_03_train", kitti)]
    if not args.skip_udacity:
        inputs.append(("udacity", UDACITY))
    if not args.skip_forward:
        inputs.append(("kitti_forward_straight", FORWARD))
    for name, settings in SYNTH_TRAIN.items():
        clip = work / "synth" / name
        if not (clip / "video.mp4").is_file():
            synthetic_clip(clip, frames=args.synth_frames, **settings)
        inputs.append((name, clip / "video.mp4"))
    return inputs


def label_store(store: str, inputs: list[tuple[str, Path]]) -> dict:
    """Label every input into `store` (a re-run finds them labeled and reuses them)."""
    from ghost_tasks.pipeline import label_video

    config = LabelConfig()
    config = dataclasses.replace(config, frames=dataclasses.replace(config.frames, size=None))  # native size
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


def write_truth(args: argparse.Namespace, truth_dir: Path, work: Path) -> dict[str, int]:
    """The held-out truth in the `ghost export` layout: masks from GT poses, frames beside them."""
    start, stop = (int(value) for value in args.kitti_test.split(":"))
    horizon = LabelConfig().horizon_frames
    kitti = kitti_truth(stop + horizon, horizon)
    folder = truth_dir / KITTI_TEST_NAME
    for sub in ("masks", "frames"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    for index in range(start, stop):
        cv2.imwrite(str(folder / "masks" / f"{index:06d}.png"), kitti[index])
        link = folder / "frames" / f"{index:06d}.png"
        if not link.exists():
            link.symlink_to(KITTI / "image_0" / f"{index:06d}.png")
    counts = {KITTI_TEST_NAME: stop - start}
    for name, settings in SYNTH_TEST.items():
        clip = work / "synth" / name
        if not (clip / "video.mp4").is_file():
            synthetic_clip(clip, frames=args.synth_frames, **settings)
        folder = truth_dir / name
        (folder / "frames").mkdir(parents=True, exist_ok=True)
        (folder / "masks").mkdir(exist_ok=True)
        capture = cv2.VideoCapture(str(clip / "video.mp4"))
        truth_names = {path.name for path in (clip / "masks").glob("*.png")}
        index, kept = 0, 0
        while True:
            ok, image = capture.read()
            if not ok:
                break
            name_png = f"{index:06d}.png"
            if name_png in truth_names and index % args.synth_test_every == 0:
                cv2.imwrite(str(folder / "frames" / name_png), image)
                (folder / "masks" / name_png).write_bytes((clip / "masks" / name_png).read_bytes())
                kept += 1
            index += 1
        capture.release()
        counts[name] = kept
    return counts


def loss_optimal_constant(store: str, truth_dir: Path, eps: float) -> dict:
    """Diagnostic: the image-blind prediction the asymmetric loss itself prefers.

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
    return {video: mean_or_none(values) for video, values in per_video.items()}


def train_config(args: argparse.Namespace, store: str, run_dir: Path, variant: dict) -> TrainConfig:
    """The recipe of one run of `variant` (statuses, photometric, seed)."""
    width, height = (int(v) for v in args.size.split("x"))
    return TrainConfig(
        store=store,
        run_dir=str(run_dir),
        model=ModelConfig(pretrained=False),  # from scratch: no ImageNet download on this machine
        epochs=args.epochs,
        size=(width, height),
        batch_size=args.batch_size,
        device="cpu",
        workers=0,
        max_steps=args.max_steps,
        statuses=variant["statuses"],
        photometric=variant["photometric"],
        seed=variant["seed"],
    )


def same_recipe(previous: dict, config: TrainConfig, label_version: str) -> bool:
    """A finished run `--resume` keeps: the same recipe (its run folder aside) on the same labels."""
    recipe = {key: value for key, value in config.to_dict().items() if key != "run_dir"}
    before = {key: value for key, value in previous.get("train_config", {}).items() if key != "run_dir"}
    versions = {epoch.get("label_version") for epoch in previous.get("epochs", [])}
    return json.loads(json.dumps(before, default=str)) == json.loads(json.dumps(recipe, default=str)) and (
        versions == {label_version}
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
    # The last epoch's weights: with a handful of epochs the val split (one video, by hash) is noisy.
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
    return {
        "train_config": config.to_dict(),
        "train_seconds": train_seconds,
        "eval_seconds": time.perf_counter() - started,
        "epochs": metrics,
        "checkpoint": str(checkpoint),
        "evaluation": evaluation.summary,
    }


def table(run: dict, diagnostic: dict) -> list[str]:
    summary = run["evaluation"]
    mean_mask, ribbon = summary["baselines"]["mean_mask"], summary["baselines"]["straight_ribbon"]

    def cell(value) -> str:
        return "-" if value is None else f"{value:.3f}"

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
        f"| {cell(ribbon['soft_iou'])} | |"
    )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--work", type=Path, default=None, help="keep store, clips and runs here (default: temp)"
    )
    parser.add_argument("--kitti-train-frames", type=int, default=200, help="KITTI-03 frames 0..N-1 labeled")
    parser.add_argument("--kitti-test", default="200:250", help="KITTI-03 held-out frames START:STOP")
    parser.add_argument("--synth-frames", type=int, default=150, help="frames per synthetic clip")
    parser.add_argument("--synth-test-every", type=int, default=2, help="every n-th held-out synthetic frame")
    parser.add_argument("--skip-udacity", action="store_true")
    parser.add_argument("--skip-forward", action="store_true")
    parser.add_argument("--size", default="320x96", help="training WxH, multiples of 32 (KITTI is 3.3:1)")
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--max-steps", type=int, default=None, help="cap batches per epoch (smoke runs)")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="torch threads")
    parser.add_argument(
        "--seeds", default=str(TrainConfig.seed), help="comma list: each variant once per seed"
    )
    parser.add_argument(
        "--stationary", action="store_true", help="also train on stationary frames (empty masks)"
    )
    parser.add_argument(
        "--photometric", type=float, default=TrainConfig.photometric, help="jitter strength, 0 off"
    )
    parser.add_argument(
        "--ablations",
        action="store_true",
        help="also train with stationary frames on and with jitter off (same settings otherwise)",
    )
    parser.add_argument("--label-only", action="store_true", help="stop after labeling and writing the truth")
    parser.add_argument("--json", type=Path, default=RESULTS / "learn_real.json")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="keep the runs --json already holds that used the same recipe on the same labels",
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")

    work = args.work or Path(tempfile.mkdtemp(prefix="ghost-learn-real-"))
    work.mkdir(parents=True, exist_ok=True)
    store = str((work / "store").resolve())
    started = time.perf_counter()
    labeled = label_store(store, label_inputs(args, work))
    label_seconds = time.perf_counter() - started
    truth_dir = work / "truth"
    truth_frames = write_truth(args, truth_dir, work)
    diagnostic = loss_optimal_constant(store, truth_dir, LossConfig().eps)
    print(
        f"labeled in {label_seconds:.0f}s; truth frames {truth_frames}; mean mask > eps {diagnostic}",
        flush=True,
    )
    if args.label_only:
        return

    base = {"statuses": ("ok", "stationary") if args.stationary else ("ok",), "photometric": args.photometric}
    variants = {"main": base}
    if args.ablations:
        variants["stationary_on" if not args.stationary else "stationary_off"] = {
            **base,
            "statuses": ("ok",) if args.stationary else ("ok", "stationary"),
        }
        variants["jitter_off" if args.photometric > 0 else "jitter_on"] = {
            **base,
            "photometric": 0.0 if args.photometric > 0 else TrainConfig.photometric,
        }
    results = {
        "settings": {
            key: str(value) if isinstance(value, Path) else value for key, value in vars(args).items()
        },
        "command": " ".join(sys.argv),
        "labeled": labeled,
        "label_seconds": label_seconds,
        "truth_frames": truth_frames,
        "diagnostic_mean_mask_above_eps": diagnostic,
        "runs": {},
    }
    finished = json.loads(args.json.read_text()).get("runs", {}) if args.resume and args.json.exists() else {}
    label_version = open_store(store).latest_version()
    # Seed by seed, so an interrupted sweep keeps every variant of the seeds it finished.
    for seed in [int(value) for value in args.seeds.split(",")]:
        for name, variant in variants.items():
            key = f"{name}/seed{seed}"
            run_dir = work / "runs" / f"{name}-seed{seed}-{time.strftime('%Y%m%d-%H%M%S')}"
            config = train_config(args, store, run_dir, variant | {"seed": seed})
            if key in finished and same_recipe(finished[key], config, label_version):
                results["runs"][key] = finished[key] | {"resumed_from": str(args.json)}
                print(f"\n{key}: kept from {args.json} (same recipe and labels)")
                continue
            run = train_and_score(args, config, truth_dir)
            results["runs"][key] = run
            print(
                f"\n{name} (seed {seed}): statuses {','.join(variant['statuses'])}, "
                f"photometric {variant['photometric']}, {args.epochs} epochs at {args.size}, "
                f"train {run['train_seconds']:.0f}s"
            )
            print("\n".join(table(run, diagnostic)), flush=True)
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
    write_results(args.json, results, started)
    print(f"wrote {args.json} ({results['total_seconds']:.0f}s in all; work folder {work})")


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


def write_results(path: Path, results: dict, started: float) -> None:
    results["total_seconds"] = time.perf_counter() - started
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(".json.partial")
    partial.write_text(json.dumps(results, indent=2, default=str))
    partial.replace(path)  # whole or not at all


if __name__ == "__main__":
    main()
