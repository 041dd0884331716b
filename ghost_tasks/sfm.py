"""Structure from motion with pycolmap: SIFT, sequential matching, incremental or global mapping.

The paper's recipe (1000 SIFT features, ratio 0.7, 30 inliers, one SIMPLE_RADIAL_FISHEYE
camera per video, incremental mapper) plus what real footage needed, each measured:
- COLMAP 4 treats fisheye pairs without a focal prior as degenerate (0 verified pairs), so
  fisheye cameras always get a focal prior, taken from a self-calibration pass.
- `auto` picks the camera model per reconstruction: it maps once with SIMPLE_RADIAL (no focal
  prior needed), refits the other candidates by bundle adjustment on that model and keeps the
  lowest reprojection error; only when SIMPLE_RADIAL registers few frames are the others
  mapped from scratch (then most frames, then lowest error).
- Pure forward motion defeats COLMAP's initial-pair test, so the mapper starts from a relaxed
  initial pair and retries with COLMAP's defaults when that leaves most frames unregistered.
- 10 fps video is denser than SfM needs: the mapper reconstructs every `map_every`-th frame and
  the frames in between are registered to its model afterwards by PnP (pycolmap's
  IncrementalMapper) and adjusted with it once: the mapper's repeated global bundle
  adjustments cost more than linearly in the frames mapped.
- COLMAP's extraction and matching calls report nothing until they return, so a watcher thread
  counts the feature database's rows (and the mapper's registrations) and reports progress.
pycolmap is imported inside functions: imported before prefect it aborts the process at exit.
"""

from __future__ import annotations

import logging
import shutil
import sqlite3
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ghost_tasks.camera import FISHEYE_MODELS, Camera
from ghost_tasks.config import CAMERA_MODEL_CHOICES, MAPPERS, SFM_DEVICES, SfmConfig
from ghost_tasks.errors import GhostError
from ghost_tasks.progress import Progress, ProgressEvent, Stage

logger = logging.getLogger(__name__)

PROGRESS_INTERVAL_S = 10.0  # issue 10: progress at least every 30 s during SfM
REFIT_MAX_ITERATIONS = 30  # bundle adjustment of an `auto` candidate on the mapped model
REFIT_MAX_ERROR_PX = 100.0  # a refit worse than this diverged
RETRY_BELOW = 0.5  # a mapping that registers under this share of its frames is tried another way
# Threads for the steps that are repeatable only on one thread (docs/labeling.md, "Reproducible
# labels"): COLMAP 4.2's CPU matcher gave other matches for a few pairs in 1 run of 5 at two
# threads, and the mapper's and bundle adjustments' multi-threaded Ceres sums in thread order, so
# the same database mapped to another focal (1847 vs 1888 px). Extraction keeps `num_threads`:
# its features are the same at any count once image ids are fixed in name order.
MATCH_THREADS = 1
SOLVER_THREADS = 1


class SfmFailure(GhostError):
    """The footage could not be reconstructed (not a bug, not a bad setting)."""


@dataclass(frozen=True)
class SparseModel:
    """One reconstructed model as plain arrays (pycolmap objects neither pickle nor hash)."""

    model_id: int
    camera: Camera
    frame_indices: np.ndarray  # (N,) int, sorted
    rotations: np.ndarray  # (N, 3, 3) world -> camera
    translations: np.ndarray  # (N, 3)
    points_xyz: np.ndarray  # (P, 3) world
    observation_frame: np.ndarray  # (M,) frame index of each 2D observation
    observation_point: np.ndarray  # (M,) row into points_xyz
    observation_xy: np.ndarray  # (M, 2) keypoint pixel coordinates
    mean_reprojection_error: float

    @property
    def num_frames(self) -> int:
        return len(self.frame_indices)


@dataclass(frozen=True)
class SfmResult:
    models: tuple[SparseModel, ...]
    camera_model: str
    model_dirs: tuple[Path, ...]  # COLMAP binary models, same order as `models`
    notes: tuple[str, ...]  # why a fallback or choice was made, for the QC summary
    database: Path | None = None  # features and matches, for mapping again (`reconstruct(features=)`)


@dataclass(frozen=True)
class _Attempt:
    reconstructions: dict
    registered: int  # frames the mapper registered, of those it was given
    reprojection_error: float
    notes: tuple[str, ...]
    map_every: int = 1  # the mapper was given 1 frame in this many (`_mapped_names`)


class _Watcher:
    """Sends a ProgressEvent every PROGRESS_INTERVAL_S while a COLMAP call runs.

    `count()` is polled from this thread: rows of the feature database (read-only SQLite, so
    COLMAP's writer is never blocked) or the mapper's registrations. Errors while polling
    (a locked database) keep the last count; the watcher never fails the reconstruction."""

    def __init__(self, progress: Progress | None, stage: Stage, total: int, count: Callable[[], int]) -> None:
        self.progress, self.stage, self.total, self.count = progress, stage, total, count
        self.stopped = threading.Event()
        self.done = 0
        self.thread = threading.Thread(target=self._run, name=f"sfm-progress-{stage.value}", daemon=True)

    def _poll(self) -> None:
        try:
            self.done = min(max(int(self.count()), self.done), self.total)
        except (sqlite3.Error, OSError):
            pass
        if self.progress is not None:
            self.progress(ProgressEvent(self.stage, self.done, self.total))
        logger.debug("sfm %s: %d/%d", self.stage.value, self.done, self.total)

    def _run(self) -> None:
        while not self.stopped.wait(PROGRESS_INTERVAL_S):
            self._poll()

    def __enter__(self) -> _Watcher:
        if self.progress is not None:
            self.progress(ProgressEvent(self.stage, 0, self.total))
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stopped.set()
        self.thread.join()
        if exc[0] is None:
            self.done = self.total if self.stage is not Stage.MAP else self.done
            self._poll()


def _count_rows(database: Path, table: str) -> Callable[[], int]:
    def count() -> int:
        with sqlite3.connect(f"file:{database}?mode=ro", uri=True, timeout=0.5) as connection:
            return int(connection.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0])

    return count


def _quiet_colmap() -> None:
    """COLMAP logs to stderr only when ghost's own log is at DEBUG. pycolmap's mapping and
    bundle-adjustment calls can leave COLMAP's level at INFO, so this is set again after them."""
    import pycolmap

    pycolmap.logging.minloglevel = 0 if logger.isEnabledFor(logging.DEBUG) else 2


def frame_index_of(image_name: str) -> int:
    """Frame images are named by their 0-based index in the sampled sequence."""
    return int(Path(image_name).stem)


def reconstruct(
    image_dir: Path,
    image_names: list[str],
    work_dir: Path,
    config: SfmConfig,
    progress: Progress | None = None,
    features: Path | None = None,
) -> SfmResult:
    """Reconstruct the frames `image_names` of `image_dir`; scratch files go to `work_dir`.

    `features`: the database of an earlier `reconstruct` of the same frames and camera settings
    (`SfmResult.database`); its features and matches are reused and only the mapping runs again
    (another seed or initial pair: both are repeatable, so extraction and matching are too).
    `progress` hears Stage.EXTRACT (frames), MATCH (pairs) and MAP (frames registered) at
    least every PROGRESS_INTERVAL_S, and REFIT as each `auto` candidate is refit."""
    import pycolmap

    _validate(config)
    pycolmap.set_random_seed(config.random_seed)
    _quiet_colmap()
    work_dir.mkdir(parents=True, exist_ok=True)
    if len(image_names) < config.min_model_frames:
        raise SfmFailure(f"too few frames for SfM: {len(image_names)} < {config.min_model_frames}")
    notes: list[str] = []
    database = work_dir / "features.db"
    if features is None:
        _extract_features(database, image_dir, image_names, config, progress)
    else:
        shutil.copyfile(features, database)
    match = features is None

    if config.intrinsics is not None:
        model_name, params, prior = config.camera_model, tuple(config.intrinsics), True
    elif config.mapper == "incremental" and config.camera_model == "auto":
        return _auto_incremental(database, image_dir, work_dir, config, notes, progress, match)
    elif config.mapper == "global":
        # GLOMAP needs a focal prior: a short incremental pass on the first frames gives it.
        model_name, params, calibration_notes = _self_calibrate(
            database, image_dir, image_names, work_dir, config
        )
        notes.extend(calibration_notes)
        prior = True
    else:
        model_name, params, prior = config.camera_model, None, config.camera_model in FISHEYE_MODELS
        if prior:
            notes.append(f"{model_name}: focal prior {config.focal_length_factor} x max(W, H)")

    _set_camera(database, model_name, params, prior, config)
    attempt = _match_and_map(
        database,
        image_dir,
        work_dir / "sparse",
        config,
        fixed=config.intrinsics is not None,
        progress=progress,
        match=match,
    )
    notes.extend(attempt.notes)
    return _collect(database, attempt, model_name, work_dir / "sparse", notes, config)


def _auto_incremental(
    database: Path,
    image_dir: Path,
    work_dir: Path,
    config: SfmConfig,
    notes: list[str],
    progress: Progress | None,
    match: bool = True,
) -> SfmResult:
    """Map once with the first candidate, refit the others on that model, keep the best fit."""
    first, *others = _candidates_first_without_prior(config)
    _set_camera(database, first, None, False, config)
    attempt = _match_and_map(
        database, image_dir, work_dir / "sparse", config, fixed=False, progress=progress, match=match
    )
    notes.extend(attempt.notes)
    num_images = len(_mapped_names(database, replace(config, map_every=attempt.map_every)))  # it was given
    results = [(first, attempt, work_dir / "sparse")]
    remap = attempt.registered < config.auto_remap_below * num_images
    best = _largest(attempt.reconstructions)
    focal = float(best.cameras[next(iter(best.cameras))].mean_focal_length()) if best is not None else None
    for model_name in others:
        if remap:
            candidate_db = work_dir / f"candidate_{model_name}.db"
            shutil.copyfile(database, candidate_db)
            params = _default_params(model_name, focal, *_camera_size(candidate_db)) if focal else None
            _set_camera(
                candidate_db, model_name, params, model_name in FISHEYE_MODELS or params is not None, config
            )
            out_dir = work_dir / f"sparse_{model_name}"
            candidate = _match_and_map(
                candidate_db, image_dir, out_dir, config, fixed=False, progress=progress
            )
            results.append((model_name, candidate, out_dir))
        elif attempt.reconstructions:
            if progress is not None:
                progress(ProgressEvent(Stage.REFIT, 0, 1))
            results.append(
                (
                    model_name,
                    _refit(attempt, model_name),
                    work_dir / f"sparse_{model_name}",
                )
            )
    for model_name, candidate, _ in results:
        how = "mapped" if model_name == first or remap else "refit on its model"
        error = (
            f"{candidate.reprojection_error:.3f} px"
            if np.isfinite(candidate.reprojection_error)
            else "did not converge"
        )
        notes.append(
            f"auto {model_name} ({how}): {candidate.registered}/{num_images} frames, reprojection error "
            f"{error}"
        )
        logger.info(notes[-1])
    model_name, chosen, out_dir = _pick(results)
    notes.append(f"camera model {model_name} (most frames, lowest reprojection error)")
    logger.info(notes[-1])
    return _collect(database, chosen, model_name, out_dir, notes, config)


def _candidates_first_without_prior(config: SfmConfig) -> list[str]:
    """SIMPLE_RADIAL needs no focal prior, so it goes first and gives the others theirs."""
    candidates = list(config.auto_candidates) if config.camera_model == "auto" else [config.camera_model]
    if "SIMPLE_RADIAL" in candidates:
        candidates.remove("SIMPLE_RADIAL")
        candidates.insert(0, "SIMPLE_RADIAL")
    return candidates


def _pick(results: list):
    """Most frames registered (within 5 %), then the lowest mean reprojection error."""
    most = max(result[1].registered for result in results)
    eligible = [result for result in results if result[1].registered >= 0.95 * most]
    return min(eligible, key=lambda result: result[1].reprojection_error)


def _adjust_whole(reconstruction, options) -> None:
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


def _refit(attempt: _Attempt, model_name: str) -> _Attempt:
    """The same poses and points under another camera model, refined by bundle adjustment."""
    import pycolmap

    options = pycolmap.BundleAdjustmentOptions()
    options.ceres.solver_options.num_threads = SOLVER_THREADS  # COLMAP's default: every core
    options.refine_focal_length = True
    options.refine_extra_params = True
    options.refine_principal_point = False
    options.print_summary = False
    # From another model's poses the fit converges within a few 0.01 px by then (74 full
    # iterations took 8.6 s on 150 frames); a candidate that is still worse is not the lens.
    options.ceres.solver_options.max_num_iterations = REFIT_MAX_ITERATIONS
    reconstructions = {}
    for key, reconstruction in attempt.reconstructions.items():
        refit = pycolmap.Reconstruction(reconstruction)
        for camera_id, camera in reconstruction.cameras.items():
            params = _default_params(
                model_name, float(camera.mean_focal_length()), camera.width, camera.height
            )
            replacement = pycolmap.Camera(
                model=model_name, width=camera.width, height=camera.height, params=list(params)
            )
            replacement.camera_id = camera_id
            refit.cameras[camera_id] = replacement
        _adjust_whole(refit, options)
        reconstructions[key] = refit
    errors = [rec.compute_mean_reprojection_error() for rec in reconstructions.values()]
    error = float(np.mean(errors)) if errors else float("inf")
    # A refit that diverged (seen once: 1e152 px on a straight road) is simply not this lens.
    return _Attempt(
        reconstructions,
        attempt.registered,
        error if error < REFIT_MAX_ERROR_PX else float("inf"),
        (),
        attempt.map_every,
    )


def _validate(config: SfmConfig) -> None:
    if config.camera_model not in CAMERA_MODEL_CHOICES:
        raise GhostError(
            f"unknown camera model {config.camera_model!r}; choose one of {', '.join(CAMERA_MODEL_CHOICES)}"
        )
    if config.mapper not in MAPPERS:
        raise GhostError(f"mapper must be one of {', '.join(MAPPERS)}, got {config.mapper!r}")
    if config.intrinsics is not None and config.camera_model == "auto":
        raise GhostError("--intrinsics needs --camera-model (e.g. PINHOLE for fx,fy,cx,cy)")
    if config.device not in SFM_DEVICES:
        raise GhostError(f"device must be one of {', '.join(SFM_DEVICES)}, got {config.device!r}")
    if config.map_every < 1:
        raise GhostError(f"map_every must be at least 1 (1 maps every frame), got {config.map_every}")


def _device(config: SfmConfig):
    import pycolmap

    if config.device == "cuda" and not pycolmap.has_cuda:
        raise GhostError("--device cuda needs pycolmap-cuda12 (pip install 'ghost[cuda]')")
    use_cuda = config.device == "cuda" or (config.device == "auto" and pycolmap.has_cuda)
    return pycolmap.Device.cuda if use_cuda else pycolmap.Device.cpu


def _extract_features(
    database: Path,
    image_dir: Path,
    image_names: list[str],
    config: SfmConfig,
    progress: Progress | None = None,
) -> None:
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"  # replaced by _set_camera; keypoints do not depend on it
    reader.default_focal_length_factor = config.focal_length_factor
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = config.max_num_features
    extraction.sift.first_octave = config.first_octave
    extraction.num_threads = config.num_threads
    # Image ids in name order, before extracting: the extractor's threads would number images
    # in the order they finish, and the mapper breaks ties by id (docs/labeling.md, "Reproducible").
    pycolmap.Database.open(database).close()
    pycolmap.import_images(database, image_dir, pycolmap.CameraMode.SINGLE, list(image_names), reader)
    with _Watcher(progress, Stage.EXTRACT, len(image_names), _count_rows(database, "keypoints")):
        pycolmap.extract_features(
            database,
            image_dir,
            image_names=list(image_names),
            camera_mode=pycolmap.CameraMode.SINGLE,
            reader_options=reader,
            extraction_options=extraction,
            device=_device(config),
        )


def _set_camera(database: Path, model_name: str, params, prior_focal: bool, config: SfmConfig) -> None:
    """Give the single camera its model, parameters and focal prior."""
    import pycolmap

    db = pycolmap.Database.open(database)
    try:
        (camera,) = db.read_all_cameras()
        if params is None:
            focal = config.focal_length_factor * max(camera.width, camera.height)
            params = _default_params(model_name, focal, camera.width, camera.height)
        new_camera = pycolmap.Camera(
            model=model_name, width=camera.width, height=camera.height, params=list(params)
        )
        new_camera.camera_id = camera.camera_id
        new_camera.has_prior_focal_length = prior_focal
        db.update_camera(new_camera)
    finally:
        db.close()


def _default_params(model_name: str, focal: float, width: int, height: int) -> tuple[float, ...]:
    from ghost_tasks.camera import MODEL_PARAMS

    values = {"f": focal, "fx": focal, "fy": focal, "cx": width / 2, "cy": height / 2}
    return tuple(values.get(name, 0.0) for name in MODEL_PARAMS[model_name])


def _match_and_map(
    database: Path,
    image_dir: Path,
    out_dir: Path,
    config: SfmConfig,
    fixed: bool,
    progress: Progress | None = None,
    match: bool = True,
) -> _Attempt:
    """Match (unless `match` is False: the database is matched), then map 1 frame in
    `map_every`; every frame when that leaves most unregistered (a short or poorly textured
    unit: too few frames for the mapper to start from)."""
    if match:
        _match(database, config, progress)
    attempt = _map_from_either_init(database, image_dir, out_dir, config, fixed, progress)
    num_mapped = len(_mapped_names(database, config))
    if attempt.map_every == 1 or attempt.registered >= RETRY_BELOW * num_mapped:
        return attempt
    every_dir = out_dir.with_name(out_dir.name + "_every")
    every = _map_from_either_init(
        database, image_dir, every_dir, replace(config, map_every=1), fixed, progress
    )
    note = (
        f"1 frame in {attempt.map_every} mapped: {attempt.registered}/{num_mapped} registered; "
        f"every frame mapped: {every.registered}/{_num_images(database)}"
    )
    return _keep_more_registered(attempt, out_dir, every, every_dir, note)


def _map_from_either_init(
    database: Path,
    image_dir: Path,
    out_dir: Path,
    config: SfmConfig,
    fixed: bool,
    progress: Progress | None = None,
) -> _Attempt:
    if out_dir.exists():
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True)
    num_images = len(_mapped_names(database, config))
    relaxed_first = config.mapper == "incremental" and config.relaxed_init_first
    attempt = _map(
        database, image_dir, out_dir, config, relaxed=relaxed_first, fixed=fixed, progress=progress
    )
    if config.mapper == "incremental" and attempt.registered < RETRY_BELOW * num_images:
        retry_dir = out_dir.with_name(out_dir.name + "_retry")
        if retry_dir.exists():
            shutil.rmtree(retry_dir)
        retry_dir.mkdir(parents=True)
        retry = _map(
            database, image_dir, retry_dir, config, relaxed=not relaxed_first, fixed=fixed, progress=progress
        )
        first, second = ("relaxed", "default") if relaxed_first else ("default", "relaxed")
        note = (
            f"{first} init registered {attempt.registered}/{num_images} frames; "
            f"{second} init registered {retry.registered}"
        )
        return _keep_more_registered(attempt, out_dir, retry, retry_dir, note)
    return attempt


def _keep_more_registered(
    first: _Attempt, first_dir: Path, second: _Attempt, second_dir: Path, note: str
) -> _Attempt:
    """Of two mappings, the one that registered more frames, left in `first_dir`, with `note`."""
    logger.info(note)
    if second.registered > first.registered:
        shutil.rmtree(first_dir)
        second_dir.rename(first_dir)
        return replace(second, notes=second.notes + (note,))
    shutil.rmtree(second_dir)
    return replace(first, notes=first.notes + (note,))


def _num_images(database: Path) -> int:
    import pycolmap

    db = pycolmap.Database.open(database)
    try:
        return db.num_images()
    finally:
        db.close()


def _all_names(database: Path) -> list[str]:
    import pycolmap

    db = pycolmap.Database.open(database)
    try:
        return sorted(image.name for image in db.read_all_images())
    finally:
        db.close()


def _mapped_names(database: Path, config: SfmConfig) -> list[str]:
    """The frames the mapper reconstructs: every `map_every`-th in order, and the last one, so
    the model spans the unit; `_register_between` adds the others (incremental mapper, units of
    at least `map_every_from` frames)."""
    names = _all_names(database)
    thinned = config.mapper == "incremental" and len(names) >= config.map_every_from
    step = config.map_every if thinned else 1
    mapped = names[::step]
    if names and mapped[-1] != names[-1]:
        mapped.append(names[-1])
    return mapped


def _register_between(database: Path, attempt: _Attempt, config: SfmConfig) -> tuple[_Attempt, str | None]:
    """Register the frames the mapper left out (`map_every`) to its models by PnP, camera fixed.

    Each goes to the largest model that takes it (pycolmap's IncrementalMapper: 2D-3D matches
    through its mapped neighbours, RANSAC, pose refinement) and triangulates its own points; then
    one global bundle adjustment over all frames (`adjust_after_register`)."""
    import pycolmap

    _quiet_colmap()
    mapped = set(_mapped_names(database, replace(config, map_every=attempt.map_every)))
    db = pycolmap.Database.open(database)
    try:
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
                _adjust_all(mapper, pipeline, options, config)
            mapper.end_reconstruction(False)
    finally:
        db.close()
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


def _adjust_all(mapper, pipeline, options, config: SfmConfig) -> None:
    """One global bundle adjustment over the mapped and the registered frames together, with the
    mapper's own global-BA settings: the thinned model's tracks are half as long."""
    pipeline.ba_global_max_num_iterations = config.ba_global_max_iterations
    pipeline.ba_refine_focal_length = config.intrinsics is None
    pipeline.ba_refine_extra_params = config.intrinsics is None
    options.ba_global_ignore_redundant_points3D = config.ba_global_ignore_redundant_points
    ba_options = pipeline.get_global_bundle_adjustment()
    ba_options.print_summary = False
    mapper.adjust_global_bundle(options, ba_options)


def _match(database: Path, config: SfmConfig, progress: Progress | None = None) -> None:
    import pycolmap

    db = pycolmap.Database.open(database)
    try:
        db.clear_matches()
        db.clear_two_view_geometries()
        num_images = db.num_images()
    finally:
        db.close()
    matching = pycolmap.FeatureMatchingOptions()
    matching.sift.max_ratio = config.max_ratio
    matching.num_threads = MATCH_THREADS
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = config.overlap
    pairing.quadratic_overlap = config.quadratic_overlap
    pairing.num_threads = MATCH_THREADS
    verification = pycolmap.TwoViewGeometryOptions()
    verification.min_num_inliers = config.min_num_inliers
    verification.ransac.random_seed = config.random_seed
    # Pairs the sequential matcher will try: each frame with its `overlap` successors.
    pairs = sum(min(config.overlap, num_images - 1 - index) for index in range(num_images))
    with _Watcher(progress, Stage.MATCH, max(pairs, 1), _count_rows(database, "two_view_geometries")):
        pycolmap.match_sequential(
            database,
            matching_options=matching,
            pairing_options=pairing,
            verification_options=verification,
            device=_device(config),
        )


def _map(
    database: Path,
    image_dir: Path,
    out_dir: Path,
    config: SfmConfig,
    relaxed: bool,
    fixed: bool,
    progress: Progress | None = None,
) -> _Attempt:
    import pycolmap

    mapped = _mapped_names(database, config)
    thinned = len(mapped) < _num_images(database)
    if config.mapper == "global":
        options = pycolmap.GlobalPipelineOptions()
        options.num_threads = SOLVER_THREADS
        options.random_seed = config.random_seed
        options.min_model_size = config.min_model_frames
        if fixed:
            options.mapper.bundle_adjustment.refine_focal_length = False
            options.mapper.bundle_adjustment.refine_extra_params = False
        with _Watcher(progress, Stage.MAP, len(mapped), lambda: 0):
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
        with _Watcher(progress, Stage.MAP, len(mapped), lambda: registered[0] + 2 if registered[0] else 0):
            reconstructions = pycolmap.incremental_mapping(
                database, image_dir, out_dir, options, next_image_callback=next_image
            )
    _quiet_colmap()
    reconstructions = {
        key: rec for key, rec in reconstructions.items() if rec.num_reg_images() >= config.min_model_frames
    }
    registered = sum(rec.num_reg_images() for rec in reconstructions.values())
    errors = [rec.compute_mean_reprojection_error() for rec in reconstructions.values()]
    return _Attempt(
        reconstructions,
        registered,
        float(np.mean(errors)) if errors else float("inf"),
        (),
        config.map_every if thinned else 1,
    )


def _self_calibrate(
    database: Path, image_dir: Path, image_names: list[str], work_dir: Path, config: SfmConfig
) -> tuple[str, tuple[float, ...], list[str]]:
    """Pick the camera model (and a focal prior) from a short pass over the first frames.

    SIMPLE_RADIAL needs no focal prior, so it runs first and its refined focal becomes the
    prior for fisheye candidates, which COLMAP 4 cannot verify without one.
    """
    subset = image_names[: config.calibration_frames]
    candidates = _candidates_first_without_prior(config)
    notes: list[str] = []
    calibration_db = work_dir / "calibration.db"
    if len(subset) == len(image_names):
        shutil.copyfile(database, calibration_db)
    else:
        _extract_features(calibration_db, image_dir, subset, config)
    focal_prior: float | None = None
    results: list[tuple[str, tuple[float, ...], _Attempt]] = []
    for model_name in candidates:
        candidate_db = work_dir / f"calibration_{model_name}.db"
        shutil.copyfile(calibration_db, candidate_db)
        wants_prior = model_name in FISHEYE_MODELS or config.mapper == "global"
        params = None
        if wants_prior and focal_prior is not None:
            params = _default_params(model_name, focal_prior, *_camera_size(candidate_db))
        # Fisheye needs a prior even without a calibrated focal (then COLMAP's 1.2 max(W, H) guess).
        has_prior = model_name in FISHEYE_MODELS or params is not None
        _set_camera(candidate_db, model_name, params, has_prior, config)
        calibration_config = replace(config, mapper="incremental")
        attempt = _match_and_map(
            candidate_db, image_dir, work_dir / f"calibration_{model_name}", calibration_config, fixed=False
        )
        best = _largest(attempt.reconstructions)
        if best is not None:
            camera = best.cameras[next(iter(best.cameras))]
            refined = tuple(float(value) for value in camera.params)
            if focal_prior is None:
                focal_prior = float(camera.mean_focal_length())
            results.append((model_name, refined, attempt))
        notes.append(
            f"calibration {model_name}: {attempt.registered}/{len(subset)} frames, "
            f"reprojection error {attempt.reprojection_error:.3f} px"
        )
        logger.info(notes[-1])
    if not results:
        raise SfmFailure(
            f"self-calibration failed: no camera model ({', '.join(candidates)}) reconstructed "
            f"the first {len(subset)} frames"
        )
    model_name, attempt, params = _pick([(name, attempt, params) for name, params, attempt in results])
    notes.append(f"camera model {model_name} (most frames, lowest reprojection error)")
    logger.info(notes[-1])
    return model_name, params, notes


def _camera_size(database: Path) -> tuple[int, int]:
    import pycolmap

    db = pycolmap.Database.open(database)
    try:
        (camera,) = db.read_all_cameras()
        return camera.width, camera.height
    finally:
        db.close()


def _largest(reconstructions: dict):
    if not reconstructions:
        return None
    return max(reconstructions.values(), key=lambda rec: rec.num_reg_images())


def _collect(
    database: Path, attempt: _Attempt, model_name: str, sparse_dir: Path, notes: list[str], config: SfmConfig
) -> SfmResult:
    attempt, note = _register_between(database, attempt, config)
    if note is not None:
        notes.append(note)
    ordered = sorted(attempt.reconstructions.items(), key=lambda item: -item[1].num_reg_images())
    models: list[SparseModel] = []
    model_dirs: list[Path] = []
    for new_id, (key, reconstruction) in enumerate(ordered):
        model_dir = sparse_dir / str(key)
        model_dir.mkdir(parents=True, exist_ok=True)
        reconstruction.write_binary(str(model_dir))
        models.append(to_sparse_model(reconstruction, new_id))
        model_dirs.append(model_dir)
    if not models:
        notes.append("no model reached the minimum size")
    return SfmResult(tuple(models), model_name, tuple(model_dirs), tuple(notes), database)


def to_sparse_model(reconstruction, model_id: int) -> SparseModel:
    """Copy a pycolmap.Reconstruction into plain arrays."""
    (camera_id,) = list(reconstruction.cameras)[:1]
    colmap_camera = reconstruction.cameras[camera_id]
    camera = Camera(
        colmap_camera.model.name,
        int(colmap_camera.width),
        int(colmap_camera.height),
        tuple(float(value) for value in colmap_camera.params),
    )
    point_ids = np.array(sorted(reconstruction.point3D_ids()), dtype=np.int64)
    row_of_point = {int(point_id): row for row, point_id in enumerate(point_ids)}
    points_xyz = np.array([reconstruction.points3D[int(pid)].xyz for pid in point_ids]).reshape(-1, 3)
    frames, rotations, translations = [], [], []
    obs_frame, obs_point, obs_xy = [], [], []
    for image in reconstruction.images.values():
        if not image.has_pose:
            continue
        frame_index = frame_index_of(image.name)
        pose = image.cam_from_world()
        frames.append(frame_index)
        rotations.append(pose.rotation.matrix())
        translations.append(np.asarray(pose.translation))
        for point2d in image.points2D:
            if point2d.has_point3D():
                obs_frame.append(frame_index)
                obs_point.append(row_of_point[int(point2d.point3D_id)])
                obs_xy.append(point2d.xy)
    order = np.argsort(frames)
    return SparseModel(
        model_id=model_id,
        camera=camera,
        frame_indices=np.asarray(frames, dtype=np.int64)[order],
        rotations=np.asarray(rotations).reshape(-1, 3, 3)[order],
        translations=np.asarray(translations).reshape(-1, 3)[order],
        points_xyz=points_xyz,
        observation_frame=np.asarray(obs_frame, dtype=np.int64),
        observation_point=np.asarray(obs_point, dtype=np.int64),
        observation_xy=np.asarray(obs_xy, dtype=float).reshape(-1, 2),
        mean_reprojection_error=float(reconstruction.compute_mean_reprojection_error()),
    )
