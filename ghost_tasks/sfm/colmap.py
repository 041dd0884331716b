"""One pycolmap call each: extract, match, map, register the in-between frames, refit a camera.

Each function takes the database and an `SfmConfig` and does what it says once; which of them
run, and how often, is `strategy`'s decision."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np

from ghost_tasks.config import SfmConfig
from ghost_tasks.errors import GhostError
from ghost_tasks.progress import Progress, Stage
from ghost_tasks.sfm.database import all_names, camera_size, default_params, num_images, open_database
from ghost_tasks.sfm.progress import Watcher
from ghost_tasks.sfm.types import Attempt

logger = logging.getLogger(__name__)

REFIT_MAX_ITERATIONS = 30  # bundle adjustment of an `auto` candidate on the mapped model
REFIT_MAX_ERROR_PX = 100.0  # a refit worse than this diverged
# Threads for the steps that are repeatable only on one thread (docs/labeling.md, "Reproducible
# labels"): COLMAP's CPU matcher and multi-threaded Ceres sums vary with thread order.
# Extraction keeps `num_threads`: its features are the same at any count once image ids are fixed.
MATCH_THREADS = 1
SOLVER_THREADS = 1
# COLMAP calls on this many frames (extraction) or pairs (matching) at a time, so progress is
# counted as each returns: polling COLMAP's database from Python instead opened it with a second
# SQLite library in the process, which truncated the WAL index COLMAP had mapped (a SIGBUS in
# COLMAP, three times; docs/labeling.md, "Reproducible labels"). A frame's keypoints and a pair's
# matches do not depend on the other frames or pairs of a call.
EXTRACT_BATCH_FRAMES = 64
MATCH_BATCH_PAIRS = 250
# COLMAP seeds the C library's process-wide `rand()` each time any thread seeds its own generator
# (colmap/math/random.cc, `SetPRNGSeed`; a thread's first draw seeds it), so two units matched and
# mapped at once in threads of one process perturb each other: KITTI-03 frames 300-649 mapped to
# focal 736.4826 and 736.5370 px side by side, 736.5369 alone, every time (also with OpenMP and
# BLAS on one thread). Hence one turn per process, `random_turn`.
_RANDOM_TURN = threading.Lock()


@contextmanager
def random_turn(seed: int, on_wait: Callable[[], None] | None = None) -> Iterator[None]:
    """Hold COLMAP's process-wide random state, seeded with `seed`, for matching and mapping.

    Units in threads (`ghost label --workers`, a Dask worker's threads) take turns here; feature
    extraction draws no random numbers and runs outside, side by side. `on_wait` is called
    when another unit holds the turn, before waiting for it."""
    import pycolmap

    if not _RANDOM_TURN.acquire(blocking=False):
        if on_wait is not None:
            on_wait()
        _RANDOM_TURN.acquire()
    try:
        pycolmap.set_random_seed(seed)
        yield
    finally:
        _RANDOM_TURN.release()


def quiet_colmap() -> None:
    """COLMAP logs to stderr only when ghost's own log is at DEBUG, its errors too: a unit whose
    first mapping fails ("Failed to create any sparse model") is retried, and ghost's notes and
    per-frame reasons say what came of it. pycolmap's mapping and bundle-adjustment calls can
    leave COLMAP's level at INFO, so this is set again after them."""
    import pycolmap

    debug = logger.isEnabledFor(logging.DEBUG)
    pycolmap.logging.minloglevel = pycolmap.logging.INFO if debug else pycolmap.logging.FATAL


def device(config: SfmConfig):
    import pycolmap

    if config.device == "cuda" and not pycolmap.has_cuda:
        raise GhostError("--device cuda needs pycolmap-cuda12 (pip install 'ghost[cuda]')")
    use_cuda = config.device == "cuda" or (config.device == "auto" and pycolmap.has_cuda)
    return pycolmap.Device.cuda if use_cuda else pycolmap.Device.cpu


def extract_features(
    database: Path,
    image_dir: Path,
    image_names: list[str],
    config: SfmConfig,
    progress: Progress | None = None,
) -> None:
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"  # replaced by set_camera; keypoints do not depend on it
    reader.default_focal_length_factor = config.focal_length_factor
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = config.max_num_features
    extraction.sift.first_octave = config.first_octave
    extraction.sift.max_num_orientations = config.max_num_orientations
    extraction.num_threads = config.num_threads
    # Image ids in name order, before extracting: the extractor's threads would number images
    # in the order they finish, and the mapper breaks ties by id (docs/labeling.md, "Reproducible").
    with open_database(database):  # created empty first
        pass
    pycolmap.import_images(database, image_dir, pycolmap.CameraMode.SINGLE, list(image_names), reader)
    long_side = sift_long_side(camera_size(database), config.sift_max_pixels)
    if long_side is not None:
        extraction.max_image_size = long_side
    extracted = [0]
    with Watcher(progress, Stage.EXTRACT, len(image_names), lambda: extracted[0]):
        for start in range(0, len(image_names), EXTRACT_BATCH_FRAMES):
            batch = list(image_names[start : start + EXTRACT_BATCH_FRAMES])
            pycolmap.extract_features(
                database,
                image_dir,
                image_names=batch,
                camera_mode=pycolmap.CameraMode.SINGLE,
                reader_options=reader,
                extraction_options=extraction,
                device=device(config),
            )
            extracted[0] += len(batch)


def sift_long_side(frame_size: tuple[int, int], max_pixels: int | None) -> int | None:
    """COLMAP's `max_image_size` (the long side SIFT sees) that keeps a `frame_size` (W, H) frame
    within `max_pixels` at its own aspect ratio; None when it fits already (or no limit)."""
    width, height = frame_size
    if max_pixels is None or width * height <= max_pixels:
        return None
    return int(max(width, height) * (max_pixels / (width * height)) ** 0.5)


def match(database: Path, config: SfmConfig, progress: Progress | None = None) -> None:
    """Match each frame with its sequential neighbours and verify the pairs, on one COLMAP thread.

    COLMAP's multi-threaded matcher is not repeatable, and neither were blocks of pairs matched
    side by side in threads of one process (docs/labeling.md, "Reproducible labels"). The pairs
    go to COLMAP MATCH_BATCH_PAIRS at a time, so progress is counted as each batch returns; a
    pair's matches and geometry on one thread do not depend on the other pairs of a call."""
    import pycolmap

    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = config.overlap
    pairing.quadratic_overlap = config.quadratic_overlap
    with open_database(database) as db:
        db.clear_matches()
        db.clear_two_view_geometries()
        names = {image.image_id: image.name for image in db.read_all_images()}
        pairs = pycolmap.SequentialPairGenerator(pairing, db).all_pairs()
    matching = pycolmap.FeatureMatchingOptions()
    matching.sift.max_ratio = config.max_ratio
    matching.num_threads = MATCH_THREADS
    verification = pycolmap.TwoViewGeometryOptions()
    verification.min_num_inliers = config.min_num_inliers
    verification.ransac.random_seed = config.random_seed
    verification.ransac.max_error *= config.pixel_error_scale
    pair_list = database.with_suffix(".pairs.txt")
    matched = [0]
    try:
        with Watcher(progress, Stage.MATCH, max(len(pairs), 1), lambda: matched[0]):
            for start in range(0, len(pairs), MATCH_BATCH_PAIRS):
                batch = pairs[start : start + MATCH_BATCH_PAIRS]
                pair_list.write_text("".join(f"{names[first]} {names[second]}\n" for first, second in batch))
                pairing_options = pycolmap.ImportedPairingOptions()
                pairing_options.match_list_path = str(pair_list)
                pycolmap.match_image_pairs(
                    database,
                    matching_options=matching,
                    pairing_options=pairing_options,
                    verification_options=verification,
                    device=device(config),
                )
                matched[0] += len(batch)
    finally:
        pair_list.unlink(missing_ok=True)


def mapped_names(database: Path, config: SfmConfig) -> list[str]:
    """The frames the mapper reconstructs: every `map_every`-th in order, and the last one, so
    the model spans the unit; `register_between` adds the others (incremental mapper, units of
    at least `map_every_from` frames)."""
    names = all_names(database)
    thinned = config.mapper == "incremental" and len(names) >= config.map_every_from
    step = config.map_every if thinned else 1
    mapped = names[::step]
    if names and mapped[-1] != names[-1]:
        mapped.append(names[-1])
    return mapped


def map_frames(
    database: Path,
    image_dir: Path,
    out_dir: Path,
    config: SfmConfig,
    relaxed: bool,
    fixed: bool,
    progress: Progress | None = None,
) -> Attempt:
    import pycolmap

    mapped = mapped_names(database, config)
    thinned = len(mapped) < num_images(database)
    if config.mapper == "global":
        options = pycolmap.GlobalPipelineOptions()
        options.num_threads = SOLVER_THREADS
        options.random_seed = config.random_seed
        options.min_model_size = config.min_model_frames
        if fixed:
            options.mapper.bundle_adjustment.refine_focal_length = False
            options.mapper.bundle_adjustment.refine_extra_params = False
        with Watcher(progress, Stage.MAP, len(mapped), lambda: 0):
            reconstructions = pycolmap.global_mapping(database, image_dir, out_dir, options)
    else:
        options = pycolmap.IncrementalPipelineOptions()
        options.num_threads = SOLVER_THREADS
        options.random_seed = config.random_seed
        options.min_model_size = config.min_model_frames
        options.mapper.num_threads = SOLVER_THREADS
        options.mapper.random_seed = config.random_seed
        options.ba_global_frames_ratio = config.ba_global_frames_ratio
        options.ba_global_points_ratio = config.ba_global_points_ratio
        options.ba_global_max_num_iterations = config.ba_global_max_iterations
        options.mapper.ba_global_ignore_redundant_points3D = config.ba_global_ignore_redundant_points
        scale_pixel_errors(options.mapper, config)
        if thinned:
            options.image_names = mapped
        if relaxed:
            options.mapper.init_min_tri_angle = config.relaxed_init_min_tri_angle
            options.mapper.init_max_forward_motion = config.relaxed_init_max_forward_motion
            options.mapper.init_min_num_inliers = config.relaxed_init_min_num_inliers
        if fixed:
            options.ba_refine_focal_length = False
            options.ba_refine_extra_params = False
            options.mapper.abs_pose_refine_focal_length = False
            options.mapper.abs_pose_refine_extra_params = False
        registered = [0]

        def next_image() -> None:  # called by the mapper after each registration
            registered[0] += 1

        # The initial pair registers two frames before the first next-image call.
        with Watcher(progress, Stage.MAP, len(mapped), lambda: registered[0] + 2 if registered[0] else 0):
            if config.retry_failed_mapping:
                reconstructions = pycolmap.incremental_mapping(
                    database, image_dir, out_dir, options, next_image_callback=next_image
                )
            else:
                reconstructions = map_without_relaxing(database, options, next_image)
    quiet_colmap()
    reconstructions = {
        key: rec for key, rec in reconstructions.items() if rec.num_reg_images() >= config.min_model_frames
    }
    registered = sum(rec.num_reg_images() for rec in reconstructions.values())
    errors = [rec.compute_mean_reprojection_error() for rec in reconstructions.values()]
    return Attempt(
        reconstructions,
        registered,
        float(np.mean(errors)) if errors else float("inf"),
        (),
        config.map_every if thinned else 1,
    )


def map_without_relaxing(database: Path, options, next_image: Callable[[], None]) -> dict:
    """COLMAP's incremental mapping from `options`' initial-pair thresholds alone.

    `pycolmap.incremental_mapping` maps again with the thresholds relaxed (the inliers, then the
    angle, halved, twice) while frames are left unregistered; from COLMAP's defaults that reaches
    the relaxed pair's and maps the first mapping again: on the Udacity clip COLMAP's default pair
    grew a model of 2 frames and the relaxation then rebuilt the first mapping, point for point
    (2787 points, focal 448.0 px; docs/labeling.md, "Correct before discarding")."""
    import pycolmap

    manager = pycolmap.ReconstructionManager()
    with open_database(database) as db:
        pipeline = pycolmap.IncrementalPipeline(options, db, manager)
    pipeline.add_callback(pycolmap.IncrementalPipelineCallback.NEXT_IMAGE_REG_CALLBACK, next_image)
    mapper = pycolmap.IncrementalMapper(pipeline.database_cache)
    pipeline.reconstruct(mapper, options.get_mapper(), False)
    return {index: manager.get(index) for index in range(manager.size())}


def register_between(database: Path, attempt: Attempt, config: SfmConfig) -> tuple[Attempt, str | None]:
    """Register the frames the mapper left out (`map_every`) to its models by PnP, camera fixed.

    Each goes to the largest model that takes it (pycolmap's IncrementalMapper: 2D-3D matches
    through its mapped neighbours, RANSAC, pose refinement) and triangulates its own points; then
    one global bundle adjustment over all frames (`adjust_after_register`)."""
    import pycolmap

    quiet_colmap()
    mapped = set(mapped_names(database, replace(config, map_every=attempt.map_every)))
    with open_database(database) as db:
        skipped = sorted(image.image_id for image in db.read_all_images() if image.name not in mapped)
        if not skipped or not attempt.reconstructions:
            return attempt, None
        pipeline = pycolmap.IncrementalPipelineOptions()
        pipeline.num_threads = SOLVER_THREADS  # its global BA's; COLMAP's default: every core
        options = pipeline.get_mapper()
        options.abs_pose_refine_focal_length = False  # one camera per video: a frame does not move it
        options.abs_pose_refine_extra_params = False
        options.num_threads = SOLVER_THREADS
        options.random_seed = config.random_seed
        scale_pixel_errors(options, config)
        triangulation = pipeline.get_triangulation()
        remaining = list(skipped)
        for reconstruction in sorted(attempt.reconstructions.values(), key=lambda rec: -rec.num_reg_images()):
            # The mapper checks the model's camera against the database's (an `auto` refit changes it).
            for camera in reconstruction.cameras.values():
                db.update_camera(camera)
            cache = pycolmap.DatabaseCache.create(db, pycolmap.DatabaseCacheOptions())  # outlives mapper
            mapper = pycolmap.IncrementalMapper(cache)
            mapper.begin_reconstruction(reconstruction)
            left = []
            for image_id in remaining:
                if mapper.register_next_image(options, image_id):
                    # The road just ahead moves fastest through the frame, so its points are mostly
                    # tracked between neighbouring frames: triangulate them (the height needs them).
                    mapper.triangulate_image(triangulation, image_id)
                else:
                    left.append(image_id)
            remaining = left
            if config.adjust_after_register:
                adjust_mapper_globally(mapper, pipeline, options, config)
            mapper.end_reconstruction(False)
    registered = len(skipped) - len(remaining)
    note = (
        f"mapped 1 frame in {attempt.map_every}; registered {registered}/{len(skipped)} "
        "in-between frames to the model by PnP"
    )
    logger.info(note)
    errors = [rec.compute_mean_reprojection_error() for rec in attempt.reconstructions.values()]
    return replace(
        attempt, registered=attempt.registered + registered, reprojection_error=float(np.mean(errors))
    ), note


def scale_pixel_errors(mapper_options, config: SfmConfig) -> None:
    """COLMAP's mapper thresholds in pixels, times `pixel_error_scale` (1: unchanged)."""
    mapper_options.init_max_error *= config.pixel_error_scale
    mapper_options.abs_pose_max_error *= config.pixel_error_scale
    mapper_options.filter_max_reproj_error *= config.pixel_error_scale


def adjust_mapper_globally(mapper, pipeline, options, config: SfmConfig) -> None:
    """One global bundle adjustment over the mapped and the registered frames together, with the
    mapper's own global-BA settings: the thinned model's tracks are half as long."""
    pipeline.ba_global_max_num_iterations = config.ba_global_max_iterations
    pipeline.ba_refine_focal_length = config.intrinsics is None
    pipeline.ba_refine_extra_params = config.intrinsics is None
    options.ba_global_ignore_redundant_points3D = config.ba_global_ignore_redundant_points
    ba_options = pipeline.get_global_bundle_adjustment()
    ba_options.print_summary = False
    mapper.adjust_global_bundle(options, ba_options)


def refit(attempt: Attempt, model_name: str) -> Attempt:
    """The same poses and points under another camera model, refined by bundle adjustment."""
    import pycolmap

    options = pycolmap.BundleAdjustmentOptions()
    options.ceres.solver_options.num_threads = SOLVER_THREADS  # COLMAP's default: every core
    options.refine_focal_length = True
    options.refine_extra_params = True
    options.refine_principal_point = False
    options.print_summary = False
    # From another model's poses the fit converges within a few 0.01 px by then, well short of
    # a full solve's iterations; a candidate that is still worse is not the lens.
    options.ceres.solver_options.max_num_iterations = REFIT_MAX_ITERATIONS
    reconstructions = {}
    for key, reconstruction in attempt.reconstructions.items():
        refit = pycolmap.Reconstruction(reconstruction)
        for camera_id, camera in reconstruction.cameras.items():
            params = default_params(
                model_name, float(camera.mean_focal_length()), camera.width, camera.height
            )
            replacement = pycolmap.Camera(
                model=model_name, width=camera.width, height=camera.height, params=list(params)
            )
            replacement.camera_id = camera_id
            refit.cameras[camera_id] = replacement
        adjust_reconstruction(refit, options)
        reconstructions[key] = refit
    errors = [rec.compute_mean_reprojection_error() for rec in reconstructions.values()]
    error = float(np.mean(errors)) if errors else float("inf")
    # A refit that diverged (seen once: 1e152 px on a straight road) is simply not this lens.
    return Attempt(
        reconstructions,
        attempt.registered,
        error if error < REFIT_MAX_ERROR_PX else float("inf"),
        (),
        attempt.map_every,
    )


def adjust_reconstruction(reconstruction, options) -> None:
    """What `pycolmap.bundle_adjustment` does (all registered images, two poses fix the gauge),
    without its controller, which turns COLMAP's INFO log back on and prints a heading."""
    import pycolmap

    config = pycolmap.BundleAdjustmentConfig()
    image_ids = reconstruction.reg_image_ids()
    for image_id in image_ids:
        config.add_image(image_id)
    if len(image_ids) >= 2:
        config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
    pycolmap.ObservationManager(reconstruction).filter_observations_with_negative_depth()
    pycolmap.create_default_bundle_adjuster(options, config, reconstruction).solve()
    reconstruction.update_point_3d_errors()
