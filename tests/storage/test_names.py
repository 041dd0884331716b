"""Untrusted names never escape the store prefix; video ids are stable content hashes."""

from __future__ import annotations

import hashlib
import os

import pytest

import storage
from ghost_tasks.errors import InputError
from storage.names import VIDEO_ID_RE
from storage.schema import LabelRow
from tests.storage.synthetic import SyntheticVideo, frame_rows

DIGEST = hashlib.sha256(b"content").hexdigest()
HOSTILE_NAMES = [
    "../../etc/passwd",
    "/absolute/path/video.mp4",
    "C:\\Users\\x\\..\\video.mp4",
    "..",
    ".",
    "",
    "   ",
    "\u202eevil\u202d.mp4",  # right-to-left override
    "ＦＵＬＬＷＩＤＴＨ ｖｉｄｅｏ",
    "视频 dashcam 🚗",
    "a" * 500,
    "name\x00with\nnul",
    "s3://other-bucket/key",
    "video.mp4/../../..",
]


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_video_id_is_path_safe(name):
    video_id = storage.video_id_from_digest(DIGEST, name)
    assert VIDEO_ID_RE.fullmatch(video_id)
    assert "/" not in video_id and "\\" not in video_id and "." not in video_id
    assert video_id.endswith("-" + DIGEST[:16])
    assert len(video_id) <= 57


def test_video_id_is_stable_and_content_addressed():
    assert storage.video_id_from_digest(DIGEST, "Drive 1.mp4") == storage.video_id_from_digest(
        DIGEST.upper(), "Drive 1.mp4"
    )
    assert storage.video_id_from_digest(DIGEST, "Drive 1.mp4") == "drive-1-" + DIGEST[:16]
    other = hashlib.sha256(b"other content").hexdigest()
    assert storage.video_id_from_digest(other, "Drive 1.mp4") != storage.video_id_from_digest(
        DIGEST, "Drive 1.mp4"
    )


@pytest.mark.parametrize("digest", ["", "xyz", DIGEST[:40], DIGEST + "0", "g" * 64])
def test_bad_digest_is_refused(digest):
    with pytest.raises(InputError):
        storage.video_id_from_digest(digest, "x")


@pytest.mark.parametrize(
    "video_id", ["../x", "a/b", "/abs", "..", ".", "", "A", "x.y", "x\\y", "é", "-lead", "a" * 65]
)
def test_store_refuses_unsafe_ids(tmp_path, video_id):
    store = storage.open_store(tmp_path / "store")
    rows = frame_rows(SyntheticVideo("x", shards=1), 0)
    with pytest.raises(InputError, match="invalid video id"):
        store.write_frame_shard(video_id, 0, rows)
    with pytest.raises(InputError, match="invalid video id"):
        store.has_frames(video_id)
    assert not os.path.exists(tmp_path / "store" / "frames") and not any(tmp_path.parent.glob("x"))


def test_commit_refuses_foreign_shard_uris(tmp_path):
    store = storage.open_store(tmp_path / "store")
    a, b = SyntheticVideo("a", shards=1), SyntheticVideo("b", shards=1)
    a_uri = store.write_frame_shard(a.video_id, 0, frame_rows(a, 0))
    outside = tmp_path / "outside.parquet"
    outside.write_bytes(open(a_uri[len("file://") :], "rb").read())
    for bad in (
        str(outside),
        f"file://{outside}",
        "frames/../../outside.parquet",
        "/etc/passwd",
        "s3://bucket/x.parquet",
    ):
        with pytest.raises(InputError, match="not a staged shard"):
            store.commit_frames(a.video_id, {}, [bad])
    with pytest.raises(InputError, match="not a staged shard"):
        store.commit_frames(b.video_id, {}, [a_uri])  # another video's shard


def test_bad_label_version_and_shard_index(tmp_path):
    store = storage.open_store(tmp_path / "store")
    video = SyntheticVideo("a", shards=1)
    for version in ("", "V1", "a/b", "../x", "a" * 65, "a_b"):
        with pytest.raises(InputError):
            store.write_unit_labels(video.video_id, version, 0, [], {})
    for shard in (-1, 1.5, "0", True, 10**7):
        with pytest.raises(InputError):
            store.write_frame_shard(video.video_id, shard, frame_rows(video, 0))
    with pytest.raises(InputError, match="invalid model"):
        store.write_unit_labels(
            video.video_id, "v1", 0, [LabelRow(0, 0.0, "ok")], {"../m": {"cameras.bin": b""}}
        )


def test_a_video_keeps_its_id_across_releases():
    """Ids name content and sampling; a store written by an earlier release must find its videos
    again (the values below are the ids that release gave this content)."""
    from ghost_tasks.config import FramesConfig
    from storage.names import video_id_of

    content = "0" * 64
    assert video_id_of(content, FramesConfig().sampling(), "clip.mp4") == "clip-cc683b2b97aca3d4"
    assert (
        video_id_of(content, FramesConfig(image_format="png").sampling(), "clip.mp4")
        == "clip-93db91b21407843c"
    )
    assert video_id_of(content, FramesConfig(fps=5.0).sampling(), "clip.mp4") != "clip-cc683b2b97aca3d4"
