"""`ghost label` and `ghost export`."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from dataclasses import replace

from ghost_tasks.config import CAMERA_MODEL_CHOICES, FramesConfig, LabelConfig, parse_size
from ghost_tasks.errors import GhostError

logger = logging.getLogger(__name__)


def store_uri_argument(text: str) -> str:
    """argparse `type`: the store's absolute identity (local paths resolved here, at the edge)."""
    from storage.names import resolve_store_uri

    try:
        return resolve_store_uri(text)
    except GhostError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def add_store_argument(parser: argparse.ArgumentParser) -> None:
    from storage.names import default_store_uri

    parser.add_argument("--store", type=store_uri_argument, default=default_store_uri(),
                        help="store URI (default: $GHOST_STORE or ./data/store)")


def register(subparsers) -> None:
    label = subparsers.add_parser("label", help="label videos or image folders into the store")
    label.add_argument("inputs", nargs="+", metavar="INPUT", help="video files or image folders (any fsspec URL)")
    add_store_argument(label)
    label.add_argument("--size", default="1280x720", help="WxH box to fit frames in, or 'native' (default 1280x720)")
    label.add_argument("--fps", type=float, default=10.0, help="sampling rate (default 10)")
    label.add_argument("--source-fps", type=float, default=10.0, help="frame rate of image folders (default 10)")
    label.add_argument("--chunk-frames", type=int, default=FramesConfig.chunk_frames,
                       help=f"frames each SfM work unit labels (default {FramesConfig.chunk_frames}, docs/labeling.md)")
    label.add_argument("--frame-format", choices=("jpeg", "png"), default=FramesConfig.image_format,
                       help=f"how frames are stored (default {FramesConfig.image_format}, quality {FramesConfig.jpeg_quality})")
    label.add_argument("--mapper", choices=("incremental", "global"), default="incremental")
    label.add_argument("--camera-model", choices=CAMERA_MODEL_CHOICES, default="auto")
    label.add_argument(
        "--intrinsics",
        default=None,
        help="known camera params in COLMAP order at the labeled frame size, e.g. fx,fy,cx,cy (with --size native: the camera's own K)",
    )
    label.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    label.add_argument("--threads", type=int, default=None, help="COLMAP threads (default: all cores)")
    label.set_defaults(func=run_label)

    export = subparsers.add_parser("export", help="write masks, frames.csv and COLMAP models per video")
    add_store_argument(export)
    export.add_argument("--out", required=True, help="output folder")
    export.add_argument("--label-version", default=None, help="label version (default: latest complete)")
    export.add_argument("--skip-damaged", action="store_true", help="leave out masks in damaged shards (listed in OUT/damaged.txt)")
    export.add_argument("--frames", action="store_true",
                        help="also write OUT/<video>/frames/<frame> for each mask "
                        "(a truth set for ghost evaluate --truth)")
    export.set_defaults(func=run_export)


def config_from_args(args: argparse.Namespace) -> LabelConfig:
    """The labeling config a command line asks for (also used by the Prefect flows)."""
    config = LabelConfig()
    if args.fps <= 0 or args.source_fps <= 0:
        raise GhostError("--fps and --source-fps must be positive")
    if args.chunk_frames < config.horizon_frames:  # shorter units would map more overlap than they label
        raise GhostError(f"--chunk-frames must be at least {config.horizon_frames} (the mask horizon)")
    frames = replace(
        config.frames,
        fps=args.fps,
        source_fps=args.source_fps,
        size=parse_size(args.size),
        chunk_frames=args.chunk_frames,
        image_format=args.frame_format,
        chunk_overlap=max(config.frames.chunk_overlap, int(round(config.masks.horizon_seconds * args.fps))),
    )
    intrinsics = None
    if args.intrinsics:
        if args.camera_model == "auto":
            raise GhostError("--intrinsics needs --camera-model, e.g. --camera-model PINHOLE --intrinsics fx,fy,cx,cy")
        try:
            intrinsics = tuple(float(value) for value in args.intrinsics.split(","))
        except ValueError:
            raise GhostError(f"--intrinsics must be comma-separated numbers, got {args.intrinsics!r}") from None
        from ghost_tasks.camera import MODEL_PARAMS

        if len(intrinsics) != len(MODEL_PARAMS[args.camera_model]):
            raise GhostError(
                f"--camera-model {args.camera_model} takes {len(MODEL_PARAMS[args.camera_model])} parameters "
                f"({','.join(MODEL_PARAMS[args.camera_model])}), got {len(intrinsics)}"
            )
    sfm = replace(config.sfm, mapper=args.mapper, camera_model=args.camera_model, intrinsics=intrinsics, device=args.device)
    if args.threads:
        sfm = replace(sfm, num_threads=args.threads)
    return replace(config, frames=frames, sfm=sfm)


class _StageBars:
    """One tqdm bar per stage ("frames", "chunk 0 sfm match", ...); a new stage closes the last bar."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.bar = None
        self.stage = None

    def __call__(self, stage: str, done: int, total: int) -> None:
        from tqdm import tqdm

        if stage != self.stage:
            self.close()
            self.stage = stage
            unit = "pair" if stage.endswith("match") else "frame" if total > 1 else "stage"
            self.bar = tqdm(total=total or None, desc=f"{self.label} {stage}", unit=unit, leave=False)
        if self.bar.total != total and total:
            self.bar.total = total
        if done == self.bar.n:
            self.bar.refresh()  # a heartbeat with no new count still shows the elapsed time
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def run_label(args: argparse.Namespace) -> int:
    from ghost_tasks.pipeline import label_video

    config = config_from_args(args)
    store_uri = args.store
    failures = 0
    for source in args.inputs:
        name = os.path.basename(source.rstrip("/")) or source
        bars = _StageBars(name)
        try:
            summary = label_video(source, store_uri, config, bars)
        except Exception as error:  # one broken input must not stop the others
            bars.close()
            failures += 1
            if isinstance(error, GhostError):
                reason = str(error)
            else:
                reason = f"internal error: {type(error).__name__}: {error} (rerun with --debug)"
            print(f"ghost: {source}: {reason}", file=sys.stderr)
            if args.debug:
                raise
            continue
        bars.close()
        counts = ", ".join(f"{key} {value}" for key, value in summary.counts.items() if value)
        state = "already labeled" if summary.reused else f"{summary.seconds:.0f}s"
        print(f"{source}: video {summary.video_id}, {summary.frames} frames ({counts}), yield {summary.yield_:.1%}, "
              f"{summary.models} model(s), version {summary.label_version} [{state}]")
    print(f"store: {store_uri}")
    return 1 if failures else 0


def run_export(args: argparse.Namespace) -> int:
    from storage import open_store

    store = open_store(args.store)
    written = store.export(args.out, version=args.label_version, skip_damaged=args.skip_damaged,
                           frames=args.frames)
    print(f"exported {len(written)} files to {args.out}")
    return 0
