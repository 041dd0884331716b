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
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from storage.errors import InputError
from storage.names import SCHEMA_VERSION, check_model_file, check_model_name

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_SIGNATURE = b"\xff\xd8\xff"
# Frames are stored as JPEG (default) or PNG bytes; the suffix names the format for readers.
FRAME_SUFFIXES = {PNG_SIGNATURE: ".png", JPEG_SIGNATURE: ".jpg"}
INDEX_KEY = b"ghost.index"
HEADER_KEY = b"ghost.header"


@dataclass(frozen=True)
class ShardConfig:
    # One row per row group: a random read then fetches one sample, not 32 (issue 3 caps
    # row groups at 32 rows; benchmarks/store_read.py measures the read amplification).
    row_group_rows: int = 1
    # PNG bytes do not compress further; uncompressed pages also keep the reads exact.
    compression: str = "none"


IMAGE_TYPE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])

FRAME_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),
        ("chunk_index", pa.int32()),
        ("frame_index", pa.int64()),
        ("timestamp_s", pa.float64()),
        ("image", IMAGE_TYPE),
    ]
)

LABEL_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),
        ("chunk_index", pa.int32()),
        ("frame_index", pa.int64()),
        ("timestamp_s", pa.float64()),
        ("status", pa.string()),
        ("reason", pa.string()),
        ("camera_height", pa.float64()),
        ("model_id", pa.int64()),
        ("mask", IMAGE_TYPE),
        ("extra", pa.string()),  # JSON object
    ]
)

MODEL_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),
        ("chunk_index", pa.int32()),
        ("model_name", pa.string()),
        ("filename", pa.string()),
        ("data", pa.binary()),
    ]
)

LABEL_INDEX_COLUMNS = ("frame_index", "timestamp_s", "status", "reason", "camera_height", "model_id")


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


def _encode(table: pa.Table, header: dict, index: dict, stats_columns: list[str], config: ShardConfig) -> EncodedShard:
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
        # instead of decoding as a silently wrong frame (issue 11; uncompressed pages have
        # no other integrity check). Readers verify it (Store._parquet).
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
    """".png" or ".jpg" for encoded frame bytes, None for anything else."""
    return next((suffix for signature, suffix in FRAME_SUFFIXES.items() if bytes(data[: len(signature)]) == signature), None)


def _frame_image(data: Any, what: str) -> tuple[bytes, str]:
    suffix = image_suffix(data) if isinstance(data, (bytes, bytearray, memoryview)) else None
    if suffix is None:
        raise InputError(f"{what} is not JPEG or PNG bytes")
    return bytes(data), suffix


def _png(data: Any, what: str) -> bytes:
    if not isinstance(data, (bytes, bytearray, memoryview)) or not bytes(data[:8]) == PNG_SIGNATURE:
        raise InputError(f"{what} is not PNG bytes")
    return bytes(data)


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
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(f"{what}: frame_index must be an int >= 0, got {value!r}")
    return value


def encode_frames(video_id: str, chunk_index: int, rows: Iterable[Mapping], config: ShardConfig) -> EncodedShard:
    """Rows hold `image`: the frame encoded as JPEG or PNG (the ingest's FramesConfig decides)."""
    what = f"frames of {video_id} chunk {chunk_index}"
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
            "chunk_index": [chunk_index] * count,
            "frame_index": [row["frame_index"] for row in clean],
            "timestamp_s": [row["timestamp_s"] for row in clean],
            "image": [row["image"] for row in clean],
        },
        schema=FRAME_SCHEMA,
    )
    index = {"frame_index": table["frame_index"].to_pylist(), "timestamp_s": table["timestamp_s"].to_pylist()}
    header = {"kind": "frames", "video_id": video_id, "chunk_index": chunk_index}
    return _encode(table, header, index, ["video_id", "chunk_index", "frame_index", "timestamp_s"], config)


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
    video_id: str, version: str, chunk_index: int, rows: Iterable[Mapping], models: dict | None, config: ShardConfig,
    chunk: Mapping | None = None,
) -> EncodedShard:
    """`models` is {"path": models shard name, "names": [...]} or None; recorded in the header.

    `chunk` (JSON) describes the work unit that wrote the shard (its bounds and outcome), so a
    re-run can find and reuse a staged shard from the store alone."""
    what = f"labels {version} of {video_id} chunk {chunk_index}"
    clean = []
    for row in rows:
        index = _frame_index(row, what)
        mask = row.get("mask_png")
        try:
            extra = json.dumps(row.get("extra") or {}, sort_keys=True, allow_nan=False)
        except (TypeError, ValueError) as error:
            raise InputError(f"{what}: frame {index} extra is not JSON: {error}") from None
        clean.append(
            {
                "frame_index": index,
                "timestamp_s": _finite(row.get("timestamp_s"), f"{what}: timestamp_s"),
                "status": str(row.get("status") or ""),
                "reason": str(row.get("reason") or ""),
                "camera_height": _optional(row.get("camera_height"), float, f"{what}: camera_height"),
                "model_id": _optional(row.get("model_id"), int, f"{what}: model_id"),
                "mask": None
                if mask is None
                else {"bytes": _png(mask, f"{what}: mask {index}"), "path": f"{video_id}/{index:06d}.png"},
                "extra": extra,
            }
        )
    clean = _sorted_unique(clean, what)
    if any(not row["status"] for row in clean):
        raise InputError(f"{what}: every row needs a status")
    columns = {name: [row[name] for row in clean] for name in LABEL_SCHEMA.names if name in clean[0]}
    columns["video_id"] = [video_id] * len(clean)
    columns["chunk_index"] = [chunk_index] * len(clean)
    table = pa.Table.from_pydict({name: columns[name] for name in LABEL_SCHEMA.names}, schema=LABEL_SCHEMA)
    index: dict[str, list] = {name: columns[name] for name in LABEL_INDEX_COLUMNS}
    index["has_mask"] = [row["mask"] is not None for row in clean]
    header = {"kind": "labels", "video_id": video_id, "label_version": version, "chunk_index": chunk_index, "models": models,
              "chunk": dict(chunk) if chunk else None}
    stats = ["video_id", "chunk_index", "frame_index", "timestamp_s", "status", "camera_height", "model_id"]
    return _encode(table, header, index, stats, config)


def encode_models(video_id: str, chunk_index: int, model_files: Mapping[str, Mapping[str, bytes]]) -> EncodedShard:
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
            "chunk_index": [chunk_index] * len(rows),
            "model_name": [row[0] for row in rows],
            "filename": [row[1] for row in rows],
            "data": [row[2] for row in rows],
        },
        schema=MODEL_SCHEMA,
    )
    index = {"model_name": sorted({row[0] for row in rows})}
    header = {"kind": "models", "video_id": video_id, "chunk_index": chunk_index}
    # Models are read whole, so default row groups; no statistics over the binary column.
    return _encode(table, header, index, ["video_id", "chunk_index", "model_name", "filename"], ShardConfig(row_group_rows=1 << 16))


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
        raise InputError(f"{what}: schema version {header['schema_version']} is newer than this ghost ({SCHEMA_VERSION})")
    first_group = metadata.row_group(0).num_rows if metadata.num_row_groups else 1
    return ShardFooter(header, index, metadata.num_rows, max(1, first_group))
