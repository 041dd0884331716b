"""SfM levers one by one on the same frames: SIFT octave, matcher overlap, BA schedule, init, auto refit.

Features are extracted and matched once per setting that changes them; each mapping variant
then runs on the same database, so the times compare like with like (issue 10: "levers to
measure, not guess"). The baseline is the bare paper recipe (COLMAP defaults + the paper's
1000 features, ratio 0.7, 30 inliers). Prints each figure, writes benchmarks/results/sfm_levers.json.

    .venv/bin/python benchmarks/sfm_levers.py [--frames 150] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import cv2
from common import RESULTS, synthetic_clip

from ghost_tasks.config import SfmConfig

PAPER = SfmConfig()  # the paper's three settings and the factory's relaxed init, defined once there
RELAXED_INIT = {
    "init_min_tri_angle": PAPER.relaxed_init_min_tri_angle,
    "init_max_forward_motion": PAPER.relaxed_init_max_forward_motion,
    "init_min_num_inliers": PAPER.relaxed_init_min_num_inliers,
}


def decode(clip: Path, out: Path) -> list[str]:
    out.mkdir()
    capture, index = cv2.VideoCapture(str(clip / "video.mp4")), 0
    while (frame := capture.read())[0]:
        cv2.imwrite(str(out / f"{index:06d}.png"), frame[1])
        index += 1
    return sorted(path.name for path in out.iterdir())


def extract_and_match(
    database: Path, images: Path, names: list[str], first_octave: int, quadratic: bool, threads: int
) -> dict:
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = PAPER.max_num_features
    extraction.sift.first_octave = first_octave
    extraction.num_threads = threads
    started = time.perf_counter()
    pycolmap.extract_features(
        database,
        images,
        image_names=names,
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=extraction,
        device=pycolmap.Device.cpu,
    )
    extract_s = time.perf_counter() - started
    matching = pycolmap.FeatureMatchingOptions()
    matching.sift.max_ratio = PAPER.max_ratio
    matching.num_threads = threads
    pairing = pycolmap.SequentialPairingOptions()
    pairing.quadratic_overlap = quadratic
    verification = pycolmap.TwoViewGeometryOptions()
    verification.min_num_inliers = PAPER.min_num_inliers
    started = time.perf_counter()
    pycolmap.match_sequential(
        database,
        matching_options=matching,
        pairing_options=pairing,
        verification_options=verification,
        device=pycolmap.Device.cpu,
    )
    return {"extract_s": extract_s, "match_s": time.perf_counter() - started}


def mapping(
    database: Path,
    images: Path,
    out: Path,
    threads: int,
    ba_ratio: float | None,
    relaxed: bool,
    extra: dict | None = None,
) -> tuple[dict, dict]:
    """`extra`: more options by dotted name on IncrementalPipelineOptions, e.g. "mapper.num_threads"."""
    import pycolmap

    options = pycolmap.IncrementalPipelineOptions()
    for name, value in (extra or {}).items():
        owner, _, leaf = name.rpartition(".")
        setattr(getattr(options, owner) if owner else options, leaf, value)
    options.num_threads = threads
    options.min_model_size = PAPER.min_model_frames
    if ba_ratio is not None:
        options.ba_global_frames_ratio = ba_ratio
        options.ba_global_points_ratio = ba_ratio
    if relaxed:
        for name, value in RELAXED_INIT.items():
            setattr(options.mapper, name, value)
    out.mkdir()
    started = time.perf_counter()
    reconstructions = pycolmap.incremental_mapping(database, images, out, options)
    seconds = time.perf_counter() - started
    models = [
        {
            "frames": rec.num_reg_images(),
            "reprojection_px": rec.compute_mean_reprojection_error(),
            "focal_px": float(rec.cameras[next(iter(rec.cameras))].params[0]),
        }
        for rec in reconstructions.values()
    ]
    return {"map_s": seconds, "models": sorted(models, key=lambda model: -model["frames"])}, reconstructions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--variants", default="", help="comma-separated mapping variants to run (default: all)"
    )
    parser.add_argument(
        "--skip-bare", action="store_true", help="leave out the bare recipe's own extraction and mapping"
    )
    parser.add_argument("--json", type=Path, default=RESULTS / "sfm_levers.json")
    args = parser.parse_args()
    import pycolmap

    from ghost_tasks.sfm import _refit  # the factory's own refit, on the mapped model

    pycolmap.logging.minloglevel = 2
    results: dict = {"settings": {"frames": args.frames, "threads": args.threads}}
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        clip = synthetic_clip(work / "clip", frames=args.frames)
        results["true_focal_px"] = json.loads((clip / "truth.json").read_text())["camera"]["params"][0]
        images = work / "frames"
        names = decode(clip, images)
        bare_db, fast_db = work / "bare.db", work / "fast.db"
        if not args.skip_bare:
            results["bare_features"] = extract_and_match(
                bare_db, images, names, first_octave=-1, quadratic=True, threads=args.threads
            )
            results["bare_map"], _ = mapping(
                bare_db, images, work / "bare", args.threads, None, relaxed=False
            )
        results["octave0_features"] = extract_and_match(
            fast_db, images, names, first_octave=0, quadratic=False, threads=args.threads
        )
        # Global BA: COLMAP 4 can leave out points whose frames are already covered by others.
        prune = {"mapper.ba_global_ignore_redundant_points3D": True}
        variants = {
            "default": (None, False, {}),
            "ba_ratio_1.4": (1.4, False, {}),
            "ba_ratio_1.4_relaxed_init": (1.4, True, {}),
            "ba_ratio_2.5_relaxed_init": (2.5, True, {}),
            "ba_ratio_1.4_relaxed_init_prune_redundant": (1.4, True, prune),
            "ba_ratio_1.4_relaxed_init_global_iter_20": (1.4, True, {"ba_global_max_num_iterations": 20}),
            "ba_ratio_1.4_relaxed_init_local_images_4": (1.4, True, {"mapper.ba_local_num_images": 4}),
        }
        if args.variants:
            variants = {name: variants[name] for name in args.variants.split(",")}
        mapped = {}
        for name, (ratio, relaxed, extra) in variants.items():
            results[f"map_{name}"], mapped[name] = mapping(
                fast_db, images, work / name, args.threads, ratio, relaxed, extra
            )
            print(name, json.dumps(results[f"map_{name}"]), flush=True)
        from ghost_tasks.sfm import _Attempt

        chosen = mapped.get("ba_ratio_1.4") or next(iter(mapped.values()))
        attempt = _Attempt(chosen, max(rec.num_reg_images() for rec in chosen.values()), 0.0, ())
        started = time.perf_counter()
        refit = _refit(attempt, "SIMPLE_RADIAL_FISHEYE")
        results["fisheye_refit"] = {
            "seconds": time.perf_counter() - started,
            "reprojection_px": refit.reprojection_error,
        }
    for key in ("bare_features", "bare_map", "octave0_features", "fisheye_refit"):
        if key in results:
            print(key, json.dumps(results[key], default=str))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=2, default=str))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
