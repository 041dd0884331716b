"""The `relabel` flow (scheduled nightly): label what the store lacks at the current label version.

Default: the inbox's videos; those already labeled at this version cost a hash and a
manifest read, no SfM. `all=True` also takes every video the store holds (from the source
URI it recorded), for re-labeling everything under a new version. A label version is a
hash of the labeling settings and the package version, so a new version comes from a
changed `labeling` setting or a new ghost release; with neither, `all` has nothing to do.
"""

from __future__ import annotations

from prefect import flow, get_run_logger, task
from prefect.cache_policies import NO_CACHE

from flows.dataset import label_and_report
from flows.inputs import list_sources
from flows.report import FAILED, LABELED
from flows.settings import Execution, LabelSettings
from flows.tasks import RETRY_OPTIONS
from storage.names import resolve_store_uri


@task(name="stored-sources", cache_policy=NO_CACHE, **RETRY_OPTIONS)
def stored_sources(store: str) -> list[str]:
    """The source URI each video in the store was ingested from."""
    from storage import open_store

    opened = open_store(store)
    return [opened.video_meta(video_id)["source_uri"] for video_id in opened.videos()]


@flow(name="relabel")
def relabel(
    inbox: str,
    store: str,
    all: bool = False,
    labeling: LabelSettings = LabelSettings(),
    execution: Execution = Execution(),
) -> dict:
    """Label inbox videos not yet at the current label version (and with `all`, the whole store)."""
    store = resolve_store_uri(store)  # a UI or schedule parameter may be a relative path
    sources = list_sources(stored_sources(store) if all else [], inbox)
    result = label_and_report(store, sources, labeling, execution)
    if all and not result["counts"][LABELED] and not result["counts"][FAILED]:
        get_run_logger().warning(
            "all=True but every video is already at %s: change a labeling setting for a new version",
            result["label_version"],
        )
    return result
