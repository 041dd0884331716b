"""`ghost` command line: each subcommand lives in its own module and registers itself.

The top layer: it imports flows, ghost_tasks and storage, and nothing imports it
(`python -m ghost_cli ...` is the same as `ghost ...`).

Heavy imports (pycolmap, torch, prefect) happen inside the handlers so `ghost --help` is instant.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from ghost_tasks.errors import GhostError

# Modules that define `register(subparsers)`; each owns its subcommands.
SUBCOMMAND_MODULES = (
    "ghost_cli.label",  # label, export
    "ghost_cli.synth",  # synth
    "ghost_cli.store",  # store info|verify|gc
    "ghost_cli.train",  # train, predict
    "ghost_cli.evaluate",  # eval-gt, evaluate
    "ghost_cli.flow",  # flow dataset|relabel|train|evaluate (Prefect)
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ghost", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            if error.name != name:
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.debug else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not args.debug:
        logging.getLogger("httpx").setLevel(logging.WARNING)  # one line per Prefect API call
        # FFmpeg's own lines ("moov atom not found") would follow the one-line error for a broken
        # video; OpenCV reads this when it first opens a video (AV_LOG_QUIET; a user's value stays).
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    try:
        return int(args.func(args) or 0)
    except GhostError as error:
        if args.debug:
            raise
        print(f"ghost: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ghost: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
