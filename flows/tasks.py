"""Prefect tasks around ghost_tasks.pipeline: one per video step and one per SfM work unit.

Tasks pass URIs and small frozen values, never arrays or pycolmap objects. Retries are for
transient I/O only; a GhostError (bad input or setting) fails once with its reason.
"""

from __future__ import annotations

import time

from prefect import get_run_logger, task
from prefect.artifacts import create_progress_artifact, update_progress_artifact
from prefect.cache_policies import NO_CACHE
from prefect.tasks import exponential_backoff

from ghost_tasks import pipeline
from ghost_tasks.config import FramesConfig, LabelConfig
from ghost_tasks.errors import GhostError
from ghost_tasks.frames import WorkUnit
from ghost_tasks.progress import ProgressEvent, Stage

COLMAP_TAG = "colmap"  # `prefect concurrency-limit create colmap N` caps concurrent SfM work units
RETRIES = 3
RETRY_BACKOFF_S = 10.0  # 10, 20, 40 s: long enough for an S3 throttle or a network blip
# Exceptions that say the input or the setting is wrong, even though they are OSErrors.
_DETERMINISTIC_OS_ERRORS = (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError)
# Client libraries of object stores whose errors are not always OSErrors.
_TRANSIENT_ERROR_MODULES = frozenset({"botocore", "aiobotocore", "aiohttp", "urllib3", "requests"})


def is_transient(error: BaseException) -> bool:
    """I/O that may work on a second try (network, S3, a busy disk), not a bad input."""
    if isinstance(error, (GhostError, *_DETERMINISTIC_OS_ERRORS)):
        return False
    if isinstance(error, OSError):  # includes ConnectionError and TimeoutError
        return True
    return type(error).__module__.split(".")[0] in _TRANSIENT_ERROR_MODULES


def retry_transient(task, task_run, state) -> bool:
    """`retry_condition_fn`: retry only when the failure is transient."""
    error = state.result(raise_on_failure=False)
    return isinstance(error, BaseException) and is_transient(error)


RETRY_OPTIONS = dict(
    retries=RETRIES,
    retry_delay_seconds=exponential_backoff(backoff_factor=RETRY_BACKOFF_S),
    retry_jitter_factor=0.5,
    retry_condition_fn=retry_transient,
)


class ProgressArtifact:
    """A pipeline progress listener that drives one UI progress bar from its ProgressEvents.

    Ingest reports every frame, so updates are sent when the stage changes, every `step`
    percent, or every `heartbeat_s` (SfM reports at least every 10 s), to spare the API."""

    def __init__(self, description: str, step: float = 5.0, heartbeat_s: float = 30.0) -> None:
        self.description = description
        self.step = step
        self.heartbeat_s = heartbeat_s
        self.artifact_id = None
        self.sent = (None, -step, 0.0)  # stage, percent, monotonic time

    def __call__(self, event: ProgressEvent) -> None:
        percent = 100.0 * event.fraction
        now = time.monotonic()
        last_stage, last_percent, last_time = self.sent
        if (
            event.stage is last_stage
            and percent - last_percent < self.step
            and percent < 100.0
            and now - last_time < self.heartbeat_s
        ):
            return
        self.sent = (event.stage, percent, now)
        text = f"{self.description}: {event.stage.value}"
        if event.total > 1:
            text += f" {event.done}/{event.total}"
        if self.artifact_id is None:
            self.artifact_id = create_progress_artifact(percent, description=text)
        else:
            update_progress_artifact(self.artifact_id, percent, description=text)


@task(name="ingest", task_run_name="ingest {source_uri}", cache_policy=NO_CACHE, **RETRY_OPTIONS)
def ingest(source_uri: str, store_uri: str, frames: FramesConfig) -> pipeline.IngestResult:
    """Frames into the store; a video already there (same content and frame settings) is reused."""
    return pipeline.ingest_video(source_uri, store_uri, frames, ProgressArtifact(f"frames of {source_uri}"))


@task(
    name="committed-labels",
    task_run_name="committed labels {ingest_result.video_id}",
    cache_policy=NO_CACHE,
    **RETRY_OPTIONS,
)
def committed_labels(
    store_uri: str, ingest_result: pipeline.IngestResult, config: LabelConfig
) -> pipeline.VideoSummary | None:
    """The store is the authority on finished videos: a committed version skips all its units."""
    return pipeline.existing_summary(store_uri, ingest_result, config)


# Tasks that run SfM. No result cache: the store decides what is done (a staged shard found and
# checked there), so a deleted, moved or second store can never be answered with another store's shard.
SFM_TASK_OPTIONS = dict(tags=[COLMAP_TAG], cache_policy=NO_CACHE, **RETRY_OPTIONS)


@task(name="label-unit", task_run_name="label {video_id} unit {unit.index}", **SFM_TASK_OPTIONS)
def label_unit(
    store_uri: str,
    video_id: str,
    unit: WorkUnit,
    num_frames: int,
    config: LabelConfig,
    reuse_staged: bool = True,
    units_at_once: int = 1,
) -> pipeline.UnitOutcome:
    """SfM, camera height, masks and QC for one unit; writes an uncommitted label shard."""
    progress = ProgressArtifact(f"{video_id} unit {unit.index}", step=1.0)
    outcome = pipeline.label_unit(
        store_uri, video_id, unit, num_frames, config, progress, reuse_staged, units_at_once
    )
    progress(ProgressEvent(Stage.DONE, 1, 1))
    how = "reused the staged shard of an earlier run" if outcome.reused else f"in {outcome.seconds:.0f} s"
    get_run_logger().info("%s unit %d: %s %s", video_id, unit.index, outcome.counts, how)
    return outcome


@task(
    name="map-units-again",
    task_run_name="map {ingest_result.video_id} units again with its camera",
    **SFM_TASK_OPTIONS,
)
def map_units_again(
    store_uri: str,
    ingest_result: pipeline.IngestResult,
    config: LabelConfig,
    outcomes: list[pipeline.UnitOutcome],
) -> list[pipeline.UnitOutcome]:
    """The units SfM left unregistered, mapped again with the camera of another unit of the video."""
    progress = ProgressArtifact(f"{ingest_result.video_id} units mapped again", step=1.0)
    outcomes = pipeline.map_again_with_video_camera(store_uri, ingest_result, config, outcomes, progress)
    progress(ProgressEvent(Stage.DONE, 1, 1))
    return outcomes


@task(
    name="commit-labels",
    task_run_name="commit {ingest_result.video_id}",
    cache_policy=NO_CACHE,
    **RETRY_OPTIONS,
)
def commit_labels(
    store_uri: str,
    ingest_result: pipeline.IngestResult,
    config: LabelConfig,
    outcomes: list[pipeline.UnitOutcome],
) -> pipeline.VideoSummary:
    """All unit shards of a video become one label version at once (readers never see half)."""
    return pipeline.commit_video_labels(store_uri, ingest_result, config, outcomes)
