"""The `dataset` flow: label a list of videos (or an inbox) into a store, one task per SfM work unit.

Per video: ingest -> (already labeled at this version? done) -> label-unit per unit,
fanned out with `.map` -> (units SfM left unregistered? map-units-again) -> commit. A video
that fails is recorded with its reason and the run goes on; `ghost flow dataset --inputs a.mp4
b.mp4 --store ./data/store`.
"""

from __future__ import annotations

from typing import Any

from prefect import flow, get_run_logger, unmapped
from prefect.futures import as_completed

from flows.inputs import list_sources
from flows.report import ALREADY_LABELED, FAILED, LABELED, VideoRun, publish_report, run_counts
from flows.runners import build_task_runner
from flows.settings import Execution, LabelSettings
from flows.tasks import commit_labels, committed_labels, ingest, label_unit, map_units_again
from ghost_tasks import pipeline
from ghost_tasks.errors import GhostError
from storage.names import resolve_store_uri


def settle(future) -> tuple[Any, str | None]:
    """(result, None) or (None, "InputError: bad.mp4: ..."): a failure is data, not a crash."""
    try:
        return future.result(), None
    except Exception as error:  # the task's own exception, re-raised by the future
        return None, f"{type(error).__name__}: {error}"


@flow(name="label-videos")
def label_videos(
    store: str, sources: list[str], labeling: LabelSettings, execution: Execution
) -> list[VideoRun]:
    """Runs on the chosen task runner; the caller publishes the artifacts."""
    logger = get_run_logger()
    config = labeling.model_copy(update={"threads": execution.colmap_threads(labeling)}).to_config()
    runs: dict[str, VideoRun] = {}

    def failed(source: str, reason: str) -> None:
        runs[source] = VideoRun(source, FAILED, reason=reason)
        logger.warning("%s failed: %s", source, reason)

    ingests = {ingest.submit(source, store, config.frames): source for source in sources}
    labeling_now = []  # (source, ingest result, unit futures)
    # A video's units are submitted as soon as its ingest is done, so the SfM of one
    # video overlaps the decoding of the next.
    for future in as_completed(list(ingests)):
        source = ingests[future]
        ingest_result, reason = settle(future)
        if reason:
            failed(source, reason)
            continue
        done = committed_labels(store, ingest_result, config)
        if done is not None:
            runs[source] = VideoRun(source, ALREADY_LABELED, summary=done)
            continue
        units = label_unit.map(
            unmapped(store),
            unmapped(ingest_result.video_id),
            list(ingest_result.units),
            unmapped(ingest_result.num_frames),
            unmapped(config),
            unmapped(execution.reuse_staged),
            unmapped(execution.units_per_machine),
        )
        labeling_now.append((source, ingest_result, units))
    commits = {}
    for source, ingest_result, units in labeling_now:
        settled = [settle(unit) for unit in units]
        reasons = [reason for _, reason in settled if reason]
        if reasons:
            failed(source, reasons[0])
            continue
        outcomes = [outcome for outcome, _ in settled]
        if pipeline.units_to_map_again(outcomes, config):
            outcomes, reason = settle(map_units_again.submit(store, ingest_result, config, outcomes))
            if reason:
                failed(source, reason)
                continue
        commits[commit_labels.submit(store, ingest_result, config, outcomes)] = source
    for future in as_completed(list(commits)):
        summary, reason = settle(future)
        if reason:
            failed(commits[future], reason)
        else:
            runs[commits[future]] = VideoRun(commits[future], LABELED, summary=summary)
    return [runs[source] for source in sources]


def label_and_report(store: str, sources: list[str], labeling: LabelSettings, execution: Execution) -> dict:
    """Label on the requested runner, publish the artifacts, return a JSON-able summary."""
    runs = label_videos.with_options(task_runner=build_task_runner(execution))(
        store, sources, labeling, execution
    )
    label_version = labeling.to_config().label_version
    publish_report(store, label_version, runs)
    counts = run_counts(runs)
    get_run_logger().info("store %s, version %s: %s", store, label_version, counts)
    return {
        "store": store,
        "label_version": label_version,
        "counts": counts,
        "videos": [run.as_dict() for run in runs],
    }


@flow(name="dataset")
def dataset(
    store: str,
    inputs: list[str] | None = None,
    inbox: str | None = None,
    labeling: LabelSettings = LabelSettings(),
    execution: Execution = Execution(),
) -> dict:
    """Label the given videos and/or every entry of an inbox (fsspec glob or folder) into `store`."""
    sources = list_sources(inputs or [], inbox)
    if not sources:
        raise GhostError("no inputs: give video URIs or an inbox that lists some")
    return label_and_report(resolve_store_uri(store), sources, labeling, execution)
