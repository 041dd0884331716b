"""Byte-level access to a store root: the two commit primitives, listing, and counted reads.

Only two write operations exist, both atomic for readers:
- `put`: replace a file whole (local: temp + fsync + os.replace; object stores: one PUT);
- `put_once`: create a file only if absent (local: temp + fsync + os.link, which fails if the
  name exists; S3: PutObject with `If-None-Match: *`, answered 412 when the key exists).
Manifests are only ever written with `put_once`, which is what makes commits race-free.
"""

from __future__ import annotations

import errno
import io
import logging
import os
import posixpath
import secrets
import shutil
import threading
import time
from dataclasses import dataclass
from typing import BinaryIO

from storage.errors import StorageFull
from storage.names import TEMP_TAG

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FileEntry:
    path: str  # relative to the store root, "/" separated
    size: int
    mtime: float  # seconds since the epoch


class ReadStats:
    """Bytes and read calls served to readers; the benchmark's measure of read amplification."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.bytes_read = 0
        self.reads = 0

    def add(self, count: int) -> None:
        with self._lock:
            self.bytes_read += count
            self.reads += 1

    def reset(self) -> None:
        with self._lock:
            self.bytes_read = 0
            self.reads = 0


class CountingReader(io.RawIOBase):
    """A seekable reader that counts every byte handed out (pyarrow reads through it)."""

    def __init__(self, raw: BinaryIO, size: int, stats: ReadStats) -> None:
        self._raw = raw
        self._size = size
        self._stats = stats

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        return self._raw.seek(offset, whence)

    def tell(self) -> int:
        return self._raw.tell()

    def size(self) -> int:
        return self._size

    def read(self, size: int = -1) -> bytes:
        data = self._raw.read(size)
        self._stats.add(len(data))
        return data

    def readinto(self, buffer) -> int:
        data = self.read(len(buffer))
        buffer[: len(data)] = data
        return len(data)

    def close(self) -> None:
        self._raw.close()
        super().close()


def raise_if_full(error: OSError, path: str, needed: int) -> None:
    """A full disk becomes one clear StorageFull naming the path and the bytes it needed."""
    if error.errno not in (errno.ENOSPC, errno.EDQUOT):
        return
    directory = os.path.dirname(path) or "."
    while not os.path.isdir(directory) and os.path.dirname(directory) != directory:
        directory = os.path.dirname(directory)
    free = shutil.disk_usage(directory).free
    raise StorageFull(
        f"no space left on the disk of {directory}: writing {path} needs {needed:,} bytes, {free:,} free"
    ) from None


def _remove_quietly(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def _temp_name(path: str) -> str:
    return f"{path}{TEMP_TAG}{os.getpid()}-{secrets.token_hex(4)}"


class LocalBackend:
    """A directory on local disk; durability by fsync before the rename/link that publishes."""

    protocol = "file"

    def __init__(self, root: str) -> None:
        self.root = os.path.abspath(root)
        self.stats = ReadStats()

    @property
    def uri(self) -> str:
        return f"file://{self.root}"

    def full(self, rel: str) -> str:
        return os.path.join(self.root, *rel.split("/"))

    def uri_of(self, rel: str) -> str:
        return f"file://{self.full(rel)}"

    def rel_of(self, uri_or_path: str) -> str | None:
        path = uri_or_path[len("file://") :] if uri_or_path.startswith("file://") else uri_or_path
        if not os.path.isabs(path):
            return posixpath.normpath(path)
        path = os.path.normpath(path)
        if os.path.commonpath([path, self.root]) != self.root:
            return None
        return os.path.relpath(path, self.root).replace(os.sep, "/")

    def _write_temp(self, final: str, data: bytes) -> str:
        temp = _temp_name(final)
        try:
            os.makedirs(os.path.dirname(final), exist_ok=True)
            with open(temp, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
        except OSError as error:
            _remove_quietly(temp)  # never leave a half-written temp file behind
            raise_if_full(error, final, len(data))
            raise
        return temp

    def _sync_dir(self, directory: str) -> None:
        descriptor = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(descriptor)
        finally:
            os.close(descriptor)

    def put(self, rel: str, data: bytes) -> None:
        final = self.full(rel)
        temp = self._write_temp(final, data)
        os.replace(temp, final)
        self._sync_dir(os.path.dirname(final))

    def put_once(self, rel: str, data: bytes) -> bool:
        final = self.full(rel)
        temp = self._write_temp(final, data)
        try:
            os.link(temp, final)
        except FileExistsError:
            return False
        finally:
            os.unlink(temp)
        self._sync_dir(os.path.dirname(final))
        return True

    def get(self, rel: str) -> bytes:
        with open(self.full(rel), "rb") as handle:
            data = handle.read()
        self.stats.add(len(data))
        return data

    def open_read(self, rel: str) -> CountingReader:
        full = self.full(rel)
        return CountingReader(open(full, "rb"), os.path.getsize(full), self.stats)

    def exists(self, rel: str) -> bool:
        return os.path.isfile(self.full(rel))

    def size(self, rel: str) -> int:
        return os.path.getsize(self.full(rel))

    def list_files(self, prefix: str = "") -> list[FileEntry]:
        base = self.full(prefix) if prefix else self.root
        entries = []
        for directory, _, names in os.walk(base):
            for name in names:
                full = os.path.join(directory, name)
                try:
                    status = os.stat(full)
                except FileNotFoundError:  # removed while listing
                    continue
                rel = os.path.relpath(full, self.root).replace(os.sep, "/")
                entries.append(FileEntry(rel, status.st_size, status.st_mtime))
        return sorted(entries, key=lambda entry: entry.path)

    def list_dirs(self, prefix: str) -> list[str]:
        base = self.full(prefix)
        if not os.path.isdir(base):
            return []
        return sorted(name for name in os.listdir(base) if os.path.isdir(os.path.join(base, name)))

    def remove(self, rel: str) -> None:
        full = self.full(rel)
        try:
            os.unlink(full)
        except FileNotFoundError:
            return
        self._prune_empty_dirs(os.path.dirname(full))

    def _prune_empty_dirs(self, directory: str) -> None:
        while directory != self.root and directory.startswith(self.root):
            try:
                os.rmdir(directory)
            except OSError:
                return
            directory = os.path.dirname(directory)


class FsspecBackend:
    """Any fsspec filesystem (s3, gcs, memory); every write is a single whole-object PUT."""

    def __init__(self, fs, root: str) -> None:
        self.fs = fs
        self.root = root.rstrip("/")
        self.stats = ReadStats()
        protocol = fs.protocol
        self.protocol = protocol if isinstance(protocol, str) else protocol[0]

    @property
    def uri(self) -> str:
        return f"{self.protocol}://{self.root.lstrip('/')}"

    def full(self, rel: str) -> str:
        return f"{self.root}/{rel}" if rel else self.root

    def uri_of(self, rel: str) -> str:
        return f"{self.uri}/{rel}"

    def rel_of(self, uri_or_path: str) -> str | None:
        text = uri_or_path
        if "://" not in text:
            return posixpath.normpath(text)
        scheme, rest = text.split("://", 1)
        if scheme not in (self.fs.protocol if isinstance(self.fs.protocol, tuple) else (self.fs.protocol,)):
            return None
        rest = rest.lstrip("/")
        root = self.root.lstrip("/")
        if not rest.startswith(root + "/"):
            return None
        return posixpath.normpath(rest[len(root) + 1 :])

    def put(self, rel: str, data: bytes) -> None:
        self.fs.pipe_file(self.full(rel), data)

    def put_once(self, rel: str, data: bytes) -> bool:
        try:
            self.fs.pipe_file(self.full(rel), data, mode="create")
        except FileExistsError:
            return False
        return True

    def get(self, rel: str) -> bytes:
        data = self.fs.cat_file(self.full(rel))
        self.stats.add(len(data))
        return data

    def open_read(self, rel: str) -> CountingReader:
        full = self.full(rel)
        size = self.fs.size(full)
        # No read-ahead cache: pyarrow asks for exactly the ranges it needs.
        raw = self.fs.open(full, "rb", cache_type="none")
        return CountingReader(raw, size, self.stats)

    def exists(self, rel: str) -> bool:
        return self.fs.isfile(self.full(rel))

    def size(self, rel: str) -> int:
        return self.fs.size(self.full(rel))

    def list_files(self, prefix: str = "") -> list[FileEntry]:
        base = self.full(prefix) if prefix else self.root
        try:
            found = self.fs.find(base, detail=True)
        except FileNotFoundError:
            return []
        root = self.root.lstrip("/")
        entries = []
        for name, info in found.items():
            if info.get("type") == "directory":
                continue
            rel = name.lstrip("/")[len(root) + 1 :]
            entries.append(FileEntry(rel, int(info.get("size") or 0), _mtime(info)))
        return sorted(entries, key=lambda entry: entry.path)

    def list_dirs(self, prefix: str) -> list[str]:
        try:
            found = self.fs.ls(self.full(prefix), detail=True)
        except FileNotFoundError:
            return []
        return sorted(
            posixpath.basename(info["name"].rstrip("/")) for info in found if info.get("type") == "directory"
        )

    def remove(self, rel: str) -> None:
        try:
            self.fs.rm_file(self.full(rel))
        except FileNotFoundError:
            pass


def _mtime(info: dict) -> float:
    """fsspec reports modification times under different keys per filesystem."""
    for key in ("mtime", "LastModified", "created", "updated", "last_modified"):
        value = info.get(key)
        if value is None:
            continue
        if hasattr(value, "timestamp"):
            return float(value.timestamp())
        try:
            return float(value)
        except (TypeError, ValueError):
            continue
    return time.time()  # unknown age: treat as fresh, so gc's grace period protects it
