"""Store-facing units of work: ingest a video, label one unit, commit a video's labels.

Each takes and returns small values (URIs, ids, counts), never arrays or pycolmap objects,
so Prefect tasks can wrap them one to one and the CLI can run them in a loop.
"""

from __future__ import annotations

import logging
import tempfile
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2

from ghost_tasks import labeling
from ghost_tasks.config import FramesConfig, LabelConfig
from ghost_tasks.errors import InputError, StorageFull
from ghost_tasks.frames import WorkUnit, plan_units, read_frames
from ghost_tasks.memory import release_freed_heap
from ghost_tasks.progress import Progress, ProgressEvent, Stage, no_progress
from ghost_tasks.qc import STATUSES, summarize
from ghost_tasks.settings import UNIT_WORKERS, unit_threads

logger = logging.getLogger(__name__)


# COLMAP scratch per frame beside the frames themselves (database, models): measured peaks
# were 45 MiB for 150 synthetic 640x360 frames and 140 MiB for 300 KITTI frames, i.e.
# ~0.2-0.3 MB per frame once the JPEG frames are taken out; 0.4 MB leaves a margin.
SFM_SCRATCH_BYTES_PER_FRAME = 400_000


@dataclass(frozen=True)
class IngestResult:
    video_id: str
    store_uri: str
    source_uri: str
    num_frames: int
    units: tuple[WorkUnit, ...]
    reused: bool  # frames were already in the store


@dataclass(frozen=True)
class UnitOutcome:
    video_id: str
    unit_index: int
    shard_uri: str
    counts: dict[str, int]
    camera_heights: dict[str, float | None]  # "<unit>/<model>" -> height in model units
    camera_model: str
    notes: tuple[str, ...]
    seconds: float
    stage_seconds: dict[str, float] = field(default_factory=dict)
    reused: bool = False  # an intact staged shard of an earlier run was found in the store
    # The largest model's camera, {"model": COLMAP name, "params": [...]}: a unit of the same video
    # that SfM left unregistered is mapped again with it (`units_to_map_again`). None: no model.
    camera: dict | None = None
    camera_from: int | None = None  # the unit whose camera mapped this one again, fixed

    @property
    def mostly_unregistered(self) -> bool:
        """SfM left more than `RETRY_BELOW`'s share of the unit's frames out of every model."""
        from ghost_tasks.sfm import RETRY_BELOW

        return self.counts.get("unregistered", 0) > (1.0 - RETRY_BELOW) * sum(self.counts.values())

    def as_unit_meta(self, unit: WorkUnit) -> dict:
        """What the label shard's footer keeps, so a re-run can rebuild this outcome from the store."""
        values = asdict(self)
        for name in ("video_id", "unit_index", "shard_uri", "reused"):
            values.pop(name)
        return {"bounds": unit_bounds(unit), "outcome": values}

    @classmethod
    def from_unit_meta(cls, video_id: str, unit: WorkUnit, shard_uri: str, meta: dict) -> UnitOutcome:
        values = dict(meta["outcome"])
        values["notes"] = tuple(values.get("notes", ()))
        return cls(video_id=video_id, unit_index=unit.index, shard_uri=shard_uri, reused=True, **values)


@dataclass(frozen=True)
class CameraRetry:
    """Map a unit again with the camera another unit of its video self-calibrated, kept fixed."""

    from_unit: int
    model: str
    params: tuple[float, ...]
    first_ok: int  # ok frames of the unit's first mapping: the retry is staged only with more


def units_to_map_again(outcomes: list[UnitOutcome], config: LabelConfig) -> list[tuple[int, CameraRetry]]:
    """(position in `outcomes`, retry) for each unit SfM left mostly unregistered while another
    unit of the video mapped: one camera per video (paper §III-B), so the nearest such unit's
    camera (the earlier of two as near) maps it again (`SfmConfig.remap_with_video_camera`)."""
    sfm = config.sfm
    if not sfm.remap_with_video_camera or sfm.intrinsics is not None:
        return []
    donors = [
        outcome for outcome in outcomes if outcome.camera is not None and not outcome.mostly_unregistered
    ]
    retries = []
    for position, outcome in enumerate(outcomes):
        if not outcome.mostly_unregistered or outcome.camera_from is not None or not donors:
            continue
        donor = min(donors, key=lambda other: (abs(other.unit_index - outcome.unit_index), other.unit_index))
        camera = donor.camera
        retry = CameraRetry(
            donor.unit_index, camera["model"], tuple(camera["params"]), outcome.counts.get("ok", 0)
        )
        retries.append((position, retry))
    return retries


def map_again_with_video_camera(
    store_uri: str,
    ingest: IngestResult,
    config: LabelConfig,
    outcomes: list[UnitOutcome],
    progress: Progress = no_progress,
) -> list[UnitOutcome]:
    """`outcomes` with each unit of `units_to_map_again` replaced by its retry where that labels
    more frames ok (a retry that does not is never staged, so a re-run decides the same)."""
    outcomes = list(outcomes)
    for position, retry in units_to_map_again(outcomes, config):
        first = outcomes[position]
        unit = ingest.units[first.unit_index]
        logger.info(
            "%s unit %d: %d of %d frames unregistered; mapping again with unit %d's camera",
            ingest.video_id,
            unit.index,
            first.counts.get("unregistered", 0),
            sum(first.counts.values()),
            retry.from_unit,
        )
        again = label_unit(
            store_uri,
            ingest.video_id,
            unit,
            ingest.num_frames,
            config,
            progress,
            reuse_staged=False,
            retry=retry,
        )
        if again is not None:
            outcomes[position] = again
        else:
            note = (
                f"mapped again with unit {retry.from_unit}'s camera: no more frames ok than {retry.first_ok}"
            )
            outcomes[position] = replace(first, notes=(*first.notes, note))
    return outcomes


def unit_bounds(unit: WorkUnit) -> list[int]:
    """What makes two units the same work (with the video id and the label version)."""
    return [unit.index, unit.start, unit.own_start, unit.own_stop, unit.stop]


@dataclass(frozen=True)
class VideoSummary:
    video_id: str
    source_uri: str
    label_version: str
    frames: int
    counts: dict[str, int]
    yield_: float
    camera_heights: dict[str, float | None]
    models: int
    manifest_uri: str
    seconds: float
    reused: bool = False
    notes: tuple[str, ...] = field(default_factory=tuple)


def ingest_video(
    source_uri: str, store_uri: str, config: FramesConfig, progress: Progress = no_progress
) -> IngestResult:
    """Decode, sample and resize a video (or image folder) into the store's frame shards."""
    from storage import open_store
    from storage.names import video_id_of
    from storage.sources import absolute_source_uri, content_digest, local_source

    store = open_store(store_uri)
    with local_source(source_uri) as local_path:
        content_sha256 = content_digest(local_path)
        video_id = video_id_of(content_sha256, config.sampling(), local_path.stem or local_path.name)
        if store.has_frames(video_id):
            num_frames = int(store.video_meta(video_id)["num_frames"])
            return IngestResult(
                video_id, store.uri, source_uri, num_frames, tuple(plan_units(num_frames, config)), True
            )
        expected = _expected_frames(local_path, config)
        writer = store.frame_writer(video_id, config.image_format, config.jpeg_quality)
        width = height = 0
        num_frames = 0
        for frame in read_frames(local_path, config):
            height, width = frame.image.shape[:2]
            writer.add(frame.frame_index, frame.timestamp_s, frame.image)
            num_frames += 1
            progress(ProgressEvent(Stage.FRAMES, num_frames, max(expected, num_frames)))
        shard_uris = writer.close()
        if num_frames < config.min_frames:
            raise InputError(
                f"{source_uri}: too few frames ({num_frames} < {config.min_frames} after sampling at "
                f"{config.fps:g} fps)"
            )
        meta = {
            "source_uri": absolute_source_uri(source_uri),
            "source_name": local_path.name,
            "content_sha256": content_sha256,
            "fps": config.fps,
            "width": width,
            "height": height,
            "num_frames": num_frames,
        }
        store.commit_frames(video_id, meta, shard_uris)
    return IngestResult(
        video_id, store.uri, source_uri, num_frames, tuple(plan_units(num_frames, config)), False
    )


def _expected_frames(path: Path, config: FramesConfig) -> int:
    """Rough count of sampled frames, for the progress bar only."""
    if path.is_dir():
        from ghost_tasks.frames import image_folder_files

        return int(len(image_folder_files(path)) * min(1.0, config.fps / config.source_fps))
    capture = cv2.VideoCapture(str(path))
    try:
        count, fps = capture.get(cv2.CAP_PROP_FRAME_COUNT), capture.get(cv2.CAP_PROP_FPS)
    finally:
        capture.release()
    return int(count * min(1.0, config.fps / fps)) if fps and count > 0 else 0


def label_unit(
    store_uri: str,
    video_id: str,
    unit: WorkUnit,
    num_frames: int,
    config: LabelConfig,
    progress: Progress = no_progress,
    reuse_staged: bool = True,
    units_at_once: int = 1,
    retry: CameraRetry | None = None,
) -> UnitOutcome | None:
    """Label one unit from the store's frames and write its (uncommitted) label shard.

    A unit an earlier (failed or killed) run already staged in this store is reused when the
    store confirms its shard intact (the newest: a retry's, when one was staged);
    `reuse_staged=False` labels it again regardless. `units_at_once`: units sharing this
    machine's scratch disk now, each counted as this one. With `retry`, SfM maps the unit with
    that camera, and the shard is written (and the outcome returned) only when the unit gets
    more frames ok than `retry.first_ok`; otherwise None."""
    from storage import open_store

    store = open_store(store_uri)
    if reuse_staged:
        staged = store.staged_unit_labels(video_id, config.label_version, unit.index, unit_bounds(unit))
        if staged is not None:
            outcome = UnitOutcome.from_unit_meta(video_id, unit, *staged)
            logger.info("%s unit %d: reusing staged shard %s", video_id, unit.index, outcome.shard_uri)
            return outcome
    _check_scratch(store.frame_bytes(video_id, unit.start, unit.stop), unit, units_at_once)
    try:
        return _label_unit(store, video_id, unit, num_frames, config, progress, retry)
    finally:  # one unit's peak memory, however many a process labels (docs/labeling.md, "Speed and scale")
        release_freed_heap()


def _label_unit(
    store,
    video_id: str,
    unit: WorkUnit,
    num_frames: int,
    config: LabelConfig,
    progress: Progress,
    retry: CameraRetry | None = None,
) -> UnitOutcome | None:
    """SfM, heights, masks and the staged shard of one unit; its arrays and models are freed
    when this returns, before the caller trims the heap. The shard is under `config`'s label
    version, a retry's too: the retry is part of labeling at that version."""
    from ghost_tasks.sfm import with_video_camera
    from storage.schema import LabelRow

    started = time.perf_counter()
    sfm_config = config.sfm if retry is None else with_video_camera(config.sfm, retry.model, retry.params)
    with tempfile.TemporaryDirectory(prefix=f"ghost-{video_id[:24]}-{unit.index}-") as scratch:
        frames_dir = Path(scratch) / "frames"
        paths = [Path(path) for path in store.materialize_frames(video_id, unit.start, unit.stop, frames_dir)]
        result = labeling.label_unit(
            paths, unit, num_frames, Path(scratch) / "sfm", replace(config, sfm=sfm_config), progress
        )
        counts = Counter(label.status for label in result.labels)
        if retry is not None and counts.get("ok", 0) <= retry.first_ok:
            logger.info(
                "%s unit %d: the retry got %d ok, not staged", video_id, unit.index, counts.get("ok", 0)
            )
            return None
        frame_table = store.frames(video_id)
        timestamps = dict(zip(frame_table["frame_index"].to_pylist(), frame_table["timestamp_s"].to_pylist()))
        rows = [
            LabelRow(
                frame_index=label.frame_index,
                timestamp_s=float(timestamps.get(label.frame_index, label.frame_index / config.frames.fps)),
                status=label.status,
                reason=label.reason,
                camera_height=label.camera_height,
                model_id=label.model_id,
                mask=label.mask,
                keyframe=int(result.keyframe_of[label.frame_index - unit.start]),
            )
            for label in result.labels
        ]
        model_files = {
            model.model_id: {path.name: path.read_bytes() for path in model_dir.iterdir() if path.is_file()}
            for model, model_dir in zip(result.sfm.models, result.sfm.model_dirs)
        }
        notes = result.sfm.notes
        if retry is not None:
            camera_text = f"{retry.model} {', '.join(f'{value:.4g}' for value in retry.params)}"
            notes = (*notes, f"mapped again with unit {retry.from_unit}'s camera ({camera_text}), fixed")
        largest = result.sfm.models[0].camera if result.sfm.models else None
        outcome = UnitOutcome(
            video_id=video_id,
            unit_index=unit.index,
            shard_uri="",
            counts={status: counts.get(status, 0) for status in STATUSES},
            camera_heights={
                f"{unit.index}/{key}": value.camera_height for key, value in result.heights.items()
            },
            camera_model=result.sfm.camera_model,
            notes=notes,
            seconds=time.perf_counter() - started,
            stage_seconds=dict(result.stage_seconds),
            camera=None if largest is None else {"model": largest.model, "params": list(largest.params)},
            camera_from=None if retry is None else retry.from_unit,
        )
        shard_uri = store.write_unit_labels(
            video_id, config.label_version, unit.index, rows, model_files, outcome.as_unit_meta(unit)
        )
    return replace(outcome, shard_uri=shard_uri)


def _check_scratch(frame_bytes: int, unit: WorkUnit, units_at_once: int = 1) -> None:
    """Refuse a unit whose scratch (frames + COLMAP database) cannot fit, before SfM starts:
    COLMAP on a full disk fails deep inside, far from the reason (SQLite's SIGBUS kills the
    process). Units started together all see the disk still empty, so each counts them all."""
    import shutil

    folder = tempfile.gettempdir()
    needed = (frame_bytes + SFM_SCRATCH_BYTES_PER_FRAME * (unit.stop - unit.start)) * units_at_once
    free = shutil.disk_usage(folder).free
    if free < needed:
        beside = f" with {units_at_once} units side by side" if units_at_once > 1 else ""
        fewer = ", or label fewer units at once: --workers" if units_at_once > 1 else ""
        raise StorageFull(
            f"no space left for scratch in {folder}: unit {unit.index} "
            f"(frames {unit.start}-{unit.stop - 1}) needs about {needed:,} bytes{beside}, "
            f"{free:,} free (set TMPDIR to a larger disk{fewer})"
        )


def commit_video_labels(
    store_uri: str,
    ingest: IngestResult,
    config: LabelConfig,
    outcomes: list[UnitOutcome],
    seconds: float = 0.0,
) -> VideoSummary:
    """Commit all unit shards of a video as one label version, with its QC summary."""
    from storage import open_store

    store = open_store(store_uri)
    counts: Counter = Counter()
    heights: dict[str, float | None] = {}
    notes: list[str] = []
    for outcome in sorted(outcomes, key=lambda item: item.unit_index):
        counts.update(outcome.counts)
        heights.update(outcome.camera_heights)
        notes.extend(f"unit {outcome.unit_index}: {note}" for note in outcome.notes)
    summary = summarize(dict(counts), heights, notes) | {
        "camera_models": sorted({outcome.camera_model for outcome in outcomes}),
        "source_uri": ingest.source_uri,
        "seconds": seconds or sum(outcome.seconds for outcome in outcomes),
    }
    manifest_uri = store.commit_labels(
        ingest.video_id,
        config.label_version,
        config.version_dict(),
        summary,
        [outcome.shard_uri for outcome in outcomes],
    )
    return _summary_from(ingest, config.label_version, summary, manifest_uri, reused=False)


def _summary_from(
    ingest: IngestResult, version: str, summary: dict, manifest_uri: str, reused: bool
) -> VideoSummary:
    return VideoSummary(
        video_id=ingest.video_id,
        source_uri=ingest.source_uri,
        label_version=version,
        frames=int(summary["frames"]),
        counts=dict(summary["counts"]),
        yield_=float(summary["yield"]),
        camera_heights=dict(summary["camera_heights"]),
        models=int(summary["models"]),
        manifest_uri=manifest_uri,
        seconds=float(summary.get("seconds", 0.0)),
        reused=reused,
        notes=tuple(summary.get("notes", ())),
    )


def existing_summary(store_uri: str, ingest: IngestResult, config: LabelConfig) -> VideoSummary | None:
    """The committed summary when this video already has labels at this version (a no-op re-run)."""
    from storage import open_store

    store = open_store(store_uri)
    if not store.has_labels(ingest.video_id, config.label_version):
        return None
    summary = store.label_summary(ingest.video_id, config.label_version)
    return _summary_from(ingest, config.label_version, summary, store.uri, reused=True)


def label_units(
    store_uri: str,
    ingest: IngestResult,
    config: LabelConfig,
    progress: Progress = no_progress,
    workers: int = UNIT_WORKERS,
    reuse_staged: bool = True,
) -> list[UnitOutcome]:
    """Label every work unit of an ingested video, up to `workers` at once (in threads: COLMAP
    runs outside the GIL), each with its share of `config.sfm.num_threads`.

    After a failure no further unit starts; those already running finish and stay staged in
    the store, so a re-run reuses them. Then the units SfM left unregistered are mapped again,
    one at a time on all threads, with the video's camera (`map_again_with_video_camera`).
    Outcomes come in unit order."""
    lanes = max(1, min(workers, len(ingest.units)))
    threads = unit_threads(config.sfm.num_threads, lanes)
    unit_config = replace(config, sfm=replace(config.sfm, num_threads=threads))

    failed = threading.Event()

    def label_one(unit: WorkUnit) -> UnitOutcome | None:
        if failed.is_set():
            return None  # a unit failed (or the run was interrupted): start no more work
        try:
            return label_unit(
                store_uri,
                ingest.video_id,
                unit,
                ingest.num_frames,
                unit_config,
                progress,
                reuse_staged,
                units_at_once=lanes,
            )
        except BaseException:
            failed.set()
            raise

    if lanes == 1:
        outcomes = [label_one(unit) for unit in ingest.units]  # a failure raises before the next
    else:
        outcomes = _side_by_side(label_one, ingest, lanes, threads, failed)
    return map_again_with_video_camera(store_uri, ingest, config, outcomes, progress)


def _side_by_side(label_one, ingest: IngestResult, lanes: int, threads: int, failed: threading.Event):
    """`label_one` of every unit, `lanes` at once; the first failure stops the units not yet started."""
    logger.info(
        "%s: %d units, %d at once, %d COLMAP thread(s) each",
        ingest.video_id,
        len(ingest.units),
        lanes,
        threads,
    )
    pool = ThreadPoolExecutor(lanes, thread_name_prefix="ghost-unit")
    futures = [pool.submit(label_one, unit) for unit in ingest.units]
    try:
        for future in as_completed(futures):
            future.result()  # the first failure, as soon as it happens
        return [future.result() for future in futures]
    except BaseException:
        failed.set()  # units not yet started are skipped; running ones cannot be stopped
        raise
    finally:
        pool.shutdown(wait=True)


def label_video(
    source_uri: str,
    store_uri: str,
    config: LabelConfig,
    progress: Progress = no_progress,
    workers: int = UNIT_WORKERS,
) -> VideoSummary:
    """Ingest, label the units (`workers` at once), and commit: the CLI's path through one video."""
    started = time.perf_counter()
    ingest = ingest_video(source_uri, store_uri, config.frames, progress)
    done = existing_summary(store_uri, ingest, config)
    if done is not None:
        return done
    outcomes = label_units(store_uri, ingest, config, progress, workers)
    return commit_video_labels(store_uri, ingest, config, outcomes, time.perf_counter() - started)


def summary_dict(summary: VideoSummary) -> dict:
    values = asdict(summary)
    values["yield"] = values.pop("yield_")
    return values
