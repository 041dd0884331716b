"""Input videos on any fsspec URL: an inbox listing, a local path to read and a content digest.

Decoders (OpenCV, COLMAP) need local files, so remote sources are copied into a scratch
folder that disappears with the context; local paths are read in place.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import fsspec

from storage.errors import InputError

# Bytes per read while hashing: large enough to stream at disk speed.
HASH_BLOCK = 1 << 22


def is_local(uri: str) -> bool:
    protocol = fsspec.utils.get_protocol(str(uri))
    return protocol in ("file", "local")


def absolute_source_uri(uri: str) -> str:
    """The source as the store records it: a local path made absolute, a URI as given. A relabel
    (`relabel --all`) reads it back from another working directory: a worker's, or a cron job's."""
    from storage.names import resolve_store_uri  # the same rule as a store path's, less file://

    uri = str(uri)
    return resolve_store_uri(uri).removeprefix("file://") if is_local(uri) else uri


@contextmanager
def local_source(uri: str) -> Iterator[Path]:
    """A local path holding the source (file or folder) for the duration of the context."""
    uri = str(uri)
    if is_local(uri):
        path = Path(fsspec.utils.strip_protocol(uri) if uri.startswith("file://") else uri)
        if not path.exists():
            raise InputError(f"{uri}: no such file or folder")
        yield path
        return
    try:
        filesystem, remote_path = fsspec.core.url_to_fs(uri)
        if not filesystem.exists(remote_path):
            raise InputError(f"{uri}: no such file or folder")
        is_folder = filesystem.isdir(remote_path)
    except InputError:
        raise
    except Exception as error:  # fsspec backends raise their own types
        raise InputError(f"{uri}: cannot open ({error})") from None
    with tempfile.TemporaryDirectory(prefix="ghost-source-") as scratch:
        target = Path(scratch) / Path(remote_path.rstrip("/")).name
        filesystem.get(remote_path, str(target), recursive=is_folder)
        yield target


def _listed_uri(filesystem, path: str) -> str:
    """Local paths stay plain paths (readable in logs); remote ones keep their protocol."""
    if is_local(filesystem.unstrip_protocol(path)):
        return path
    return filesystem.unstrip_protocol(path)


def list_inbox(inbox: str) -> list[str]:
    """Each entry of a folder, or each match of a glob (`s3://bucket/inbox/*.mp4`), sorted.

    A folder of images is one video, so folders count as entries; hidden names do not."""
    filesystem, path = fsspec.core.url_to_fs(inbox)
    if any(magic in path for magic in "*?["):
        paths = filesystem.glob(path)
    elif filesystem.isdir(path):
        paths = filesystem.ls(path, detail=False)
    else:
        raise InputError(f"inbox {inbox}: not a folder and not a glob")
    names = [p for p in paths if not p.rstrip("/").rsplit("/", 1)[-1].startswith(".")]
    return sorted(_listed_uri(filesystem, p) for p in names)


def content_digest(path: Path) -> str:
    """SHA-256 of a file, or of a folder's sorted file names and bytes."""
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for file in files:
        if path.is_dir():
            digest.update(os.fsencode(file.relative_to(path)))
        with open(file, "rb") as handle:
            for block in iter(lambda: handle.read(HASH_BLOCK), b""):
                digest.update(block)
    return digest.hexdigest()
