"""`ghost eval-gt` and `ghost evaluate`: Soft IoU on OpenLaneV2 reachability ground truth, or
against a folder of truth masks (`--truth`) beside the training store's baselines."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

# Options that only OpenLaneV2 ground truth reads (the truth masks have their own size).
OPENLANEV2_ONLY = ("split", "size", "data_dict", "report")
TRUTH_ONLY = ("store", "label_version")


def _add_common(parser: argparse.ArgumentParser, root: argparse._ActionsContainer | None = None) -> None:
    (root or parser).add_argument(
        "--openlanev2",
        required=root is None,
        type=Path,
        metavar="ROOT",
        help="OpenLaneV2 root holding [split]/[segment]/info/[timestamp].json",
    )
    parser.add_argument("--split", default=None, help="split folder under ROOT (default val)")
    parser.add_argument(
        "--size",
        default=None,
        metavar="WxH",
        help="render ground truth at this size (camera intrinsics rescaled)",
    )
    parser.add_argument(
        "--data-dict",
        type=Path,
        default=None,
        metavar="JSON",
        help="split list limiting the frames (default: ROOT/data_dict_subset_B.json "
        "when present, else every segment of the split)",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval-gt",
        help="write OpenLaneV2 reachability ground-truth masks",
        description="Writes OUT/<timestamp>.png (0/255) per usable frame, plus OUT/index.json and "
        "OUT/index.csv (reachable lanes per frame, speed, budget, skipped frames).",
    )
    _add_common(parser)
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.set_defaults(func=run_eval_gt)

    parser = subparsers.add_parser(
        "evaluate",
        help="Soft IoU of predictions against OpenLaneV2 ground truth or a folder of truth masks",
        description="Scores 8-bit probability PNGs or a checkpoint. --openlanev2: against reachability "
        "ground truth (<timestamp>.png; CAM_FRONT images), overall and on frames with >= 4 reachable "
        "lanes. --truth: against 0/255 masks in the `ghost export` layout (DIR/<video>/masks/<frame>.png; "
        "predictions PRED/<video>/<frame>.png; images DIR/<video>/frames/ from `ghost export --frames`), "
        "with the mean training mask and a straight-ahead ribbon of --store as baselines.",
    )
    truth = parser.add_mutually_exclusive_group(required=True)
    _add_common(parser, truth)
    truth.add_argument(
        "--truth", type=Path, metavar="DIR", help="folder of 0/255 truth masks (ghost export layout)"
    )
    parser.add_argument(
        "--store",
        default=None,
        metavar="URI",
        help="with --truth (required): the training store whose labels give the baselines",
    )
    parser.add_argument(
        "--label-version",
        default=None,
        help="with --truth: store label version for the baselines (default: latest complete)",
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--predictions",
        type=Path,
        metavar="DIR",
        help="folder of 8-bit probability PNGs named like the ground truth",
    )
    source.add_argument("--checkpoint", type=Path, metavar="CKPT", help="a ghost train checkpoint")
    parser.add_argument(
        "--device", default="auto", help="model device for --checkpoint (default %(default)s)"
    )
    parser.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the metrics JSON here")
    parser.add_argument(
        "--report",
        type=Path,
        default=None,
        metavar="DIR",
        help="write report.md, per_frame.csv and best/worst overlays here",
    )
    parser.set_defaults(func=run_evaluate)


def _ground_truth_config(args: argparse.Namespace):
    from ghost_tasks.evaluate import GroundTruthConfig

    return GroundTruthConfig(split=args.split) if args.split else GroundTruthConfig()


def _size(args: argparse.Namespace) -> tuple[int, int] | None:
    from ghost_tasks.config import parse_size

    return parse_size(args.size) if args.size else None


def run_eval_gt(args: argparse.Namespace) -> int:
    from ghost_tasks.evaluate import GroundTruthExportConfig, export_ground_truth

    result = export_ground_truth(
        GroundTruthExportConfig(
            args.openlanev2, args.out, _size(args), args.data_dict, _ground_truth_config(args)
        )
    )
    print(f"{result.frames} masks, {result.skipped} frames skipped -> {result.index_path}")
    return 0


def _refuse_options(args: argparse.Namespace, names: tuple[str, ...], mode: str) -> None:
    given = [f"--{name.replace('_', '-')}" for name in names if getattr(args, name) is not None]
    if given:
        from ghost_tasks.errors import GhostError

        raise GhostError(f"{', '.join(given)} do(es) not apply to {mode}")


def run_evaluate(args: argparse.Namespace) -> int:
    from ghost_tasks.evaluate import EvalConfig, evaluate

    if args.truth is not None:
        return run_evaluate_truth(args)
    _refuse_options(args, TRUTH_ONLY, "--openlanev2")

    result = evaluate(
        EvalConfig(
            openlanev2_root=args.openlanev2,
            predictions_dir=args.predictions,
            checkpoint=args.checkpoint,
            json_path=args.json,
            report_dir=args.report,
            size=_size(args),
            data_dict=args.data_dict,
            device=args.device,
            ground_truth=_ground_truth_config(args),
        )
    )
    keys = ("soft_iou", "soft_iou_multilane", "frames", "frames_multilane", "skipped", "missing_predictions")
    print(json.dumps({key: result.summary[key] for key in keys}))
    return 0


def run_evaluate_truth(args: argparse.Namespace) -> int:
    from ghost_cli.arguments import store_uri_argument
    from ghost_tasks.errors import GhostError
    from ghost_tasks.evaluate import MaskEvalConfig, evaluate_masks, headline

    _refuse_options(args, OPENLANEV2_ONLY, "--truth (masks are scored at their own size)")
    if args.store is None:
        raise GhostError("--truth needs --store URI: the training store whose labels give the baselines")
    try:
        store = store_uri_argument(args.store)
    except argparse.ArgumentTypeError as error:
        raise GhostError(str(error)) from None
    result = evaluate_masks(
        MaskEvalConfig(
            truth_dir=args.truth,
            store=store,
            predictions_dir=args.predictions,
            checkpoint=args.checkpoint,
            label_version=args.label_version,
            json_path=args.json,
            device=args.device,
        )
    )
    figures = headline(result.summary)
    figures["baselines"] = {name: values["soft_iou"] for name, values in result.baselines.items()}
    print(json.dumps(figures))
    return 0
