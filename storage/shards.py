"""Parquet shard formats: frames, labels and COLMAP model files (schema in docs/store.md).

Images and masks are PNG bytes in the Hugging Face `datasets` image struct `{bytes, path}`
and the `huggingface` schema metadata names them `Image` features, so `datasets`, DuckDB and
pyarrow read shards as they are. Each shard also carries its small columns as JSON in the
footer (`ghost.index`), so a commit learns a shard's rows from one footer read.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import posixpath
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from storage.errors import InputError
from storage.names import (
    IMAGE_FORMATS,
    SCHEMA_VERSION,
    SHARD_DIGEST_CHARS,
    SHARD_NAME_RE,
    check_model_file,
    check_model_name,
)
from storage.schema import (
    EXTRA_COLUMN,
    FRAME_SCHEMA,
    HAS_MASK,
    IMAGE_TYPE,
    INDEX_OF_KIND,
    LABEL_INDEX_COLUMNS,
    LABEL_SCHEMA,
    LABEL_STATISTICS_COLUMNS,
    MASK_COLUMN,
    MODEL_SCHEMA,
    SHARD_INDEX,
    UNIT_INDEX,
    LabelRow,
    upgrade_index,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_SIGNATURE = b"\xff\xd8\xff"
# Frames are stored as JPEG (default) or PNG bytes; the suffix names the format for readers.
FRAME_SUFFIXES = {PNG_SIGNATURE: ".png", JPEG_SIGNATURE: ".jpg"}
INDEX_KEY = b"ghost.index"
HEADER_KEY = b"ghost.header"
HASH_BLOCK = 1 << 22  # bytes read at a time when checking a shard's checksum


@dataclass(frozen=True)
class ShardConfig:
    # One row per row group: a random read then fetches one sample, not a row group of them
    # (benchmarks/store_read.py measures the read amplification; docs/store.md, "Random-access cost").
    row_group_rows: int = 1
    # PNG bytes do not compress further; uncompressed pages also keep the reads exact.
    compression: str = "none"
    # Frames per frame shard: bounds the writer's memory independently of the SfM work unit.
    frames_per_shard: int = 500


def _hf_features(schema: pa.Schema) -> bytes:
    """The `huggingface` metadata `datasets` reads to restore Image features from Parquet."""
    features: dict[str, Any] = {}
    for field in schema:
        if field.type == IMAGE_TYPE:
            features[field.name] = {"_type": "Image"}
        elif field.type == pa.binary():
            features[field.name] = {"dtype": "binary", "_type": "Value"}
        else:
            features[field.name] = {"dtype": str(field.type).replace("double", "float64"), "_type": "Value"}
    return json.dumps({"info": {"features": features}}).encode()


@dataclass(frozen=True)
class EncodedShard:
    data: bytes
    digest: str  # sha256 hex of data
    index: dict[str, list]  # the small columns, as stored in the footer


def _encode(
    table: pa.Table, header: dict, index: dict, stats_columns: list[str], config: ShardConfig
) -> EncodedShard:
    metadata = {
        b"huggingface": _hf_features(table.schema),
        HEADER_KEY: json.dumps({"schema_version": SCHEMA_VERSION, **header}).encode(),
        INDEX_KEY: json.dumps(index, allow_nan=False).encode(),
    }
    table = table.replace_schema_metadata(metadata)
    sink = io.BytesIO()
    pq.write_table(
        table,
        sink,
        row_group_size=config.row_group_rows,
        compression=config.compression,
        write_statistics=stats_columns,  # never statistics over image bytes (they embed min/max)
        # A CRC per page: a flipped byte inside an image fails its read, naming the shard,
        # instead of decoding as a silently wrong frame (uncompressed pages have no other
        # integrity check). Readers verify it (Store._parquet).
        write_page_checksum=True,
    )
    data = sink.getvalue()
    return EncodedShard(data, hashlib.sha256(data).hexdigest(), index)


def _finite(value: Any, what: str) -> float:
    number = float(value)
    if not math.isfinite(number):
        raise InputError(f"{what} must be finite, got {value!r}")
    return number


def image_suffix(data: bytes) -> str | None:
    """ ".png" or ".jpg" for encoded frame bytes, None for anything else."""
    return next(
        (
            suffix
            for signature, suffix in FRAME_SUFFIXES.items()
            if bytes(data[: len(signature)]) == signature
        ),
        None,
    )


def _frame_image(data: Any, what: str) -> tuple[bytes, str]:
    suffix = image_suffix(data) if isinstance(data, (bytes, bytearray, memoryview)) else None
    if suffix is None:
        raise InputError(f"{what} is not JPEG or PNG bytes")
    return bytes(data), suffix


def encode_image(image: Any, image_format: str, jpeg_quality: int, what: str) -> bytes:
    """A BGR frame as the store keeps it: JPEG at `jpeg_quality` or PNG (`IMAGE_FORMATS`)."""
    import cv2

    if image_format == "jpeg":
        ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    elif image_format == "png":
        ok, encoded = cv2.imencode(".png", image)
    else:
        raise InputError(f"frame format must be one of {', '.join(IMAGE_FORMATS)}, got {image_format!r}")
    if not ok:
        raise InputError(
            f"{what}: a {image.shape[1]}x{image.shape[0]} frame could not be encoded as {image_format}"
        )
    return encoded.tobytes()


def encode_mask(mask: Any, what: str) -> bytes:
    """PNG bytes of a HxW mask, uint8 0/255 or bool, as OpenCV writes it (the stored format)."""
    import cv2
    import numpy as np

    array = np.asarray(mask)
    if array.dtype == np.bool_:
        array = array.astype(np.uint8) * 255
    if array.ndim != 2 or array.dtype != np.uint8 or np.any((array != 0) & (array != 255)):
        raise InputError(f"{what} must be a HxW uint8 0/255 or bool array, got {array.dtype} {array.shape}")
    ok, encoded = cv2.imencode(".png", array)
    if not ok:
        raise InputError(f"{what}: PNG encoding failed")
    return encoded.tobytes()


def _sorted_unique(rows: list[dict], what: str) -> list[dict]:
    rows = sorted(rows, key=lambda row: row["frame_index"])
    for previous, current in zip(rows, rows[1:]):
        if previous["frame_index"] == current["frame_index"]:
            raise InputError(f"{what}: frame {current['frame_index']} given twice")
    if not rows:
        raise InputError(f"{what}: no rows")
    return rows


def _frame_index(row: Mapping, what: str) -> int:
    try:
        value = row["frame_index"]
    except (KeyError, TypeError):
        raise InputError(f"{what}: row without frame_index") from None
    return _check_frame_index(value, what)


def _check_frame_index(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(f"{what}: frame_index must be an int >= 0, got {value!r}")
    return value


def encode_frames(
    video_id: str, shard_index: int, rows: Iterable[Mapping], config: ShardConfig
) -> EncodedShard:
    """Rows hold `image`: the frame encoded as JPEG or PNG (the ingest's FramesConfig decides)."""
    what = f"frames of {video_id} shard {shard_index}"
    clean = []
    for row in rows:
        index = _frame_index(row, what)
        image, suffix = _frame_image(row.get("image"), f"{what}: frame {index}")
        clean.append(
            {
                "frame_index": index,
                "timestamp_s": _finite(row.get("timestamp_s"), f"{what}: timestamp_s"),
                "image": {"bytes": image, "path": f"{video_id}/{index:06d}{suffix}"},
            }
        )
    clean = _sorted_unique(clean, what)
    count = len(clean)
    table = pa.Table.from_pydict(
        {
            "video_id": [video_id] * count,
            SHARD_INDEX: [shard_index] * count,
            "frame_index": [row["frame_index"] for row in clean],
            "timestamp_s": [row["timestamp_s"] for row in clean],
            "image": [row["image"] for row in clean],
        },
        schema=FRAME_SCHEMA,
    )
    index = {"frame_index": table["frame_index"].to_pylist(), "timestamp_s": table["timestamp_s"].to_pylist()}
    header = {"kind": "frames", "video_id": video_id, SHARD_INDEX: shard_index}
    return _encode(table, header, index, ["video_id", SHARD_INDEX, "frame_index", "timestamp_s"], config)


def _optional(value: Any, cast, what: str):
    if value is None:
        return None
    try:
        result = cast(value)
    except (TypeError, ValueError):
        raise InputError(f"{what}: cannot read {value!r}") from None
    if isinstance(result, float) and not math.isfinite(result):
        return None
    return result


def encode_labels(
    video_id: str,
    version: str,
    unit_index: int,
    rows: Iterable[LabelRow],
    models: dict | None,
    config: ShardConfig,
    unit: Mapping | None = None,
) -> EncodedShard:
    """`models` is {"path": models shard name, "names": [...]} or None; recorded in the header.

    `unit` (JSON) describes the work unit that wrote the shard (its bounds and outcome), so a
    re-run can find and reuse a staged shard from the store alone."""
    what = f"labels {version} of {video_id} unit {unit_index}"
    clean = []
    for row in rows:
        if not isinstance(row, LabelRow):
            raise InputError(f"{what}: rows must be storage.schema.LabelRow, got {type(row).__name__}")
        index = _check_frame_index(row.frame_index, what)
        try:
            extra = json.dumps(row.extra_json(), sort_keys=True, allow_nan=False)
        except (TypeError, ValueError) as error:
            raise InputError(f"{what}: frame {index} extra is not JSON: {error}") from None
        mask = None
        if row.mask is not None:
            mask = {
                "bytes": encode_mask(row.mask, f"{what}: mask {index}"),
                "path": f"{video_id}/{index:06d}.png",
            }
        clean.append(
            {
                "frame_index": index,
                "timestamp_s": _finite(row.timestamp_s, f"{what}: timestamp_s"),
                "status": str(row.status or ""),
                "reason": str(row.reason or ""),
                "camera_height": _optional(row.camera_height, float, f"{what}: camera_height"),
                "model_id": _optional(row.model_id, int, f"{what}: model_id"),
                MASK_COLUMN: mask,
                EXTRA_COLUMN: extra,
            }
        )
    clean = _sorted_unique(clean, what)
    if any(not row["status"] for row in clean):
        raise InputError(f"{what}: every row needs a status")
    columns = {name: [row[name] for row in clean] for name in LABEL_SCHEMA.names if name in clean[0]}
    columns["video_id"] = [video_id] * len(clean)
    columns[UNIT_INDEX] = [unit_index] * len(clean)
    table = pa.Table.from_pydict({name: columns[name] for name in LABEL_SCHEMA.names}, schema=LABEL_SCHEMA)
    index: dict[str, list] = {name: columns[name] for name in LABEL_INDEX_COLUMNS}
    index[HAS_MASK] = [row[MASK_COLUMN] is not None for row in clean]
    header = {
        "kind": "labels",
        "video_id": video_id,
        "label_version": version,
        UNIT_INDEX: unit_index,
        "models": models,
        "unit": dict(unit) if unit else None,
    }
    return _encode(table, header, index, list(LABEL_STATISTICS_COLUMNS), config)


def encode_models(
    video_id: str, unit_index: int, model_files: Mapping[str, Mapping[str, bytes]]
) -> EncodedShard:
    rows = []
    for model_name, files in sorted(model_files.items()):
        check_model_name(str(model_name))
        for filename, data in sorted(files.items()):
            if not isinstance(data, (bytes, bytearray, memoryview)):
                raise InputError(f"model {model_name} file {filename}: expected bytes")
            rows.append((str(model_name), check_model_file(filename), bytes(data)))
    table = pa.Table.from_pydict(
        {
            "video_id": [video_id] * len(rows),
            UNIT_INDEX: [unit_index] * len(rows),
            "model_name": [row[0] for row in rows],
            "filename": [row[1] for row in rows],
            "data": [row[2] for row in rows],
        },
        schema=MODEL_SCHEMA,
    )
    index = {"model_name": sorted({row[0] for row in rows})}
    header = {"kind": "models", "video_id": video_id, UNIT_INDEX: unit_index}
    # Models are read whole, so default row groups; no statistics over the binary column.
    return _encode(
        table,
        header,
        index,
        ["video_id", UNIT_INDEX, "model_name", "filename"],
        ShardConfig(row_group_rows=1 << 16),
    )


def check_shard(backend, rel: str, expected_bytes: int | None, expected_rows: int | None) -> list[str]:
    """Problems of one shard in `backend`: missing, size, checksum (from its name), rows, decoding.

    Streams the file (shards of long work units can be gigabytes): one pass to hash, then one row
    group at a time to decode.
    """
    uri = backend.uri_of(rel)
    try:
        reader = backend.open_read(rel)
    except FileNotFoundError:
        return [f"missing shard {uri}"]
    problems = []
    with reader:
        digest, size = hashlib.sha256(), 0
        for block in iter(lambda: reader.read(HASH_BLOCK), b""):
            digest.update(block)
            size += len(block)
        if expected_bytes is not None and size != expected_bytes:
            problems.append(f"{uri}: {size} bytes, manifest says {expected_bytes}")
        match = SHARD_NAME_RE.fullmatch(posixpath.basename(rel))
        hexdigest = digest.hexdigest()[:SHARD_DIGEST_CHARS]
        if match is None or match["digest"] != hexdigest:
            problems.append(f"{uri}: checksum mismatch (content sha256 {hexdigest}...)")
        reader.seek(0)
        try:
            parquet_file = pq.ParquetFile(pa.PythonFile(reader, mode="r"), page_checksum_verification=True)
            rows = sum(
                parquet_file.read_row_group(group).num_rows for group in range(parquet_file.num_row_groups)
            )
        except (pa.ArrowInvalid, OSError) as error:
            return problems + [f"{uri}: unreadable parquet: {error}"]
    if expected_rows is not None and rows != expected_rows:
        problems.append(f"{uri}: {rows} rows, manifest says {expected_rows}")
    return problems


@dataclass(frozen=True)
class ShardFooter:
    header: dict
    index: dict[str, list]
    num_rows: int
    row_group_rows: int


def read_footer(parquet_file: pq.ParquetFile, what: str) -> ShardFooter:
    metadata = parquet_file.metadata
    kv = metadata.metadata or {}
    try:
        header = json.loads(kv[HEADER_KEY])
        index = json.loads(kv[INDEX_KEY])
    except (KeyError, ValueError):
        raise InputError(f"{what}: not a ghost shard (footer without ghost metadata)") from None
    if int(header.get("schema_version", 0)) > SCHEMA_VERSION:
        raise InputError(
            f"{what}: schema version {header['schema_version']} is newer than this ghost ({SCHEMA_VERSION})"
        )
    if header.get("kind") in INDEX_OF_KIND:
        header = upgrade_index(header, header["kind"])
    first_group = metadata.row_group(0).num_rows if metadata.num_row_groups else 1
    return ShardFooter(header, index, metadata.num_rows, max(1, first_group))
