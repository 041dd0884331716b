"""Untrusted names (scraped video titles, label versions) and the store's path layout.

Every path the store touches is built here from validated parts, so a name can never escape
the store prefix: ids are restricted to `[a-z0-9_-]`, which has no separator and no dot.
"""

from __future__ import annotations

import posixpath
import re
import unicodedata
from collections.abc import Mapping
from typing import Any

from storage.errors import InputError

DEFAULT_STORE = "./data/store"


def default_store_uri() -> str:
    """The store every command uses unless told otherwise: $GHOST_STORE, else ./data/store."""
    import os

    return os.environ.get("GHOST_STORE", DEFAULT_STORE)


def resolve_store_uri(uri: str | None = None) -> str:
    """The store's identity: a local path (relative, `~`, or `file://`) becomes an absolute
    `file://` URI, other URIs stay as given.

    Resolved once at the edge (CLI flags, flow parameters), so every task, worker and log line
    names the same store whatever its working directory (`./data/store` in two clones must
    not be one cache key for two stores).
    """
    import os

    text = default_store_uri() if uri is None else os.fspath(uri)
    if not isinstance(text, str) or not text.strip():
        raise InputError("empty store uri")
    text = text.strip()
    if "://" in text and not text.startswith("file://"):
        return text
    path = text[len("file://") :] if text.startswith("file://") else text
    return "file://" + os.path.abspath(os.path.expanduser(path))


# A writer stages shards for as long as labelling a video takes (hours for long videos);
# gc leaves younger unreferenced shards alone so it never deletes a live writer's work.
GC_GRACE_S = 86400.0
SCHEMA_VERSION = 2  # bump when a shard or manifest field changes meaning (docs/store.md, "Schema")
STORE_MARKER = "ghost-store.json"
TEMP_TAG = ".tmp-"  # temp files are "<final name>.tmp-<pid>-<random>", removed by gc

VIDEO_ID_RE = re.compile(r"[a-z0-9][a-z0-9_-]{0,63}")
LABEL_VERSION_RE = re.compile(r"[0-9a-z-]{1,64}")
MODEL_NAME_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
MODEL_FILE_RE = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}")
SHA256_RE = re.compile(r"[0-9a-f]{64}")
SHARD_NAME_RE = re.compile(r"(?P<index>[0-9]{6})-(?P<digest>[0-9a-f]{32})\.parquet")

SLUG_MAX = 40
DIGEST_CHARS_IN_ID = 16  # 64 bits: collisions need ~4e9 videos
SHARD_DIGEST_CHARS = 32  # truncated sha256 in shard names: the shard's checksum
MAX_INDEX = 999_999


IMAGE_FORMATS = ("jpeg", "png")  # how the store keeps frames (`Store.write_frame_shard`)


def video_id_of(content_sha256: str, sampling: Mapping[str, Any], name_hint: str) -> str:
    """A video's id: its content and the settings it was sampled with (other fps or size is
    another video), so the same file ingested the same way is found again."""
    import hashlib
    import json

    settings = json.dumps(dict(sampling), sort_keys=True)
    return video_id_from_digest(
        hashlib.sha256(f"{content_sha256}:{settings}".encode()).hexdigest(), name_hint
    )


def video_id_from_digest(sha256_hex: str, name_hint: str) -> str:
    """A path-safe id, stable for the same content: "<slug of name>-<first 16 hex of sha256>".

    The hash makes the id depend on content only (renaming a file keeps it); the slug is for
    people reading listings and cannot carry separators, dots or non-ASCII characters.
    """
    digest = str(sha256_hex).strip().lower()
    if not SHA256_RE.fullmatch(digest):
        raise InputError(f"not a sha256 hex digest: {sha256_hex!r}")
    return f"{slugify(name_hint)}-{digest[:DIGEST_CHARS_IN_ID]}"


def slugify(name: str) -> str:
    """Lower-case ASCII `[a-z0-9_-]`, at most 40 chars; "video" when nothing usable is left."""
    stem = posixpath.basename(str(name).replace("\\", "/"))
    stem = stem.rsplit(".", 1)[0] if "." in stem[1:] else stem
    ascii_name = unicodedata.normalize("NFKD", stem).encode("ascii", "ignore").decode("ascii")
    slug = re.sub(r"[^a-z0-9_]+", "-", ascii_name.lower())
    slug = re.sub(r"-{2,}", "-", slug).strip("-_")[:SLUG_MAX].strip("-_")
    return slug or "video"


def _matching(value: str, pattern: re.Pattern, what: str, expected: str = "") -> str:
    """`value` if it is a string that fully matches `pattern`, else a one-line InputError."""
    if not isinstance(value, str) or not pattern.fullmatch(value):
        raise InputError(f"invalid {what} {value!r}" + (f": expected {expected}" if expected else ""))
    return value


def check_video_id(video_id: str) -> str:
    return _matching(video_id, VIDEO_ID_RE, "video id", "[a-z0-9][a-z0-9_-]{0,63}")


def check_label_version(version: str) -> str:
    return _matching(version, LABEL_VERSION_RE, "label version", "[0-9a-z-]{1,64}")


def check_index(index: int, what: str = "shard index") -> int:
    """A frame shard's or work unit's number within its video (storage.schema)."""
    if isinstance(index, bool) or not isinstance(index, int):
        raise InputError(f"{what} must be an int, got {index!r}")
    if not 0 <= index <= MAX_INDEX:
        raise InputError(f"{what} {index} out of range [0, {MAX_INDEX}]")
    return index


def check_model_name(name: str) -> str:
    return _matching(name, MODEL_NAME_RE, "model name", "[A-Za-z0-9_-]{1,64}")


def model_name(unit_index: int, model_id: int) -> str:
    """A stored SfM model's name: unique per video, since each work unit numbers its models from 0."""
    if isinstance(model_id, bool) or not isinstance(model_id, int) or model_id < 0:
        raise InputError(f"invalid model id {model_id!r}: expected an int >= 0")
    return check_model_name(f"{check_index(unit_index, 'unit index')}-{model_id}")


def check_model_file(name: str) -> str:
    return _matching(name, MODEL_FILE_RE, "model file name")


def shard_name(index: int, digest: str) -> str:
    """Content-addressed: the name carries the shard's checksum, so a rewrite is idempotent."""
    return f"{index:06d}-{digest[:SHARD_DIGEST_CHARS]}.parquet"


def is_temp_name(path: str) -> bool:
    return TEMP_TAG in posixpath.basename(path)


class Layout:
    """Relative paths under the store root ("/" separated); see docs/store.md for the tree.

    Manifests live apart from data so listing videos or versions lists only small files.
    """

    @staticmethod
    def frames_manifest(video_id: str) -> str:
        return f"manifests/frames/{check_video_id(video_id)}.json"

    @staticmethod
    def labels_manifest(video_id: str, version: str) -> str:
        return f"manifests/labels/{check_label_version(version)}/{check_video_id(video_id)}.json"

    @staticmethod
    def version_record(version: str) -> str:
        return f"manifests/versions/{check_label_version(version)}.json"

    @staticmethod
    def frames_dir(video_id: str) -> str:
        return f"frames/{check_video_id(video_id)}"

    @staticmethod
    def labels_dir(video_id: str, version: str) -> str:
        return f"labels/{check_label_version(version)}/{check_video_id(video_id)}"

    @staticmethod
    def models_dir(video_id: str, version: str) -> str:
        return f"models/{check_label_version(version)}/{check_video_id(video_id)}"

    FRAMES_MANIFESTS = "manifests/frames"
    LABEL_MANIFESTS = "manifests/labels"
    VERSION_RECORDS = "manifests/versions"
