"""`ghost eval-gt` and `ghost evaluate`: OpenLaneV2 reachability ground truth and Soft IoU."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--openlanev2", required=True, type=Path, metavar="ROOT",
                        help="OpenLaneV2 root holding [split]/[segment]/info/[timestamp].json")
    parser.add_argument("--split", default="val", help="split folder under ROOT (default %(default)s)")
    parser.add_argument("--size", default=None, metavar="WxH",
                        help="render ground truth at this size (camera intrinsics rescaled)")
    parser.add_argument("--data-dict", type=Path, default=None, metavar="JSON",
                        help="split list limiting the frames (default: ROOT/data_dict_subset_B.json "
                        "when present, else every segment of the split)")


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
        help="Soft IoU of predictions against OpenLaneV2 reachability ground truth",
        description="Scores 8-bit probability PNGs (<timestamp>.png) or a checkpoint run on the "
        "CAM_FRONT images: Soft IoU overall and on frames with >= 4 reachable lanes.",
    )
    _add_common(parser)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--predictions", type=Path, metavar="DIR", help="folder of <timestamp>.png probabilities")
    source.add_argument("--checkpoint", type=Path, metavar="CKPT", help="a ghost train checkpoint")
    parser.add_argument("--device", default="auto", help="model device for --checkpoint (default %(default)s)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the metrics JSON here")
    parser.add_argument("--report", type=Path, default=None, metavar="DIR",
                        help="write report.md, per_frame.csv and best/worst overlays here")
    parser.set_defaults(func=run_evaluate)


def _ground_truth_config(args: argparse.Namespace):
    from ghost_tasks.evaluate import GroundTruthConfig

    return GroundTruthConfig(split=args.split)


def _size(args: argparse.Namespace) -> tuple[int, int] | None:
    from ghost_tasks.config import parse_size

    return parse_size(args.size) if args.size else None


def run_eval_gt(args: argparse.Namespace) -> int:
    from ghost_tasks.evaluate import GroundTruthExportConfig, export_ground_truth

    result = export_ground_truth(
        GroundTruthExportConfig(args.openlanev2, args.out, _size(args), args.data_dict, _ground_truth_config(args))
    )
    print(f"{result.frames} masks, {result.skipped} frames skipped -> {result.index_path}")
    return 0


def run_evaluate(args: argparse.Namespace) -> int:
    from ghost_tasks.evaluate import EvalConfig, evaluate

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
