"""The store API the labeling pipeline and training use, on local disk, memory:// and S3 (moto)."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

import storage
from ghost_tasks.errors import InputError
from storage.maintenance import export
from storage.names import model_name
from tests.storage.synthetic import CONFIG, VERSION, SyntheticVideo, frame_rows, label_rows, png, write_video


def decode(data: bytes, flags=cv2.IMREAD_UNCHANGED) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), flags)


def test_frames_round_trip(store):
    video = SyntheticVideo("drive one.mp4")
    assert not store.has_frames(video.video_id)
    uris = [
        store.write_frame_shard(video.video_id, shard, frame_rows(video, shard))
        for shard in range(video.shards)
    ]
    assert not store.has_frames(video.video_id), "staged shards must stay invisible until commit"
    assert store.videos() == []
    manifest_uri = store.commit_frames(video.video_id, {"fps": 10.0, "source_name": video.name}, uris)
    assert manifest_uri.startswith(store.uri)
    assert store.has_frames(video.video_id)
    assert store.videos() == [video.video_id]
    assert store.video_meta(video.video_id)["fps"] == 10.0

    table = store.frames(video.video_id)
    assert table.column_names == ["frame_index", "timestamp_s", "shard_index"]
    assert table["frame_index"].to_pylist() == list(range(video.num_frames))
    assert table["shard_index"].to_pylist() == [i // video.frames_per_shard for i in range(video.num_frames)]

    for frame_index in (0, 7, video.num_frames - 1):
        image = cv2.cvtColor(decode(store.read_frame(video.video_id, frame_index)), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(image, video.image(frame_index))
    assert [i for i, _ in store.iter_frames(video.video_id, 4, 9)] == [4, 5, 6, 7, 8]
    with pytest.raises(InputError, match="no frame 99"):
        store.read_frame(video.video_id, 99)


def test_commit_is_idempotent_and_reopen_sees_it(store, store_uri):
    video = SyntheticVideo("again")
    write_video(store, video)
    first = store.commit_frames(
        video.video_id, {"fps": 1}, [store.write_frame_shard(video.video_id, 0, frame_rows(video, 0))]
    )
    reopened = storage.open_store(store_uri)
    assert first == reopened.uri + f"/manifests/frames/{video.video_id}.json"
    assert reopened.frames(video.video_id).num_rows == video.num_frames, "the first commit wins"
    assert reopened.video_meta(video.video_id)["fps"] == 10.0


def test_labels_round_trip(store, tmp_path):
    videos = [SyntheticVideo("a"), SyntheticVideo("b", shards=2)]
    for video in videos:
        write_video(store, video)
    assert store.label_versions() == [VERSION]
    assert store.latest_version() == VERSION
    assert store.label_config(VERSION) == CONFIG

    table = store.labels()
    assert table.column_names[:7] == [
        "video_id",
        "frame_index",
        "timestamp_s",
        "status",
        "reason",
        "camera_height",
        "model_id",
    ]
    assert table.num_rows == sum(video.num_frames for video in videos)
    video = videos[0]
    rows = [row for row in table.to_pylist() if row["video_id"] == video.video_id]
    assert [row["status"] for row in rows] == [video.status(i) for i in range(video.num_frames)]
    assert rows[3]["camera_height"] is None and rows[3]["reason"] == "no trajectory"

    np.testing.assert_array_equal(decode(store.read_mask(video.video_id, VERSION, 2)), video.mask(2))
    assert store.read_mask(video.video_id, VERSION, 3) is None
    assert store.label_summary(video.video_id, VERSION)["frames"] == video.num_frames
    models = store.models(video.video_id, VERSION)
    assert sorted(models) == [model_name(shard, shard) for shard in range(3)]
    assert models[model_name(1, 1)]["images.bin"] == b"images.bin:1"

    out = tmp_path / "export"
    written = export(store, out)
    masks = sorted(p.name for p in (out / video.video_id / "masks").iterdir())
    assert masks == [f"{i:06d}.png" for i in range(video.num_frames) if video.status(i) == "ok"]
    with open(out / video.video_id / "frames.csv") as handle:
        exported = list(csv.DictReader(handle))
    assert list(exported[0]) == [
        "frame_index",
        "timestamp_s",
        "status",
        "reason",
        "camera_height",
        "model_id",
    ]
    assert len(exported) == video.num_frames and exported[3]["camera_height"] == ""
    model_dir = out / video.video_id / "models" / model_name(2, 2)
    assert (model_dir / "points3D.bin").read_bytes() == b"points3D.bin:2"
    assert len(written) == sum(1 for p in out.rglob("*") if p.is_file())
    assert not (out / video.video_id / "frames").exists()  # frames only when asked

    with_frames = tmp_path / "export_frames"
    export(store, with_frames, frames=True)
    frames = sorted(p.name for p in (with_frames / video.video_id / "frames").iterdir())
    assert frames == masks  # the stored bytes of each masked frame (PNG here), named like its mask
    for path in (with_frames / video.video_id / "frames").iterdir():
        assert path.read_bytes() == store.read_frame(video.video_id, int(path.stem))


def test_versions_complete_and_ordered(store):
    a, b = SyntheticVideo("a", shards=1), SyntheticVideo("b", shards=1)
    write_video(store, a, "old")
    write_video(store, b, "old")
    write_video(store, a, "new")
    assert store.label_versions() == ["old"], "'new' lacks video b"
    assert store.label_versions(complete_only=False) == ["old", "new"]
    assert store.labels()["video_id"].unique().to_pylist() == sorted([a.video_id, b.video_id])
    write_video(store, b, "new")
    assert store.label_versions() == ["old", "new"]
    assert store.latest_version() == "new"
    assert store.has_labels(a.video_id, "old") and not store.has_labels(a.video_id, "other")
    with pytest.raises(InputError, match="no label version missing"):
        store.labels("missing")


def test_same_version_with_other_config_is_refused(local_store):
    video = SyntheticVideo("c", shards=1)
    write_video(local_store, video)
    uri = local_store.write_unit_labels(video.video_id, "v2", 0, label_rows(video, 0), {})
    local_store.commit_labels(video.video_id, "v2", {"x": 1}, {}, [uri])
    other = SyntheticVideo("d", shards=1)
    write_video(local_store, other)
    uri = local_store.write_unit_labels(other.video_id, "v2", 0, label_rows(other, 0), {})
    with pytest.raises(InputError, match="different config"):
        local_store.commit_labels(other.video_id, "v2", {"x": 2}, {}, [uri])


def test_bad_inputs_raise_input_error(local_store):
    video = SyntheticVideo("e")
    rows = frame_rows(video, 0)
    with pytest.raises(InputError, match="not JPEG or PNG"):
        local_store.write_frame_shard(video.video_id, 0, [{**rows[0], "image": b"jpeg?"}])
    with pytest.raises(InputError, match="given twice"):
        local_store.write_frame_shard(video.video_id, 0, rows + rows[:1])
    first = local_store.write_frame_shard(video.video_id, 0, rows)
    overlapping = local_store.write_frame_shard(video.video_id, 1, rows[-2:])
    with pytest.raises(InputError, match="in shards 0 and 1"):
        local_store.commit_frames(video.video_id, {}, [first, overlapping])
    with pytest.raises(InputError, match="no shards"):
        local_store.commit_frames(video.video_id, {}, [])
    with pytest.raises(InputError, match="no frames for video"):
        local_store.frames(video.video_id)
    with pytest.raises(InputError, match="no labels version"):
        local_store.read_mask(video.video_id, VERSION, 0)
    with pytest.raises(InputError, match="no complete label version"):
        local_store.labels()
    with pytest.raises(InputError, match="invalid label version"):
        local_store.has_labels(video.video_id, "V1/../x")
    with pytest.raises(InputError, match="not JSON"):
        local_store.commit_frames(video.video_id, {"fps": object()}, [first])


@pytest.mark.parametrize("uri", ["", "nosuchfs://bucket/x", "memory://"])
def test_bad_uri(uri):
    with pytest.raises(InputError):
        storage.open_store(uri)


def test_corrupt_shard_read_raises_input_error(tmp_path):
    store = storage.open_store(tmp_path / "store")
    video = SyntheticVideo("f", shards=1)
    write_video(store, video)
    shard = next((tmp_path / "store" / "frames" / video.video_id).glob("*.parquet"))
    shard.write_bytes(b"garbage" * 10)
    with pytest.raises(InputError, match="corrupt shard"):
        storage.open_store(tmp_path / "store").read_frame(video.video_id, 0)


def test_shards_are_plain_parquet_with_hf_image_features(tmp_path):
    """What pyarrow, DuckDB and `datasets.load_dataset("parquet")` see when pointed at the files."""
    store = storage.open_store(tmp_path / "store")
    video = SyntheticVideo("g")
    write_video(store, video)
    frames = pq.read_table(tmp_path / "store" / "frames")
    assert frames.num_rows == video.num_frames
    assert frames.schema.field("image").type.names == ["bytes", "path"]
    features = json.loads(frames.schema.metadata[b"huggingface"])["info"]["features"]
    assert features["image"] == {"_type": "Image"} and features["frame_index"]["dtype"] == "int64"
    labels_file = sorted((tmp_path / "store" / "labels" / VERSION / video.video_id).glob("*.parquet"))[0]
    metadata = pq.read_metadata(labels_file)
    assert metadata.num_row_groups == metadata.num_rows <= 32, "one sample per row group"
    labels = pq.read_table(labels_file)
    assert labels["mask"][0].as_py()["bytes"] == png(video.mask(0))
    assert json.loads(labels["extra"][0].as_py()) == {"shard": 0}


@pytest.mark.parametrize("image_format, signature", [("jpeg", b"\xff\xd8\xff"), ("png", b"\x89PNG")])
def test_the_frame_writer_encodes_frames_and_cuts_a_shard_every_frames_per_shard(
    tmp_path, image_format, signature
):
    from storage.shards import ShardConfig

    store = storage.open_store(tmp_path / "store", config=ShardConfig(frames_per_shard=4))
    writer = store.frame_writer("writer-0123456789abcdef", image_format, jpeg_quality=95)
    frames = [np.full((24, 32, 3), 20 * index, np.uint8) for index in range(10)]
    for index, image in enumerate(frames):
        writer.add(index, index / 10, image)
    shard_uris = writer.close()
    assert len(shard_uris) == 3
    store.commit_frames("writer-0123456789abcdef", {}, shard_uris)
    table = store.frames("writer-0123456789abcdef")
    assert table["shard_index"].to_pylist() == [0, 0, 0, 0, 1, 1, 1, 1, 2, 2]
    for index, image in enumerate(frames):
        data = store.read_frame("writer-0123456789abcdef", index)
        assert data.startswith(signature)
        decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        assert np.abs(decoded.astype(int) - image).max() <= (0 if image_format == "png" else 2)
    with pytest.raises(InputError, match="frame format must be one of jpeg, png"):
        store.frame_writer("writer-0123456789abcdef", "webp").add(0, 0.0, frames[0])
