"""`ghost synth OUT`: render a synthetic dashcam clip with ground truth (the demo data set)."""

from __future__ import annotations

import argparse
import logging
import time

from ghost_tasks.errors import GhostError

logger = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    from ghost_tasks.synth import TURNS, SynthConfig

    defaults = SynthConfig()
    parser = subparsers.add_parser(
        "synth",
        help="render a synthetic driving clip with ground-truth poses and path masks",
        description="Render a synthetic dashcam clip (video.mp4, poses.txt, truth.json, masks/) into OUT.",
    )
    parser.add_argument("out", metavar="OUT", help="output folder (an existing synthetic clip is replaced)")
    options = (
        ("--frames", "N", int, defaults.frames, "number of frames"),
        ("--fps", "FPS", float, defaults.fps, "frame rate"),
        ("--size", "WxH", str, f"{defaults.width}x{defaults.height}", "image size WxH"),
        ("--camera-height", "M", float, defaults.camera_height, "camera height above the ground, 0.8-2.5 m"),
        ("--fov", "DEG", float, defaults.fov_deg, "horizontal field of view, degrees"),
        ("--pitch", "DEG", float, defaults.pitch_deg, "constant nose-down pitch, degrees"),
        ("--speed", "M_S", float, defaults.speed, "cruise speed, m/s"),
        ("--stop-frames", "N", int, defaults.stop_frames, "frames standing still at a stop (0: none)"),
        ("--distortion", "K", float, defaults.distortion, "SIMPLE_RADIAL k; 0 writes a PINHOLE camera"),
        ("--seed", "S", int, defaults.seed, "scene randomness"),
    )
    for flag, metavar, kind, default, text in options:
        parser.add_argument(
            flag, metavar=metavar, type=kind, default=default, help=f"{text} (default: %(default)s)"
        )
    parser.add_argument(
        "--turn", choices=TURNS, default=defaults.turn, help="path shape (default: %(default)s)"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(func=run_synth)


def run_synth(args: argparse.Namespace) -> int:
    from ghost_tasks.config import parse_size
    from ghost_tasks.synth import SynthConfig, write_synthetic_clip

    size = parse_size(args.size)
    if size is None:
        raise GhostError("--size must be WxH for a synthetic clip (there is no native size)")
    width, height = size
    config = SynthConfig(
        frames=args.frames,
        fps=args.fps,
        width=width,
        height=height,
        camera_height=args.camera_height,
        fov_deg=args.fov,
        pitch_deg=args.pitch,
        speed=args.speed,
        turn=args.turn,
        stop_frames=args.stop_frames,
        distortion=args.distortion,
        seed=args.seed,
    )
    started = time.perf_counter()
    out = write_synthetic_clip(args.out, config, progress=not args.no_progress)
    logger.info("synthetic clip ready in %.1f s: %s", time.perf_counter() - started, out)
    return 0
