"""Which videos a run is about: explicit URIs plus an inbox (fsspec glob or folder).

Listing the inbox, and later reading and hashing the videos, is storage.sources' job.
"""

from __future__ import annotations

from prefect import task
from prefect.cache_policies import NO_CACHE

from flows.tasks import RETRY_OPTIONS
from storage.sources import list_inbox


@task(name="list-sources", cache_policy=NO_CACHE, **RETRY_OPTIONS)
def list_sources(inputs: list[str], inbox: str | None) -> list[str]:
    """Explicit inputs first, then the inbox, each source once."""
    listed = list(inputs) + (list_inbox(inbox) if inbox else [])
    return list(dict.fromkeys(listed))
