"""storage/schema.py is the one definition of the label schema: readers, exports and the yield follow it."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

import storage
from ghost_tasks.errors import InputError
from ghost_tasks.qc import summarize
from storage.maintenance import export, info, verify
from storage.names import model_name
from storage.schema import (
    EXPORT_COLUMNS,
    HAS_MASK,
    LABEL_INDEX_COLUMNS,
    LABEL_ROW_COLUMNS,
    LABEL_SCHEMA,
    LABELS_TABLE_SCHEMA,
    LabelRow,
)
from storage.shards import ShardConfig, encode_labels, encode_mask
from tests.storage.synthetic import VERSION, SyntheticVideo, frame_rows, png, write_video


def test_readers_and_export_take_their_columns_from_the_schema(tmp_path):
    store = storage.open_store(tmp_path / "store")
    video = SyntheticVideo("schema", shards=1)
    write_video(store, video)
    assert store.labels(VERSION).schema == LABELS_TABLE_SCHEMA
    rows = store.label_rows(video.video_id, VERSION)
    assert rows.column_names == list(LABEL_ROW_COLUMNS)
    assert all(rows.schema.field(name).type == LABEL_SCHEMA.field(name).type for name in rows.column_names)
    entry = store.labels_manifest(video.video_id, VERSION)["shards"][0]
    assert set(LABEL_INDEX_COLUMNS) | {HAS_MASK} <= set(entry)
    export(store, tmp_path / "out", VERSION)
    with open(tmp_path / "out" / video.video_id / "frames.csv") as handle:
        assert next(csv.reader(handle)) == list(EXPORT_COLUMNS)


def test_the_store_encodes_masks_as_before():
    """Same PNG bytes as the pipeline wrote before storage took arrays: stores stay readable."""
    mask = SyntheticVideo("m").mask(5)
    assert encode_mask(mask, "mask") == png(mask) == cv2.imencode(".png", mask)[1].tobytes()
    assert encode_mask(mask > 0, "mask") == png(mask)
    for bad in (mask // 255 * 7, mask.astype(np.float32), np.stack([mask] * 3, axis=-1)):
        with pytest.raises(InputError, match="0/255"):
            encode_mask(bad, "mask")


def test_rows_are_label_rows_and_the_keyframe_goes_to_extra():
    row = LabelRow(frame_index=0, timestamp_s=0.0, status="ok", keyframe=3, extra={"note": 1})
    assert row.extra_json() == {"keyframe": 3, "note": 1}
    with pytest.raises(InputError, match="LabelRow"):
        rows = [{"frame_index": 0, "timestamp_s": 0.0, "status": "ok"}]
        encode_labels("v", VERSION, 0, rows, None, ShardConfig())


def test_model_names_are_shard_dash_model():
    """The stored name of shard 3's model 1 (existing stores hold these names)."""
    assert model_name(3, 1) == "3-1"
    with pytest.raises(InputError):
        model_name(0, -1)


def test_store_info_and_labeling_qc_report_one_yield(tmp_path):
    store = storage.open_store(tmp_path / "store")
    video = SyntheticVideo("yield", shards=1)
    frames = store.write_frame_shard(video.video_id, 0, frame_rows(video, 0))
    store.commit_frames(video.video_id, {}, [frames])
    statuses = ["ok", "ok", "null", "no_future", "stationary"]
    rows = [LabelRow(frame_index=i, timestamp_s=i / 10, status=status) for i, status in enumerate(statuses)]
    labels = store.write_unit_labels(video.video_id, VERSION, 0, rows)
    store.commit_labels(video.video_id, VERSION, {}, {}, [labels])
    counts = {status: statuses.count(status) for status in set(statuses)}
    (version,) = info(store)["label_versions"]
    assert version["yield"] == summarize(counts, {}, [])["yield"] == pytest.approx(2 / 4)


def test_a_schema_1_store_reads_with_the_new_index_names(tmp_path):
    """Schema 1 called both indices `chunk_index` (and a unit's description `chunk`): its
    manifests and shard footers read as `shard_index` (frames) and `unit_index` (labels)."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    from storage.shards import HEADER_KEY, INDEX_KEY, read_footer

    store = storage.open_store(tmp_path / "store")
    video = SyntheticVideo("legacy", shards=2)
    write_video(store, video)
    for manifest_path in (tmp_path / "store" / "manifests").rglob(f"{video.video_id}.json"):
        manifest = json.loads(manifest_path.read_text())
        for entry in manifest["shards"]:
            entry["chunk_index"] = entry.pop("shard_index", None) or entry.pop("unit_index", 0)
        manifest["schema_version"] = 1
        manifest_path.write_text(json.dumps(manifest))
    legacy = storage.open_store(tmp_path / "store")
    assert legacy.frames(video.video_id)["shard_index"].to_pylist() == [
        index // video.frames_per_shard for index in range(video.num_frames)
    ]
    label_entries = legacy.labels_manifest(video.video_id, VERSION)["shards"]
    assert [entry["unit_index"] for entry in label_entries] == [0, 1]
    assert legacy.labels(VERSION).num_rows == video.num_frames
    assert verify(legacy) == []

    header = {"schema_version": 1, "kind": "labels", "chunk_index": 3, "chunk": {"bounds": [3, 0, 0, 9, 9]}}
    path = tmp_path / "legacy.parquet"
    table = pa.table({"frame_index": [0]}).replace_schema_metadata(
        {HEADER_KEY: json.dumps(header), INDEX_KEY: json.dumps({})}
    )
    pq.write_table(table, path)
    footer = read_footer(pq.ParquetFile(path), "legacy shard")
    assert (footer.header["unit_index"], footer.header["unit"]) == (3, {"bounds": [3, 0, 0, 9, 9]})
    assert "chunk_index" not in footer.header and "chunk" not in footer.header
