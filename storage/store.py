"""The shard store: frames and versioned labels as Parquet shards, committed by manifests.

Writes happen in two steps. `write_frame_shard` / `write_unit_labels` put a content-addressed
shard that nothing references yet (invisible to readers); `commit_*` reads the shards' footers and creates the
video's manifest once (`Backend.put_once`). Readers only follow manifests, so they see a
video whole or not at all; a crash leaves unreferenced shards and temp files for `gc`.
"""

from __future__ import annotations

import datetime
import json
import logging
import os
import posixpath
import threading
import time
from collections import OrderedDict
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from storage.backend import FsspecBackend, LocalBackend, raise_if_full
from storage.errors import InputError
from storage.names import (
    GC_GRACE_S,
    SCHEMA_VERSION,
    SHARD_NAME_RE,
    STORE_MARKER,
    Layout,
    check_index,
    check_label_version,
    check_video_id,
    is_temp_name,
    model_name,
    resolve_store_uri,
    shard_name,
)
from storage.schema import (
    HAS_MASK,
    INDEX_OF_KIND,
    LABEL_INDEX_COLUMNS,
    LABEL_ROW_COLUMNS,
    LABELS_TABLE_SCHEMA,
    MASK_COLUMN,
    SHARD_INDEX,
    UNIT_INDEX,
    LabelRow,
    upgrade_index,
)
from storage.shards import (
    ShardConfig,
    ShardFooter,
    check_shard,
    encode_frames,
    encode_image,
    encode_labels,
    encode_models,
    image_suffix,
    read_footer,
)

logger = logging.getLogger(__name__)

OPEN_READERS = 64
# A shard is encoded in memory before it is stored; past this size, callers should write smaller shards.
LARGE_SHARD_BYTES = 1 << 31  # parquet footers kept per process; a footer is ~1 KB per row


def open_store(
    uri: str | os.PathLike | None = None,
    storage_options: Mapping[str, Any] | None = None,
    config: ShardConfig = ShardConfig(),
) -> Store:
    """Open (lazily create) the store at a local path, file://, s3://, gs:// or memory:// URI.

    `storage_options` go to fsspec (e.g. `{"client_kwargs": {"endpoint_url": ...}}`); S3 also
    honours the usual AWS_* environment variables, including AWS_ENDPOINT_URL.
    """
    text = resolve_store_uri(uri)
    if text.startswith("file://"):
        path = text[len("file://") :]
        if os.path.exists(path) and not os.path.isdir(path):
            raise InputError(f"store path is not a directory: {path}")
        return Store(LocalBackend(path), config)
    import fsspec

    try:
        fs, root = fsspec.core.url_to_fs(text, **dict(storage_options or {}))
    except ImportError as error:
        raise InputError(
            f"store {text}: missing filesystem package ({error}); e.g. pip install 'ghost[s3]'"
        ) from None
    except (ValueError, TypeError) as error:
        raise InputError(f"bad store uri {text!r}: {error}") from None
    if not root.strip("/"):
        raise InputError(f"store uri {text!r} names no bucket or folder")
    return Store(FsspecBackend(fs, root), config, storage_options)


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="microseconds")


def _json_bytes(value: Any, what: str) -> bytes:
    try:
        return json.dumps(value, indent=1, sort_keys=True, allow_nan=False).encode()
    except (TypeError, ValueError) as error:
        raise InputError(f"{what} is not JSON-serialisable: {error}") from None


@dataclass(frozen=True)
class FrameLocation:
    shard: str  # path relative to the store root
    row_group: int
    row: int  # within the row group


class Store:
    """One store root. Safe to share between threads; reopened per process by the dataset."""

    def __init__(
        self,
        backend: LocalBackend | FsspecBackend,
        config: ShardConfig = ShardConfig(),
        storage_options: Mapping[str, Any] | None = None,
    ) -> None:
        self.backend = backend
        self.config = config
        self.storage_options = dict(storage_options or {})  # to reopen the store in worker processes
        self._manifests: dict[str, dict] = {}  # immutable once created: safe to cache
        self._locations: dict[str, dict[int, FrameLocation]] = {}
        self._readers: OrderedDict[str, pq.ParquetFile] = OrderedDict()
        self._lock = threading.RLock()
        self._marker_checked = False
        self._check_marker()

    def __repr__(self) -> str:
        return f"Store({self.uri!r})"

    @property
    def uri(self) -> str:
        return self.backend.uri

    @property
    def stats(self):
        """Bytes and reads served by this store object (see benchmarks/store_read.py)."""
        return self.backend.stats

    # ---------------------------------------------------------------- internals

    def _check_marker(self) -> None:
        try:
            marker = json.loads(self.backend.get(STORE_MARKER))
        except FileNotFoundError:
            return
        except (OSError, ValueError) as error:
            raise InputError(f"store {self.uri}: unreadable {STORE_MARKER}: {error}") from None
        if int(marker.get("schema_version", 0)) > SCHEMA_VERSION:
            raise InputError(
                f"store {self.uri} has schema {marker['schema_version']}; this ghost reads <= "
                f"{SCHEMA_VERSION}"
            )
        self._marker_checked = True

    def _ensure_marker(self) -> None:
        if not self._marker_checked:
            self.backend.put_once(
                STORE_MARKER,
                _json_bytes({"format": "ghost-store", "schema_version": SCHEMA_VERSION}, "marker"),
            )
            self._marker_checked = True

    def _manifest(self, rel: str) -> dict | None:
        cached = self._manifests.get(rel)
        if cached is not None:
            return cached
        try:
            manifest = json.loads(self.backend.get(rel))
        except FileNotFoundError:
            return None
        except ValueError as error:
            raise InputError(f"corrupt manifest {self.backend.uri_of(rel)}: {error}") from None
        if int(manifest.get("schema_version", 0)) > SCHEMA_VERSION:
            raise InputError(
                f"manifest {rel} has schema {manifest['schema_version']}; this ghost reads <= "
                f"{SCHEMA_VERSION}"
            )
        if manifest.get("kind") in INDEX_OF_KIND and "shards" in manifest:
            manifest["shards"] = [upgrade_index(entry, manifest["kind"]) for entry in manifest["shards"]]
        self._manifests[rel] = manifest
        return manifest

    def frames_manifest(self, video_id: str) -> dict:
        """The committed frames manifest of a video (docs/store.md); cached, do not modify."""
        manifest = self._manifest(Layout.frames_manifest(video_id))
        if manifest is None:
            raise InputError(f"no frames for video {video_id} in store {self.uri}")
        return manifest

    def labels_manifest(self, video_id: str, version: str) -> dict:
        """The committed labels manifest of a video at `version`; cached, do not modify."""
        manifest = self._manifest(Layout.labels_manifest(video_id, version))
        if manifest is None:
            raise InputError(f"no labels version {version} for video {video_id} in store {self.uri}")
        return manifest

    def _parquet(self, rel: str) -> pq.ParquetFile:
        """An open shard (footer parsed once per process), most recently used kept."""
        with self._lock:
            parquet_file = self._readers.get(rel)
            if parquet_file is not None:
                self._readers.move_to_end(rel)
                return parquet_file
            try:
                reader = self.backend.open_read(rel)
                # On object stores, coalesce a row group's column chunks into one ranged GET.
                remote = not isinstance(self.backend, LocalBackend)
                parquet_file = pq.ParquetFile(
                    pa.PythonFile(reader, mode="r"), pre_buffer=remote, page_checksum_verification=True
                )
            except FileNotFoundError:
                raise InputError(f"missing shard {self.backend.uri_of(rel)}") from None
            except (pa.ArrowInvalid, OSError) as error:
                raise InputError(f"corrupt shard {self.backend.uri_of(rel)}: {error}") from None
            self._readers[rel] = parquet_file
            while len(self._readers) > OPEN_READERS:
                _, old = self._readers.popitem(last=False)
                old.close()
            return parquet_file

    def _read_cell(self, rel: str, row_group: int, row: int, column: str) -> Any:
        with self._lock:
            try:
                table = self._parquet(rel).read_row_group(row_group, columns=[column])
            except (pa.ArrowInvalid, OSError) as error:
                raise InputError(f"corrupt shard {self.backend.uri_of(rel)}: {error}") from None
        return table.column(0)[row].as_py()

    def _staged_shard(self, uri: str, expected_dir: str) -> str:
        rel = self.backend.rel_of(str(uri))
        if (
            rel is None
            or posixpath.dirname(rel) != expected_dir
            or not SHARD_NAME_RE.fullmatch(posixpath.basename(rel))
        ):
            raise InputError(f"{uri} is not a staged shard of {expected_dir} in store {self.uri}")
        return rel

    def _footer(self, rel: str) -> ShardFooter:
        with self._lock:
            return read_footer(self._parquet(rel), self.backend.uri_of(rel))

    def _put_shard(self, directory: str, index: int, encoded) -> str:
        rel = f"{directory}/{shard_name(index, encoded.digest)}"
        self._ensure_marker()
        if len(encoded.data) > LARGE_SHARD_BYTES:
            logger.warning(
                "shard %s is %.1f GiB: write fewer frames per shard to bound writer memory",
                rel,
                len(encoded.data) / 2**30,
            )
        self.backend.put(rel, encoded.data)
        logger.debug(
            "staged %s (%d rows, %d bytes)", rel, len(encoded.index.get("frame_index", [])), len(encoded.data)
        )
        return rel

    def _shard_entry(self, rel: str, footer: ShardFooter) -> dict:
        index_name = INDEX_OF_KIND[footer.header["kind"]]
        return {
            "path": rel,
            index_name: int(footer.header[index_name]),
            "bytes": self.backend.size(rel),
            "num_rows": footer.num_rows,
            "row_group_rows": footer.row_group_rows,
            **footer.index,
        }

    def _commit(self, manifest_rel: str, manifest: dict) -> str:
        """Create the manifest once; a lost race keeps the winner's (its shards are complete too)."""
        data = _json_bytes(manifest, f"manifest {manifest_rel}")
        if self.backend.put_once(manifest_rel, data):
            logger.info("committed %s", self.backend.uri_of(manifest_rel))
        else:
            logger.info("%s was already committed; keeping it (staged shards left for gc)", manifest_rel)
        return self.backend.uri_of(manifest_rel)

    @staticmethod
    def _check_unique_frames(entries: list[dict], index_name: str, what: str) -> int:
        seen: dict[int, int] = {}
        for entry in entries:
            for frame_index in entry["frame_index"]:
                if frame_index in seen:
                    raise InputError(
                        f"{what}: frame {frame_index} in {index_name.removesuffix('_index')}s "
                        f"{seen[frame_index]} and {entry[index_name]}"
                    )
                seen[frame_index] = entry[index_name]
        return len(seen)

    def _read_footers(self, rels: list[str]) -> list[ShardFooter]:
        if isinstance(self.backend, LocalBackend) or len(rels) < 4:
            return [self._footer(rel) for rel in rels]
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(8) as pool:  # one round trip per footer on object stores
            return list(pool.map(self._footer, rels))

    # ---------------------------------------------------------------- frames

    def has_frames(self, video_id: str) -> bool:
        rel = Layout.frames_manifest(video_id)
        return rel in self._manifests or self.backend.exists(rel)

    def write_frame_shard(self, video_id: str, shard_index: int, rows: Iterable[Mapping]) -> str:
        """Stage one shard of frames (invisible until `commit_frames`); returns the shard's uri.

        A row's `image` holds JPEG or PNG bytes; `frame_writer` encodes arrays into them."""
        check_video_id(video_id)
        check_index(shard_index)
        encoded = encode_frames(video_id, shard_index, rows, self.config)
        return self.backend.uri_of(self._put_shard(Layout.frames_dir(video_id), shard_index, encoded))

    def frame_writer(self, video_id: str, image_format: str = "jpeg", jpeg_quality: int = 95) -> FrameWriter:
        """Stages a video's frames as they come: encoded one by one, a shard every
        `ShardConfig.frames_per_shard` frames, so a writer holds one shard's bytes at most."""
        return FrameWriter(self, check_video_id(video_id), image_format, jpeg_quality)

    def commit_frames(self, video_id: str, meta: Mapping[str, Any], shard_uris: list[str]) -> str:
        """Publish the video's frames atomically; a no-op when they are already committed."""
        manifest_rel = Layout.frames_manifest(video_id)
        if not shard_uris:
            raise InputError(f"commit of frames for {video_id}: no shards")
        rels = sorted({self._staged_shard(uri, Layout.frames_dir(video_id)) for uri in shard_uris})
        entries = []
        for rel, footer in zip(rels, self._read_footers(rels)):
            if footer.header.get("kind") != "frames" or footer.header.get("video_id") != video_id:
                raise InputError(f"shard {rel} does not hold frames of {video_id}")
            entries.append(self._shard_entry(rel, footer))
        entries.sort(key=lambda entry: (entry[SHARD_INDEX], entry["frame_index"][0]))
        manifest = {
            "schema_version": SCHEMA_VERSION,
            "kind": "frames",
            "video_id": video_id,
            "created_at": _now(),
            "meta": dict(meta),
            "num_frames": self._check_unique_frames(entries, SHARD_INDEX, f"frames of {video_id}"),
            "shards": entries,
        }
        return self._commit(manifest_rel, manifest)

    def video_meta(self, video_id: str) -> dict:
        manifest = self.frames_manifest(video_id)
        return {
            **manifest["meta"],
            "video_id": video_id,
            "committed_at": manifest["created_at"],
            "num_stored_frames": manifest["num_frames"],
        }

    def frames(self, video_id: str) -> pa.Table:
        """frame_index, timestamp_s, shard_index of a video's committed frames (no bytes read)."""
        manifest = self.frames_manifest(video_id)
        columns: dict[str, list] = {"frame_index": [], "timestamp_s": [], SHARD_INDEX: []}
        for entry in manifest["shards"]:
            columns["frame_index"] += entry["frame_index"]
            columns["timestamp_s"] += entry["timestamp_s"]
            columns[SHARD_INDEX] += [entry[SHARD_INDEX]] * len(entry["frame_index"])
        table = pa.table(
            {
                "frame_index": pa.array(columns["frame_index"], pa.int64()),
                "timestamp_s": pa.array(columns["timestamp_s"], pa.float64()),
                SHARD_INDEX: pa.array(columns[SHARD_INDEX], pa.int32()),
            }
        )
        return table.sort_by("frame_index")

    def _locate(self, manifest_rel: str, manifest: dict) -> dict[int, FrameLocation]:
        locations = self._locations.get(manifest_rel)
        if locations is None:
            locations = {}
            for entry in manifest["shards"]:
                group_rows = entry["row_group_rows"]
                for position, frame_index in enumerate(entry["frame_index"]):
                    locations[frame_index] = FrameLocation(
                        entry["path"], position // group_rows, position % group_rows
                    )
            self._locations[manifest_rel] = locations
        return locations

    def _frame_location(self, video_id: str, frame_index: int) -> FrameLocation:
        rel = Layout.frames_manifest(video_id)
        location = self._locate(rel, self.frames_manifest(video_id)).get(int(frame_index))
        if location is None:
            raise InputError(f"video {video_id} has no frame {frame_index}")
        return location

    def read_frame(self, video_id: str, frame_index: int) -> bytes:
        """Encoded bytes (JPEG or PNG) of one frame: one row group read (after the shard footer, cached)."""
        location = self._frame_location(video_id, frame_index)
        cell = self._read_cell(location.shard, location.row_group, location.row, "image")
        return cell["bytes"]

    def iter_frames(
        self, video_id: str, start: int = 0, stop: int | None = None
    ) -> Iterator[tuple[int, bytes]]:
        """(frame_index, encoded bytes) for committed frames with start <= frame_index < stop, in order."""
        indices = self.frames(video_id)["frame_index"].to_pylist()
        for frame_index in indices:
            if frame_index >= start and (stop is None or frame_index < stop):
                yield frame_index, self.read_frame(video_id, frame_index)

    def frame_bytes(self, video_id: str, start: int, stop: int | None) -> int:
        """Stored bytes of frames [start, stop), estimated from shard sizes (no data read)."""
        total = 0.0
        for entry in self.frames_manifest(video_id)["shards"]:
            inside = sum(
                1 for index in entry["frame_index"] if index >= start and (stop is None or index < stop)
            )
            total += entry["bytes"] * inside / max(entry["num_rows"], 1)
        return int(total)

    def materialize_frames(
        self, video_id: str, start: int, stop: int | None, local_dir: str | os.PathLike
    ) -> list[str]:
        """Write frames as `{frame_index:06d}.jpg|.png` (their stored bytes) into a local scratch
        folder: COLMAP reads files. Only [start, stop) is written, so scratch is one work unit's."""
        os.makedirs(local_dir, exist_ok=True)
        paths = []
        for frame_index, data in self.iter_frames(video_id, start, stop):
            path = os.path.join(os.fspath(local_dir), f"{frame_index:06d}{image_suffix(data) or '.png'}")
            try:
                with open(path, "wb") as handle:
                    handle.write(data)
            except OSError as error:
                raise_if_full(error, path, len(data))
                raise
            paths.append(path)
        return paths

    def videos(self) -> list[str]:
        """Videos with committed frames, sorted."""
        names = [posixpath.basename(entry.path) for entry in self.backend.list_files(Layout.FRAMES_MANIFESTS)]
        return sorted(
            name[: -len(".json")] for name in names if name.endswith(".json") and not is_temp_name(name)
        )

    # ---------------------------------------------------------------- labels

    def has_labels(self, video_id: str, label_version: str) -> bool:
        rel = Layout.labels_manifest(video_id, label_version)
        return rel in self._manifests or self.backend.exists(rel)

    def write_unit_labels(
        self,
        video_id: str,
        label_version: str,
        unit_index: int,
        rows: Iterable[LabelRow],
        model_files: Mapping[int, Mapping[str, bytes]] | None = None,
        unit_meta: Mapping[str, Any] | None = None,
    ) -> str:
        """Stage one work unit's labels and its COLMAP model files; returns the label shard's uri.

        `model_files` maps the unit's SfM model ids to their files; the store names the
        models (`names.model_name`). `unit_meta` (JSON, with the unit's "bounds") is kept in
        the shard's footer so that `staged_unit_labels` can hand it back to a re-run."""
        check_video_id(video_id)
        check_label_version(label_version)
        check_index(unit_index, "unit index")
        models = None
        if model_files:
            named = {model_name(unit_index, model_id): files for model_id, files in model_files.items()}
            encoded_models = encode_models(video_id, unit_index, named)
            models_rel = self._put_shard(
                Layout.models_dir(video_id, label_version), unit_index, encoded_models
            )
            models = {"path": models_rel, "names": encoded_models.index["model_name"]}
        encoded = encode_labels(video_id, label_version, unit_index, rows, models, self.config, unit_meta)
        return self.backend.uri_of(
            self._put_shard(Layout.labels_dir(video_id, label_version), unit_index, encoded)
        )

    def staged_unit_labels(
        self, video_id: str, label_version: str, unit_index: int, bounds: list[int]
    ) -> tuple[str, dict] | None:
        """(uri, unit_meta) of an intact staged shard of this work unit, or None: label it again.

        The store, not a result cache, decides what is done: a shard counts only when it
        is in this store, under this video and label version, was written for these unit
        bounds, is young enough that `gc` will not remove it before the commit, and its bytes
        and its models shard pass the checksum in their names. Damaged or foreign shards are
        skipped (left for `gc`), never an error.
        """
        directory = Layout.labels_dir(video_id, label_version)
        youngest_allowed = time.time() - GC_GRACE_S / 2
        candidates = []
        for entry in self.backend.list_files(directory):
            match = SHARD_NAME_RE.fullmatch(posixpath.basename(entry.path))
            if match and int(match["index"]) == unit_index and entry.mtime > youngest_allowed:
                candidates.append(entry)
        for entry in sorted(candidates, key=lambda item: -item.mtime):
            problems = check_shard(self.backend, entry.path, None, None)
            try:
                header = self._footer(entry.path).header if not problems else {}
            except InputError as error:
                problems.append(str(error))
                header = {}
            unit = header.get("unit") or {}
            if not problems and (header.get("kind"), header.get("video_id"), header.get("label_version")) != (
                "labels",
                video_id,
                label_version,
            ):
                problems.append("written for another video or version")
            if not problems and list(unit.get("bounds") or ()) != list(bounds):
                problems.append(f"unit bounds {unit.get('bounds')} != {list(bounds)}")
            models = header.get("models")
            if not problems and models:
                problems += check_shard(self.backend, models["path"], None, None)
            if problems:
                logger.warning(
                    "staged shard %s not reused: %s", self.backend.uri_of(entry.path), "; ".join(problems)
                )
                with self._lock:
                    self._readers.pop(entry.path, None)
                continue
            return self.backend.uri_of(entry.path), dict(unit)
        return None

    def commit_labels(
        self,
        video_id: str,
        label_version: str,
        config: Mapping[str, Any],
        summary: Mapping[str, Any],
        shard_uris: list[str],
    ) -> str:
        """Publish a video's labels of one version atomically; a no-op when already committed."""
        check_video_id(video_id)
        check_label_version(label_version)
        if not shard_uris:
            raise InputError(f"commit of labels {label_version} for {video_id}: no shards")
        self._record_version(label_version, config)
        directory = Layout.labels_dir(video_id, label_version)
        rels = sorted({self._staged_shard(uri, directory) for uri in shard_uris})
        entries, model_owner = [], {}
        for rel, footer in zip(rels, self._read_footers(rels)):
            header = footer.header
            if (
                header.get("kind") != "labels"
                or header.get("video_id") != video_id
                or header.get("label_version") != label_version
            ):
                raise InputError(f"shard {rel} does not hold labels {label_version} of {video_id}")
            entry = self._shard_entry(rel, footer)
            models = header.get("models")
            if models:
                if not self.backend.exists(models["path"]):
                    raise InputError(f"label shard {rel} refers to missing models shard {models['path']}")
                for name in models["names"]:
                    if name in model_owner:
                        raise InputError(
                            f"labels of {video_id}: model {name} in units {model_owner[name]} and "
                            f"{entry[UNIT_INDEX]}"
                        )
                    model_owner[name] = entry[UNIT_INDEX]
                entry["models"] = {**models, "bytes": self.backend.size(models["path"])}
            entries.append(entry)
        entries.sort(key=lambda entry: (entry[UNIT_INDEX], entry["frame_index"][0]))
        manifest = {
            "schema_version": SCHEMA_VERSION,
            "kind": "labels",
            "video_id": video_id,
            "label_version": label_version,
            "created_at": _now(),
            "summary": dict(summary),
            "num_frames": self._check_unique_frames(
                entries, UNIT_INDEX, f"labels {label_version} of {video_id}"
            ),
            "shards": entries,
        }
        return self._commit(Layout.labels_manifest(video_id, label_version), manifest)

    def _record_version(self, version: str, config: Mapping[str, Any]) -> None:
        """The version's config, created once; a different config under the same hash is refused."""
        rel = Layout.version_record(version)
        record = {
            "schema_version": SCHEMA_VERSION,
            "label_version": version,
            "created_at": _now(),
            "config": dict(config),
        }
        self._ensure_marker()
        data = _json_bytes(record, f"config of label version {version}")
        if not self.backend.put_once(rel, data):
            existing = self._manifest(rel)
            if _json_bytes(existing["config"], "config") != _json_bytes(record["config"], "config"):
                raise InputError(f"label version {version} already exists with a different config")

    def label_version_records(self) -> list[dict]:
        """Every label version's record (version, created_at, config), oldest first."""
        records = []
        for entry in self.backend.list_files(Layout.VERSION_RECORDS):
            name = posixpath.basename(entry.path)
            if name.endswith(".json") and not is_temp_name(name):
                record = self._manifest(entry.path)
                if record is not None:
                    records.append(record)
        return sorted(records, key=lambda record: (record["created_at"], record["label_version"]))

    def labelled_videos(self, version: str) -> set[str]:
        """Videos with labels committed at `version`."""
        prefix = f"{Layout.LABEL_MANIFESTS}/{check_label_version(version)}"
        names = [posixpath.basename(entry.path) for entry in self.backend.list_files(prefix)]
        return {name[: -len(".json")] for name in names if name.endswith(".json") and not is_temp_name(name)}

    def label_versions(self, complete_only: bool = True) -> list[str]:
        """Versions oldest first; complete = labels committed for every video with frames."""
        videos = set(self.videos())
        versions = [record["label_version"] for record in self.label_version_records()]
        if not complete_only:
            return versions
        return [version for version in versions if videos and videos <= self.labelled_videos(version)]

    def latest_version(self) -> str | None:
        versions = self.label_versions()
        return versions[-1] if versions else None

    def resolve_version(self, version: str | None) -> str:
        """`version` checked to exist, or the latest complete one when None."""
        if version is not None:
            check_label_version(version)
            if self._manifest(Layout.version_record(version)) is None:
                raise InputError(f"no label version {version} in store {self.uri}")
            return version
        latest = self.latest_version()
        if latest is None:
            partial = self.label_versions(complete_only=False)
            hint = f" (partial: {', '.join(partial)}; pass a version)" if partial else ""
            raise InputError(f"no complete label version in store {self.uri}{hint}")
        return latest

    def labels(self, version: str | None = None) -> pa.Table:
        """One row per labelled frame of every video at `version` (default: latest complete)."""
        version = self.resolve_version(version)
        columns: dict[str, list] = {name: [] for name in LABELS_TABLE_SCHEMA.names}
        for video_id in sorted(self.labelled_videos(version)):
            for entry in self.labels_manifest(video_id, version)["shards"]:
                columns["video_id"] += [video_id] * entry["num_rows"]
                for name in (*LABEL_INDEX_COLUMNS, HAS_MASK):
                    columns[name] += entry[name]
        table = pa.Table.from_pydict(columns, schema=LABELS_TABLE_SCHEMA)
        return table.sort_by([("video_id", "ascending"), ("frame_index", "ascending")])

    def read_mask(self, video_id: str, version: str, frame_index: int) -> bytes | None:
        """PNG bytes of a frame's mask, None when the frame has a label but no mask."""
        manifest_rel = Layout.labels_manifest(video_id, version)
        location = self._locate(manifest_rel, self.labels_manifest(video_id, version)).get(int(frame_index))
        if location is None:
            raise InputError(f"labels {version} of {video_id} have no frame {frame_index}")
        cell = self._read_cell(location.shard, location.row_group, location.row, MASK_COLUMN)
        return None if cell is None else cell["bytes"]

    def label_rows(self, video_id: str, version: str) -> pa.Table:
        """Every label column but the mask bytes, for one video (reads the shards' small columns)."""
        manifest = self.labels_manifest(video_id, version)
        columns = list(LABEL_ROW_COLUMNS)
        tables = []
        for entry in manifest["shards"]:
            with self._lock:
                tables.append(self._parquet(entry["path"]).read(columns=columns))
        return pa.concat_tables(tables).sort_by("frame_index")

    def label_summary(self, video_id: str, version: str) -> dict:
        return dict(self.labels_manifest(video_id, version)["summary"])

    def label_config(self, version: str) -> dict:
        check_label_version(version)
        record = self._manifest(Layout.version_record(version))
        if record is None:
            raise InputError(f"no label version {version} in store {self.uri}")
        return dict(record["config"])

    def models(self, video_id: str, version: str) -> dict[str, dict[str, bytes]]:
        """COLMAP model files per model name, e.g. {"0": {"cameras.bin": ..., ...}}."""
        result: dict[str, dict[str, bytes]] = {}
        for entry in self.labels_manifest(video_id, version)["shards"]:
            if not entry.get("models"):
                continue
            with self._lock:
                table = self._parquet(entry["models"]["path"]).read(
                    columns=["model_name", "filename", "data"]
                )
            for name, filename, data in zip(*(table.column(i).to_pylist() for i in range(3))):
                result.setdefault(name, {})[filename] = data
        return result


class FrameWriter:
    """`Store.frame_writer`: `add` each frame (BGR array), then `close` for the staged shard uris."""

    def __init__(self, store: Store, video_id: str, image_format: str, jpeg_quality: int) -> None:
        self.store, self.video_id = store, video_id
        self.image_format, self.jpeg_quality = image_format, jpeg_quality
        self.shard_uris: list[str] = []
        self._rows: list[dict] = []

    def add(self, frame_index: int, timestamp_s: float, image) -> None:
        what = f"frames of {self.video_id}: frame {frame_index}"
        data = encode_image(image, self.image_format, self.jpeg_quality, what)
        self._rows.append({"frame_index": frame_index, "timestamp_s": timestamp_s, "image": data})
        if len(self._rows) == self.store.config.frames_per_shard:
            self._flush()

    def _flush(self) -> None:
        if self._rows:
            self.shard_uris.append(
                self.store.write_frame_shard(self.video_id, len(self.shard_uris), self._rows)
            )
            self._rows = []

    def close(self) -> list[str]:
        self._flush()
        return list(self.shard_uris)
