"""Whole-store operations: `ghost store info|verify|gc` and the `ghost export` folder layout.

The layer above `Store`: everything here goes through the store's public readers.
"""

from __future__ import annotations

import csv
import io
import logging
import os
import posixpath
import time

from storage.errors import InputError
from storage.names import GC_GRACE_S, SHARD_NAME_RE, Layout, is_temp_name
from storage.schema import EXPORT_COLUMNS, HAS_MASK, OK, label_yield
from storage.shards import check_shard, image_suffix
from storage.store import Store

logger = logging.getLogger(__name__)

DATA_TREES = ("frames/", "labels/", "models/")


def _committed(store: Store) -> list[tuple[str, dict]]:
    """(manifest path, manifest) for every committed frames and labels manifest."""
    found = [(Layout.frames_manifest(video), store.frames_manifest(video)) for video in store.videos()]
    for version in store.label_versions(complete_only=False):
        for video in sorted(store.labelled_videos(version)):
            found.append((Layout.labels_manifest(video, version), store.labels_manifest(video, version)))
    return found


def _shards_of(manifest: dict) -> list[tuple[str, int, int | None]]:
    """(path, bytes, rows or None) of every file a manifest references."""
    shards = []
    for entry in manifest["shards"]:
        shards.append((entry["path"], entry["bytes"], entry["num_rows"]))
        if entry.get("models"):
            shards.append((entry["models"]["path"], entry["models"]["bytes"], None))
    return shards


def info(store: Store) -> dict:
    """Videos, frames, label versions (with status counts and yield), files and orphans."""
    files = store.backend.list_files()
    videos = store.videos()
    frames = sum(store.video_meta(video_id)["num_stored_frames"] for video_id in videos)
    versions = []
    for record in store.label_version_records():
        version = record["label_version"]
        labelled = sorted(store.labelled_videos(version))
        statuses: dict[str, int] = {}
        for status in store.labels(version)["status"].to_pylist():
            statuses[status] = statuses.get(status, 0) + 1
        total = sum(statuses.values())
        versions.append(
            {
                "version": version,
                "created_at": record["created_at"],
                "complete": bool(videos) and set(videos) <= set(labelled),
                "videos": len(labelled),
                "frames": total,
                "statuses": statuses,
                "yield": label_yield(statuses),
            }
        )
    referenced = {path for _, manifest in _committed(store) for path, _, _ in _shards_of(manifest)}
    orphans = [
        entry
        for entry in files
        if is_temp_name(entry.path) or (entry.path.startswith(DATA_TREES) and entry.path not in referenced)
    ]
    return {
        "uri": store.uri,
        "videos": len(videos),
        "frames": frames,
        "label_versions": versions,
        "latest_version": store.latest_version(),
        "files": len(files),
        "bytes": sum(entry.size for entry in files),
        "orphan_files": len(orphans),
        "orphan_bytes": sum(entry.size for entry in orphans),
    }


def verify(store: Store) -> list[str]:
    """Every manifest parses and every file it references is present, intact and readable."""
    problems = []
    try:
        committed = _committed(store)
    except InputError as error:
        return [str(error)]
    versions = set(store.label_versions(complete_only=False))
    label_root = Layout.LABEL_MANIFESTS + "/"
    for entry in store.backend.list_files(Layout.LABEL_MANIFESTS):
        version = entry.path[len(label_root) :].split("/", 1)[0]
        if version not in versions and not is_temp_name(entry.path):
            problems.append(f"labels manifest {entry.path} has no version record")
    for _rel, manifest in committed:
        for path, size, rows in _shards_of(manifest):
            problems += check_shard(store.backend, path, size, rows)
    for problem in problems:
        logger.warning("verify: %s", problem)
    return problems


def gc(store: Store, older_than_s: float = GC_GRACE_S) -> list[str]:
    """Remove temp files and unreferenced shards last modified more than `older_than_s` ago.

    Files are listed before manifests are read, so a shard committed meanwhile is kept; shards
    staged but not yet committed are protected by the age threshold.
    """
    files = store.backend.list_files()
    try:
        referenced = {path for _, manifest in _committed(store) for path, _, _ in _shards_of(manifest)}
    except InputError as error:
        raise InputError(
            f"gc refused, a manifest is unreadable ({error}); run `ghost store verify`"
        ) from None
    cutoff = time.time() - older_than_s
    removed = []
    for entry in files:
        orphan_shard = entry.path.startswith(DATA_TREES) and SHARD_NAME_RE.fullmatch(
            posixpath.basename(entry.path)
        )
        if not (is_temp_name(entry.path) or (orphan_shard and entry.path not in referenced)):
            continue
        if entry.mtime > cutoff:
            continue
        store.backend.remove(entry.path)
        removed.append(store.backend.uri_of(entry.path))
        logger.info("gc removed %s", entry.path)
    return removed


def export(
    store: Store,
    out_dir: str | os.PathLike,
    version: str | None = None,
    skip_damaged: bool = False,
    frames: bool = False,
) -> list[str]:
    """DIR/<video>/masks/<frame:06d>.png (status ok), DIR/<video>/frames.csv, DIR/<video>/models/<name>/*.

    `version` defaults to the latest complete one. With `frames`, also
    DIR/<video>/frames/<frame:06d>.jpg|.png (stored bytes) for each exported mask, so the folder
    is a truth set `ghost evaluate --truth --checkpoint` can run a model on. A mask in a damaged
    shard stops the export with the shard's name, or with `skip_damaged` is left out (logged,
    and listed in DIR/damaged.txt)."""
    out_dir = os.fspath(out_dir)
    version = store.resolve_version(version)
    rows_of: dict[str, list[dict]] = {}
    for row in store.labels(version).to_pylist():  # sorted by video and frame
        rows_of.setdefault(row["video_id"], []).append(row)
    damaged: list[str] = []
    written = []

    def write(path: str, data: bytes) -> None:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "wb") as handle:
            handle.write(data)
        written.append(path)

    for video_id, rows in rows_of.items():
        video_dir = os.path.join(out_dir, video_id)
        for row in rows:
            if row["status"] == OK and row[HAS_MASK]:
                try:
                    mask = store.read_mask(video_id, version, row["frame_index"])
                except InputError as error:
                    if not skip_damaged:
                        raise InputError(
                            f"video {video_id} frame {row['frame_index']}: {error} "
                            f"(run `ghost store verify`; --skip-damaged leaves it out)"
                        ) from None
                    logger.warning(
                        "export: skipping video %s frame %d: %s", video_id, row["frame_index"], error
                    )
                    damaged.append(f"{video_id} {row['frame_index']} {error}")
                    continue
                write(os.path.join(video_dir, "masks", f"{row['frame_index']:06d}.png"), mask)
                if frames:
                    image = store.read_frame(video_id, row["frame_index"])
                    name = f"{row['frame_index']:06d}{image_suffix(image) or '.png'}"
                    write(os.path.join(video_dir, "frames", name), image)
        text = io.StringIO()
        writer = csv.writer(text, lineterminator="\n")
        writer.writerow(EXPORT_COLUMNS)
        for row in rows:
            writer.writerow(["" if row[name] is None else row[name] for name in EXPORT_COLUMNS])
        write(os.path.join(video_dir, "frames.csv"), text.getvalue().encode())
        for model_name, files in sorted(store.models(video_id, version).items()):
            for filename, data in sorted(files.items()):
                write(os.path.join(video_dir, "models", model_name, filename), data)
    if damaged:
        write(os.path.join(out_dir, "damaged.txt"), ("\n".join(damaged) + "\n").encode())
    logger.info("exported %d files for label version %s to %s", len(written), version, out_dir)
    return written
