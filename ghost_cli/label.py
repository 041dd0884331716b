"""`ghost label` and `ghost export`."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading

from ghost_cli.arguments import add_label_arguments, add_store_argument, label_values
from ghost_tasks.errors import GhostError
from ghost_tasks.progress import ProgressEvent, Stage
from ghost_tasks.settings import UNIT_WORKERS, WORKERS_HELP, check_workers

logger = logging.getLogger(__name__)


def register(subparsers) -> None:
    label = subparsers.add_parser("label", help="label videos or image folders into the store")
    label.add_argument(
        "inputs", nargs="+", metavar="INPUT", help="video files or image folders (any fsspec URL)"
    )
    add_store_argument(label)
    label.add_argument(
        "--workers",
        type=int,
        default=UNIT_WORKERS,
        help=f"{WORKERS_HELP} (default: {UNIT_WORKERS})",
    )
    add_label_arguments(label)
    label.set_defaults(func=run_label)

    export = subparsers.add_parser("export", help="write masks, frames.csv and COLMAP models per video")
    add_store_argument(export)
    export.add_argument("--out", required=True, help="output folder")
    export.add_argument("--label-version", default=None, help="label version (default: latest complete)")
    export.add_argument(
        "--skip-damaged",
        action="store_true",
        help="leave out masks in damaged shards (listed in OUT/damaged.txt)",
    )
    export.add_argument(
        "--frames",
        action="store_true",
        help="also write OUT/<video>/frames/<frame> for each mask (a truth set for ghost evaluate --truth)",
    )
    export.set_defaults(func=run_export)


class StageBars:
    """One tqdm bar per stage and work unit ("drive unit 0 match"): a unit's next stage closes
    that unit's bar; units labeled side by side (`--workers`) each keep their own."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.bars: dict[str, tuple] = {}  # detail (work unit) -> (stage, its open bar)
        self.lock = threading.Lock()  # events come from every unit's thread

    def __call__(self, event: ProgressEvent) -> None:
        from tqdm import tqdm

        with self.lock:
            stage, bar = self.bars.get(event.detail, (None, None))
            if stage != event.stage:
                if bar is not None:
                    bar.close()
                if event.stage is Stage.DONE:  # a finished unit leaves no bar behind
                    self.bars.pop(event.detail, None)
                    return
                description = " ".join(part for part in (self.label, event.detail, event.stage.value) if part)
                bar = tqdm(total=event.total or None, desc=description, unit=event.stage.unit, leave=False)
                self.bars[event.detail] = (event.stage, bar)
            if bar.total != event.total and event.total:
                bar.total = event.total
            if event.done == bar.n:
                bar.refresh()  # a heartbeat with no new count still shows the elapsed time
            bar.update(event.done - bar.n)

    def close(self) -> None:
        with self.lock:
            for _, bar in self.bars.values():
                bar.close()
            self.bars.clear()


def run_label(args: argparse.Namespace) -> int:
    from ghost_tasks.pipeline import label_video
    from ghost_tasks.settings import label_config

    check_workers(args.workers)
    config = label_config(label_values(args))
    store_uri = args.store
    failures = 0
    for source in args.inputs:
        name = os.path.basename(source.rstrip("/")) or source
        bars = StageBars(name)
        try:
            summary = label_video(source, store_uri, config, bars, args.workers)
        except Exception as error:  # one broken input must not stop the others
            bars.close()
            failures += 1
            if isinstance(error, GhostError):
                reason = str(error)
            else:
                reason = f"internal error: {type(error).__name__}: {error} (rerun with --debug)"
            print(error_line(source, reason), file=sys.stderr)
            if args.debug:
                raise
            continue
        bars.close()
        counts = ", ".join(f"{key} {value}" for key, value in summary.counts.items() if value)
        state = "already labeled" if summary.reused else f"{summary.seconds:.0f}s"
        print(
            f"{source}: video {summary.video_id}, {summary.frames} frames ({counts}), yield "
            f"{summary.yield_:.1%}, "
            f"{summary.models} model(s), version {summary.label_version} [{state}]"
        )
        hint = size_hint(summary, config)
        if hint is not None:
            print(hint)
    print(f"store: {store_uri}")
    return 1 if failures else 0


def error_line(source: str, reason: str) -> str:
    """`ghost: SOURCE: reason`, naming the source once: input errors start with it themselves."""
    from storage.sources import absolute_source_uri

    named = reason.split(": ", 1)[0]
    return (
        f"ghost: {reason}" if named in (source, absolute_source_uri(source)) else f"ghost: {source}: {reason}"
    )


def size_hint(summary, config) -> str | None:
    """What to try when SfM, its small-frame retry included, left most of a video unregistered at
    a size other than the default: real footage below 1280x720 mapped more often enlarged to it
    (docs/labeling.md, "Speed at 720p")."""
    from ghost_tasks.config import FramesConfig

    default = FramesConfig().size
    with_future = summary.frames - summary.counts.get("no_future", 0)  # the frames a label could have
    if config.frames.size == default or 2 * summary.counts.get("unregistered", 0) <= with_future:
        return None
    width, height = default
    return (
        f"hint: SfM registered too few frames at this size; real footage smaller than {width}x{height}"
        f" often maps only when enlarged to it: try --size {width}x{height} (the default)"
    )


def run_export(args: argparse.Namespace) -> int:
    from storage import open_store
    from storage.maintenance import export

    store = open_store(args.store)
    written = export(
        store, args.out, version=args.label_version, skip_damaged=args.skip_damaged, frames=args.frames
    )
    print(f"exported {len(written)} files to {args.out}")
    return 0
