"""ghost's shard store: the only package that knows paths, formats, manifests and fsspec.

    store = storage.open_store("s3://bucket/ghost")   # or a local path, file://, gs://, memory://
    store.labels()                                    # latest complete label version, as a table

Layout, schema and the commit protocol are in docs/store.md. Attributes load lazily so that
`ghost --help` does not import pyarrow.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "open_store": "storage.store",
    "Store": "storage.store",
    "DEFAULT_STORE": "storage.names",
    "default_store_uri": "storage.names",
    "GC_GRACE_S": "storage.names",
    "SCHEMA_VERSION": "storage.names",
    "check_label_version": "storage.names",
    "check_video_id": "storage.names",
    "video_id_from_digest": "storage.names",
    "ShardConfig": "storage.shards",
    "torch_dataset": "storage.dataset",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'storage' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
