"""SfM levers one by one on the same frames: SIFT octave, matcher overlap, BA schedule, init, auto refit.

Features are extracted and matched once per setting that changes them; each mapping variant
then runs on the same database, so the times compare like with like (each lever measured,
not guessed). The baseline is the bare paper recipe (COLMAP defaults + the paper's
1000 features, ratio 0.7, 30 inliers). Prints each figure, writes benchmarks/results/sfm_levers.json.

    .venv/bin/python benchmarks/sfm_levers.py [--frames 150] [--threads 2]
    # one 360-frame unit of the 1200-frame clip, this release's mapper vs its levers:
    .venv/bin/python benchmarks/sfm_levers.py --clip-frames 1200 --start 590 --frames 360 --skip-bare \
        --variants release,release_refinements_1,release_ftol_1e-4,release_prune_gain_0.2,\
release_ratio_2,release_local_refinements_1,release_thinned_2
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks.common

from benchmarks.common import add_json_argument, frames_folder, synthetic_clip, write_json
from ghost_tasks.config import SfmConfig

PAPER = SfmConfig()  # the paper's three settings and the factory's relaxed init, defined once there
RELAXED_INIT = {
    "init_min_tri_angle": PAPER.relaxed_init_min_tri_angle,
    "init_max_forward_motion": PAPER.relaxed_init_max_forward_motion,
    "init_min_num_inliers": PAPER.relaxed_init_min_num_inliers,
}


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


RELEASE = {
    "mapper.ba_global_ignore_redundant_points3D": PAPER.ba_global_ignore_redundant_points,
    "ba_global_max_num_iterations": PAPER.ba_global_max_iterations,
}
RELEASE_LEVERS = {  # measured on top of RELEASE; "ratio" is the global-BA growth ratio
    "refinements_1": {"ba_global_max_refinements": 1},
    "ftol_1e-4": {"ba_global_function_tolerance": 1e-4},
    "prune_gain_0.2": {"mapper.ba_global_prune_points_min_coverage_gain": 0.2},
    "ratio_2": {"ratio": 2.0},
    "local_refinements_1": {"ba_local_max_refinements": 1},
}


def truth_centres(clip: Path, names: list[str]) -> dict[str, np.ndarray]:
    """True camera centres of the mapped frames (the clip's poses.txt, KITTI format)."""
    poses = np.loadtxt(clip / "poses.txt").reshape(-1, 3, 4)
    return {name: poses[int(Path(name).stem), :, 3] for name in names}


def register_between(
    database: Path, reconstructions: dict, truth: dict[str, np.ndarray], threads: int
) -> dict:
    """`sfm.colmap.register_between` on a thinned mapping: its time, and the camera-centre error of
    the mapped and the registered frames after a similarity alignment to the truth."""
    from ghost_tasks import geometry
    from ghost_tasks.sfm.colmap import register_between
    from ghost_tasks.sfm.types import Attempt

    attempt = Attempt(reconstructions, 0, 0.0, (), PAPER.map_every)
    mapped = {
        image.name for rec in reconstructions.values() for image in rec.images.values() if image.has_pose
    }
    started = time.perf_counter()
    register_between(database, attempt, SfmConfig(map_every_from=0, num_threads=threads))
    seconds = time.perf_counter() - started
    rec = max(reconstructions.values(), key=lambda rec: rec.num_reg_images())
    images = [image for image in rec.images.values() if image.has_pose]
    estimated = np.array([image.projection_center() for image in images])
    true = np.array([truth[image.name] for image in images])
    scale, rotation, translation = geometry.umeyama_similarity(estimated, true)
    error = np.linalg.norm(scale * estimated @ rotation.T + translation - true, axis=1)
    was_mapped = np.array([image.name in mapped for image in images])
    return {
        "register_s": seconds,
        "frames_after_registration": len(images),
        "centre_error_m_mapped_median": float(np.median(error[was_mapped])),
        "centre_error_m_registered_median": float(np.median(error[~was_mapped]))
        if (~was_mapped).any()
        else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150, help="frames mapped")
    parser.add_argument("--clip-frames", type=int, default=0, help="frames rendered (0: --frames)")
    parser.add_argument("--start", type=int, default=0, help="first rendered frame mapped")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--variants", default="", help="comma-separated mapping variants to run (default: all)"
    )
    parser.add_argument(
        "--skip-bare", action="store_true", help="leave out the bare recipe's own extraction and mapping"
    )
    add_json_argument(parser, __file__)
    args = parser.parse_args()
    import pycolmap

    from ghost_tasks.sfm.colmap import refit  # the factory's own refit, on the mapped model

    pycolmap.logging.minloglevel = 2
    results: dict = {"settings": {key: str(value) for key, value in vars(args).items()}}
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        clip = synthetic_clip(work / "clip", frames=args.clip_frames or args.frames)
        results["true_focal_px"] = json.loads((clip / "truth.json").read_text())["camera"]["params"][0]
        images = work / "frames"
        names = [path.name for path in frames_folder(clip / "video.mp4", images, args.start, args.frames)]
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
        # This release's mapper (SfmConfig), then one more lever at a time on top of it.
        release = (PAPER.ba_global_frames_ratio, True, RELEASE)
        variants["release"] = release
        for name, extra in RELEASE_LEVERS.items():
            lever = dict(extra)
            variants[f"release_{name}"] = (lever.pop("ratio", release[0]), True, RELEASE | lever)
        thinned = names[:: PAPER.map_every] + names[-1:] * ((len(names) - 1) % PAPER.map_every > 0)
        variants[f"release_thinned_{PAPER.map_every}"] = (
            release[0],
            True,
            RELEASE | {"image_names": thinned},
        )
        if args.variants:
            variants = {name: variants[name] for name in args.variants.split(",")}
        mapped = {}
        for name, (ratio, relaxed, extra) in variants.items():
            results[f"map_{name}"], mapped[name] = mapping(
                fast_db, images, work / name, args.threads, ratio, relaxed, extra
            )
            if "image_names" in extra:  # thinned: the factory's own registration of the rest
                results[f"map_{name}"] |= register_between(
                    fast_db, mapped[name], truth_centres(clip, names), args.threads
                )
            print(name, json.dumps(results[f"map_{name}"]), flush=True)
        from ghost_tasks.sfm.types import Attempt

        chosen = mapped.get("ba_ratio_1.4") or next(iter(mapped.values()))
        attempt = Attempt(chosen, max(rec.num_reg_images() for rec in chosen.values()), 0.0, ())
        started = time.perf_counter()
        refitted = refit(attempt, "SIMPLE_RADIAL_FISHEYE")
        results["fisheye_refit"] = {
            "seconds": time.perf_counter() - started,
            "reprojection_px": refitted.reprojection_error,
        }
    for key in ("bare_features", "bare_map", "octave0_features", "fisheye_refit"):
        if key in results:
            print(key, json.dumps(results[key], default=str))
    write_json(args.json, results)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
