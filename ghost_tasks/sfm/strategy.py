"""Which COLMAP calls to make and when to try again: every retry and remap of a unit is here.

- `auto` picks the camera model per reconstruction: it maps once with SIMPLE_RADIAL (no focal
  prior needed), refits the other candidates by bundle adjustment on that model and keeps the
  lowest reprojection error; only when SIMPLE_RADIAL registers few frames are the others mapped
  from scratch. COLMAP 4 treats fisheye pairs without a focal prior as degenerate, so fisheye
  cameras always get one.
- Pure forward motion defeats COLMAP's initial-pair test: the mapper starts from a relaxed
  initial pair and retries with COLMAP's defaults when that leaves most frames unregistered.
- The mapper reconstructs every `map_every`-th frame; the rest are registered by PnP after.
- A mapping whose frames' windows are implausible is mapped again from the same features
  (`remap_while_bent`): the caller judges the labels, this module owns the retries.
- A unit left mostly unregistered is mapped again with the camera another unit of the video
  self-calibrated (`with_video_camera`; the pipeline picks the unit, `RETRY_BELOW`).
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TypeVar

import numpy as np

from ghost_tasks.camera import FISHEYE_MODELS
from ghost_tasks.config import FramesConfig, SfmConfig
from ghost_tasks.progress import Progress, ProgressEvent, Stage
from ghost_tasks.sfm import colmap
from ghost_tasks.sfm.database import camera_size, default_params, num_images, set_camera
from ghost_tasks.sfm.types import Attempt, SfmFailure, SfmResult, SparseModel, to_sparse_model

logger = logging.getLogger(__name__)

RETRY_BELOW = 0.5  # a mapping that registers under this share of its frames is tried another way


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
    least every PROGRESS_INTERVAL_S, REFIT as each `auto` candidate is refit, and REGISTER as the
    frames the mapper left out are registered by PnP. Units in threads of one process extract
    side by side and take turns for the rest (`colmap.random_turn`); QUEUED while one waits.

    A unit whose SIFT saw fewer pixels than a real dashcam frame needs, and that leaves most
    frames out of every model, is extracted, matched and mapped once more (`_another_look`), and
    the result that registers more is kept, with the config that made it (`SfmResult.config`,
    which remaps then start from). Measured on real clips (docs/labeling.md, "Speed at 720p"): a
    640x360 clip enlarged to 1280x720 registered 0 of its 72 keyframes under the pixel budget, all
    72 on the full frame; the same clip at its own 640x360 registered none, all with SIFT on the
    frame enlarged 2x and COLMAP's pixel thresholds halved."""
    config.check()
    colmap.quiet_colmap()
    if len(image_names) < config.min_model_frames:
        raise SfmFailure(f"too few frames for SfM: {len(image_names)} < {config.min_model_frames}")
    failure = None
    try:
        result = _extract_and_reconstruct(image_dir, image_names, work_dir, config, progress, features)
    except SfmFailure as error:  # the global mapper's self-calibration found no camera
        result, failure = None, error
    look = None if features is not None else _another_look(work_dir / "features.db", config)
    registered = 0 if result is None else _registered(result)
    if look is None or registered >= RETRY_BELOW * len(image_names):
        if result is None:
            raise failure
        return result
    first, then, folder, retry_config = look
    retry = _extract_and_reconstruct(image_dir, image_names, work_dir / folder, retry_config, progress)
    note = f"{first} registered {registered}/{len(image_names)} frames; {then} {_registered(retry)}"
    logger.info(note)
    kept = retry if result is None or _registered(retry) > registered else result
    return replace(kept, notes=(*kept.notes, note))


def _another_look(database: Path, config: SfmConfig) -> tuple[str, str, str, SfmConfig] | None:
    """How else to extract a unit that registered too few frames, or None: (what ran, what runs
    instead, its scratch folder, its config).

    - SIFT under the pixel budget: the full frame.
    - A frame smaller than the paper's 1280x720 (FramesConfig.size) at SIFT's first octave 0:
      SIFT on the frame enlarged 2x (first_octave -1) and COLMAP's pixel thresholds halved,
      i.e. SfM as on a frame twice the size. Real footage is not always labeled enlarged to
      720p (`--size native`), and there SIFT at octave 0 kept 207 features per 640x360 frame
      against 643 per 1280x720 one."""
    if _sift_scaled_down(database, config):
        full_frame = replace(config, sift_max_pixels=None)
        return f"SIFT within {config.sift_max_pixels} pixels", "on the full frame", "full_frame", full_frame
    size = camera_size(database)
    if config.first_octave == 0 and max(size) < max(FramesConfig().size):
        enlarged = replace(config, first_octave=-1, pixel_error_scale=config.pixel_error_scale / 2)
        return f"SIFT on the {size[0]}x{size[1]} frame", "on the frame enlarged 2x", "enlarged", enlarged
    return None


def _extract_and_reconstruct(
    image_dir: Path,
    image_names: list[str],
    work_dir: Path,
    config: SfmConfig,
    progress: Progress | None,
    features: Path | None = None,
) -> SfmResult:
    work_dir.mkdir(parents=True, exist_ok=True)
    database = work_dir / "features.db"
    if features is None:
        colmap.extract_features(database, image_dir, image_names, config, progress)
    else:
        shutil.copyfile(features, database)
    queued = None if progress is None else lambda: progress(ProgressEvent(Stage.QUEUED, 0, 1))
    with colmap.random_turn(config.random_seed, on_wait=queued):
        result = _match_and_reconstruct(
            database, image_dir, image_names, work_dir, config, progress, features is None
        )
    return replace(result, config=config)


def _sift_scaled_down(database: Path, config: SfmConfig) -> bool:
    """Whether SIFT saw the database's frames at fewer pixels than their own (the budget applied)."""
    return colmap.sift_long_side(camera_size(database), config.sift_max_pixels) is not None


def _registered(result: SfmResult) -> int:
    """Frames in any of the result's models (the mapper's and those PnP registered after)."""
    frames = [model.frame_indices for model in result.models]
    return len(np.unique(np.concatenate(frames))) if frames else 0


def _match_and_reconstruct(
    database: Path,
    image_dir: Path,
    image_names: list[str],
    work_dir: Path,
    config: SfmConfig,
    progress: Progress | None,
    match: bool,
) -> SfmResult:
    notes: list[str] = []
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

    set_camera(database, model_name, params, prior, config)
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
    return _collect(database, attempt, model_name, work_dir / "sparse", notes, config, progress)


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
    set_camera(database, first, None, False, config)
    attempt = _match_and_map(
        database, image_dir, work_dir / "sparse", config, fixed=False, progress=progress, match=match
    )
    notes.extend(attempt.notes)
    num_images = len(
        colmap.mapped_names(database, replace(config, map_every=attempt.map_every))
    )  # it was given
    results = [(first, attempt, work_dir / "sparse")]
    remap = attempt.registered < config.auto_remap_below * num_images and (
        config.retry_failed_mapping or not _too_few(attempt, num_images)
    )
    best = _largest(attempt.reconstructions)
    focal = float(best.cameras[next(iter(best.cameras))].mean_focal_length()) if best is not None else None
    for model_name in others:
        if remap:
            candidate_db = work_dir / f"candidate_{model_name}.db"
            shutil.copyfile(database, candidate_db)
            params = default_params(model_name, focal, *camera_size(candidate_db)) if focal else None
            set_camera(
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
                    colmap.refit(attempt, model_name),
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
    return _collect(database, chosen, model_name, out_dir, notes, config, progress)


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


def _match_and_map(
    database: Path,
    image_dir: Path,
    out_dir: Path,
    config: SfmConfig,
    fixed: bool,
    progress: Progress | None = None,
    match: bool = True,
) -> Attempt:
    """Match (unless `match` is False: the database is matched), then map 1 frame in
    `map_every`; every frame when that leaves most unregistered (a short or poorly textured
    unit: too few frames for the mapper to start from)."""
    if match:
        colmap.match(database, config, progress)
    attempt = _map_from_either_init(database, image_dir, out_dir, config, fixed, progress)
    num_mapped = len(colmap.mapped_names(database, config))
    if attempt.map_every == 1 or not _try_another_way(attempt, num_mapped, config):
        return attempt
    every_dir = out_dir.with_name(out_dir.name + "_every")
    every = _map_from_either_init(
        database, image_dir, every_dir, replace(config, map_every=1), fixed, progress
    )
    note = (
        f"1 frame in {attempt.map_every} mapped: {attempt.registered}/{num_mapped} registered; "
        f"every frame mapped: {every.registered}/{num_images(database)}"
    )
    return _keep_more_registered(attempt, out_dir, every, every_dir, note)


def _map_from_either_init(
    database: Path,
    image_dir: Path,
    out_dir: Path,
    config: SfmConfig,
    fixed: bool,
    progress: Progress | None = None,
) -> Attempt:
    if out_dir.exists():
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True)
    num_images = len(colmap.mapped_names(database, config))
    relaxed_first = config.mapper == "incremental" and config.relaxed_init_first
    attempt = colmap.map_frames(
        database, image_dir, out_dir, config, relaxed=relaxed_first, fixed=fixed, progress=progress
    )
    if config.mapper == "incremental" and _try_another_way(attempt, num_images, config):
        retry_dir = out_dir.with_name(out_dir.name + "_retry")
        if retry_dir.exists():
            shutil.rmtree(retry_dir)
        retry_dir.mkdir(parents=True)
        retry = colmap.map_frames(
            database, image_dir, retry_dir, config, relaxed=not relaxed_first, fixed=fixed, progress=progress
        )
        first, second = ("relaxed", "default") if relaxed_first else ("default", "relaxed")
        note = (
            f"{first} init registered {attempt.registered}/{num_images} frames; "
            f"{second} init registered {retry.registered}"
        )
        return _keep_more_registered(attempt, out_dir, retry, retry_dir, note)
    return attempt


def _too_few(attempt: Attempt, num_images: int) -> bool:
    return attempt.registered < RETRY_BELOW * num_images


def _try_another_way(attempt: Attempt, num_images: int, config: SfmConfig) -> bool:
    """Whether a mapping that registered too few of its `num_images` frames is tried another way;
    not where `SfmConfig.retry_failed_mapping` is off (the remap from the other initial pair)."""
    return config.retry_failed_mapping and _too_few(attempt, num_images)


def _keep_more_registered(
    first: Attempt, first_dir: Path, second: Attempt, second_dir: Path, note: str
) -> Attempt:
    """Of two mappings, the one that registered more frames, left in `first_dir`, with `note`."""
    logger.info(note)
    if second.registered > first.registered:
        shutil.rmtree(first_dir)
        second_dir.rename(first_dir)
        return replace(second, notes=second.notes + (note,))
    shutil.rmtree(second_dir)
    return replace(first, notes=first.notes + (note,))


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
        colmap.extract_features(calibration_db, image_dir, subset, config)
    focal_prior: float | None = None
    results: list[tuple[str, tuple[float, ...], Attempt]] = []
    for model_name in candidates:
        candidate_db = work_dir / f"calibration_{model_name}.db"
        shutil.copyfile(calibration_db, candidate_db)
        wants_prior = model_name in FISHEYE_MODELS or config.mapper == "global"
        params = None
        if wants_prior and focal_prior is not None:
            params = default_params(model_name, focal_prior, *camera_size(candidate_db))
        # Fisheye needs a prior even without a calibrated focal (then COLMAP's 1.2 max(W, H) guess).
        has_prior = model_name in FISHEYE_MODELS or params is not None
        set_camera(candidate_db, model_name, params, has_prior, config)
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


def _largest(reconstructions: dict):
    if not reconstructions:
        return None
    return max(reconstructions.values(), key=lambda rec: rec.num_reg_images())


def _collect(
    database: Path,
    attempt: Attempt,
    model_name: str,
    sparse_dir: Path,
    notes: list[str],
    config: SfmConfig,
    progress: Progress | None = None,
) -> SfmResult:
    if progress is not None:
        progress(ProgressEvent(Stage.REGISTER, 0, 1))
    attempt, note = colmap.register_between(database, attempt, config)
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


Mapping = TypeVar("Mapping")


def with_video_camera(config: SfmConfig, model_name: str, params) -> SfmConfig:
    """`config` for mapping a unit again with the video's camera from another of its units, kept
    fixed; a known camera lets a pure forward initial pair in (`video_camera_init_max_forward_motion`)."""
    return replace(
        config,
        camera_model=model_name,
        intrinsics=tuple(float(value) for value in params),
        relaxed_init_max_forward_motion=config.video_camera_init_max_forward_motion,
    )


def remap_variants(config: SfmConfig) -> list[tuple[str, SfmConfig]]:
    """Mappings to try on a bent unit, in order: the other initial pair, then other seeds.

    The other initial pair is tried alone, without ghost's fallbacks or COLMAP's relaxed retry:
    where it fails, they reach the first mapping's pair and map the first mapping again
    (`SfmConfig.retry_failed_mapping`)."""
    other = "default" if config.relaxed_init_first else "relaxed"
    other_pair = replace(config, relaxed_init_first=not config.relaxed_init_first, retry_failed_mapping=False)
    variants = [(f"{other} initial pair", other_pair)]
    variants += [
        (f"seed {config.random_seed + offset}", replace(config, random_seed=config.random_seed + offset))
        for offset in range(1, config.remap_seeds + 1)
    ]
    return variants[: config.remap_attempts]


def remap_while_bent(
    first: Mapping,
    map_again: Callable[[int, SfmConfig], Mapping],
    bent: Callable[[Mapping], int],
    kept_by: Callable[[Mapping], int],
    frames: int,
    config: SfmConfig,
    what: str,
) -> tuple[Mapping, str | None]:
    """Map again from the same features while `bent(mapping)` frames say the mapping is bent.

    A bent mapping is one outcome of a chaotic mapper (a wrong self-calibrated focal); another
    initial pair or seed is usually not bent (docs/labeling.md, "Correct before discarding").
    Each retry reuses the features and matches, so it costs one mapping. `map_again(n, config)`
    maps the n-th retry; the mapping with the highest `kept_by` is kept (the first of equals),
    with a note of what was tried, or (`first`, None) when nothing was. Mapping again stops once
    the mapping it would keep is not bent: a retry that fails (nothing registered, so nothing bent)
    or labels no more than the first fixes nothing."""
    variants = remap_variants(config)
    if bent(first) < config.remap_when_implausible * max(frames, 1) or not variants:
        return first, None
    tried, kept = [first], 0
    for index, (name, variant) in enumerate(variants):
        logger.warning(
            "%s: %d of %d frames implausible; mapping again (%s)", what, bent(tried[kept]), frames, name
        )
        tried.append(map_again(index + 1, variant))
        kept = max(range(len(tried)), key=lambda position: kept_by(tried[position]))
        if bent(tried[kept]) == 0:
            break
    names = ["first mapping"] + [name for name, _ in variants]
    summary = "; ".join(
        f"{names[index]}: {kept_by(mapping)} ok, {bent(mapping)} implausible"
        for index, mapping in enumerate(tried)
    )
    note = f"mapped again ({summary}): kept the {names[kept]}"
    logger.info("%s: %s", what, note)
    return tried[kept], note
