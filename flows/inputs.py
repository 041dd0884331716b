"""Which videos a run is about: explicit URIs plus an inbox (fsspec glob or folder).

Pure listing; reading and hashing the videos is storage.sources' job, inside ingest.
"""

from __future__ import annotations

import fsspec
from fsspec.core import url_to_fs
from prefect import task
from prefect.cache_policies import NO_CACHE

from flows.tasks import RETRY_OPTIONS
from ghost_tasks.errors import InputError


def _uri(filesystem, path: str) -> str:
    """Local paths stay plain paths (readable in logs); remote ones keep their protocol."""
    if fsspec.utils.get_protocol(filesystem.unstrip_protocol(path)) in ("file", "local"):
        return path
    return filesystem.unstrip_protocol(path)


def inbox_sources(inbox: str) -> list[str]:
    """Each entry of a folder, or each match of a glob (`s3://bucket/inbox/*.mp4`), sorted.

    A folder of images is one video, so folders count as entries; hidden names do not."""
    filesystem, path = url_to_fs(inbox)
    if any(magic in path for magic in "*?["):
        paths = filesystem.glob(path)
    elif filesystem.isdir(path):
        paths = filesystem.ls(path, detail=False)
    else:
        raise InputError(f"inbox {inbox}: not a folder and not a glob")
    names = [p for p in paths if not p.rstrip("/").rsplit("/", 1)[-1].startswith(".")]
    return sorted(_uri(filesystem, p) for p in names)


@task(name="list-sources", cache_policy=NO_CACHE, **RETRY_OPTIONS)
def list_sources(inputs: list[str], inbox: str | None) -> list[str]:
    """Explicit inputs first, then the inbox, each source once."""
    listed = list(inputs) + (inbox_sources(inbox) if inbox else [])
    return list(dict.fromkeys(listed))
