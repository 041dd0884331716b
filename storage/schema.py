"""The shard schemas, defined once: columns, types, and the role each label column plays.

Every other column list follows from here: what a label shard's footer and the manifests
index, what `Store.labels` and `Store.label_rows` return, what `ghost export` writes to
frames.csv, and the yield that the labeling QC and `ghost store info` report.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import pyarrow as pa

if TYPE_CHECKING:
    import numpy as np

# The Hugging Face `datasets` Image struct: PNG/JPEG bytes and a relative file name.
IMAGE_TYPE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])

# A video is stored in two kinds of numbered shards; each number has its own name:
#   shard_index  a frame shard's place in its video (ShardConfig.frames_per_shard frames each)
#   unit_index   an SfM work unit's place in its video (FramesConfig.unit_frames owned frames);
#                each unit writes one label shard and one model shard
SHARD_INDEX = "shard_index"
UNIT_INDEX = "unit_index"
INDEX_OF_KIND = {"frames": SHARD_INDEX, "labels": UNIT_INDEX, "models": UNIT_INDEX}
# Schema 1 called both numbers `chunk_index` and a unit's description `chunk`; readers rename them.
LEGACY_INDEX = "chunk_index"
LEGACY_UNIT = "chunk"

FRAME_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),
        (SHARD_INDEX, pa.int32()),
        ("frame_index", pa.int64()),
        ("timestamp_s", pa.float64()),
        ("image", IMAGE_TYPE),
    ]
)

MODEL_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),
        (UNIT_INDEX, pa.int32()),
        ("model_name", pa.string()),
        ("filename", pa.string()),
        ("data", pa.binary()),
    ]
)

# Roles of the label columns:
#   shard  the same for every row of a shard (the shard's own identity)
#   index  small per-frame values, also kept in the shard footer and the manifest, so the
#          store lists labels without reading shards; what readers and exports show
#   mask   the ribbon mask as PNG bytes in IMAGE_TYPE (None when the frame has no mask)
#   extra  a JSON object of per-frame details (e.g. KEYFRAME)
LABEL_COLUMNS: tuple[tuple[str, pa.DataType, str], ...] = (
    ("video_id", pa.string(), "shard"),
    (UNIT_INDEX, pa.int32(), "shard"),
    ("frame_index", pa.int64(), "index"),
    ("timestamp_s", pa.float64(), "index"),
    ("status", pa.string(), "index"),
    ("reason", pa.string(), "index"),
    ("camera_height", pa.float64(), "index"),
    ("model_id", pa.int64(), "index"),
    ("mask", IMAGE_TYPE, "mask"),
    ("extra", pa.string(), "extra"),
)
LABEL_SCHEMA = pa.schema([(name, data_type) for name, data_type, _ in LABEL_COLUMNS])


def _with_role(*roles: str) -> tuple[str, ...]:
    return tuple(name for name, _, role in LABEL_COLUMNS if role in roles)


LABEL_INDEX_COLUMNS = _with_role("index")
MASK_COLUMN = _with_role("mask")[0]
EXTRA_COLUMN = _with_role("extra")[0]
HAS_MASK = "has_mask"  # indexed beside LABEL_INDEX_COLUMNS: whether the row's mask is set
# Parquet min/max statistics: never over image bytes (they would embed them) nor free text.
LABEL_STATISTICS_COLUMNS = tuple(name for name in _with_role("shard", "index") if name != "reason")
# `Store.label_rows`: every per-frame column but the mask bytes.
LABEL_ROW_COLUMNS = _with_role("index", "extra")
# `ghost export` frames.csv columns.
EXPORT_COLUMNS = LABEL_INDEX_COLUMNS
# `Store.labels`: one row per labelled frame of every video, from the manifests alone.
LABELS_TABLE_SCHEMA = pa.schema(
    [
        LABEL_SCHEMA.field("video_id"),
        *(LABEL_SCHEMA.field(name) for name in LABEL_INDEX_COLUMNS),
        pa.field(HAS_MASK, pa.bool_()),
    ]
)


def upgrade_index(record: dict, kind: str) -> dict:
    """A schema-1 footer header or manifest entry under this schema's names (`LEGACY_*`)."""
    upgraded = dict(record)
    for old, new in ((LEGACY_INDEX, INDEX_OF_KIND[kind]), (LEGACY_UNIT, "unit")):
        if old in upgraded and new not in upgraded:
            upgraded[new] = upgraded.pop(old)
    return upgraded


KEYFRAME = "keyframe"  # `extra` key: the frame whose SfM pose this frame shares

# The status column's values: what the labeling QC says of a frame (meanings in ghost_tasks/qc.py).
STATUSES = ("ok", "stationary", "null", "unregistered", "no_future")
OK, NO_FUTURE = STATUSES[0], STATUSES[-1]


def frames_with_future(counts: Mapping[str, int]) -> int:
    return sum(counts.values()) - counts.get(NO_FUTURE, 0)


def label_yield(counts: Mapping[str, int]) -> float:
    """Ok frames over the frames that have a future (a video's last frames cannot; 0 if none)."""
    with_future = frames_with_future(counts)
    return counts.get(OK, 0) / with_future if with_future else 0.0


@dataclass(frozen=True)
class LabelRow:
    """One frame's label as `Store.write_unit_labels` takes it; storage encodes the mask."""

    frame_index: int
    timestamp_s: float
    status: str
    reason: str = ""
    camera_height: float | None = None  # model units; None when unknown
    model_id: int | None = None  # the SfM model that registered the frame
    mask: np.ndarray | None = None  # HxW uint8 0/255 (or bool); None: no mask
    keyframe: int | None = None  # stored in `extra` under KEYFRAME
    extra: Mapping[str, Any] = field(default_factory=dict)  # any other JSON details

    def extra_json(self) -> dict[str, Any]:
        """The `extra` column's object: `extra` plus the keyframe when there is one."""
        return dict(self.extra) | ({} if self.keyframe is None else {KEYFRAME: int(self.keyframe)})
