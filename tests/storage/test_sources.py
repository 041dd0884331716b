import uuid
from pathlib import Path

import fsspec
import pytest

from ghost_tasks.errors import InputError
from storage.sources import content_digest, list_inbox, local_source
from tests.storage.conftest import BUCKET


def test_remote_file_is_copied_locally_and_digest_is_stable(tmp_path):
    filesystem = fsspec.filesystem("memory")
    filesystem.pipe("/inbox/drive.mp4", b"video bytes" * 1000)
    with local_source("memory://inbox/drive.mp4") as path:
        assert path.read_bytes() == b"video bytes" * 1000
        remote_digest = content_digest(path)
    assert not path.exists(), "the scratch copy disappears with the context"
    local = tmp_path / "drive.mp4"
    local.write_bytes(b"video bytes" * 1000)
    with local_source(str(local)) as path:
        assert path == local
        assert content_digest(path) == remote_digest


def test_remote_folder_and_missing_inputs(tmp_path):
    filesystem = fsspec.filesystem("memory")
    filesystem.pipe("/frames/000000.png", b"a")
    filesystem.pipe("/frames/000001.png", b"b")
    with local_source("memory://frames") as path:
        assert sorted(p.name for p in path.iterdir()) == ["000000.png", "000001.png"]
        first = content_digest(path)
    filesystem.pipe("/frames/000001.png", b"c")
    with local_source("memory://frames") as path:
        assert content_digest(path) != first
    with pytest.raises(InputError, match="no such file"):
        with local_source("memory://nothing/here.mp4"):
            pass
    with pytest.raises(InputError, match="no such file"):
        with local_source(str(tmp_path / "missing.mp4")):
            pass


def test_inbox_lists_a_folder_or_a_glob(tmp_path):
    (tmp_path / "a.mp4").write_bytes(b"a")
    (tmp_path / "b.MOV").write_bytes(b"b")
    (tmp_path / "frames").mkdir()  # an image folder is a video too
    (tmp_path / ".partial").write_bytes(b"")
    assert list_inbox(str(tmp_path)) == [str(tmp_path / name) for name in ("a.mp4", "b.MOV", "frames")]
    assert list_inbox(str(tmp_path / "*.mp4")) == [str(tmp_path / "a.mp4")]
    with pytest.raises(InputError, match="not a folder and not a glob"):
        list_inbox(str(tmp_path / "a.mp4"))


def test_inbox_on_s3(s3_env):
    import boto3

    prefix = f"inbox-{uuid.uuid4().hex[:8]}/2024"
    s3 = boto3.client("s3", endpoint_url=s3_env["AWS_ENDPOINT_URL"])
    for name in ("a.mp4", "b.mp4", "notes.txt"):
        s3.put_object(Bucket=BUCKET, Key=f"{prefix}/{name}", Body=b"x")
    assert list_inbox(f"s3://{BUCKET}/{prefix}/*.mp4") == [
        f"s3://{BUCKET}/{prefix}/{name}" for name in ("a.mp4", "b.mp4")
    ]


def test_the_recorded_source_is_absolute_for_local_paths_and_as_given_for_uris(tmp_path, monkeypatch):
    from storage.sources import absolute_source_uri

    monkeypatch.chdir(tmp_path)
    assert absolute_source_uri("clips/a.mp4") == str(tmp_path / "clips" / "a.mp4")
    assert absolute_source_uri("file://clips/a.mp4") == str(tmp_path / "clips" / "a.mp4")
    assert absolute_source_uri("~/a.mp4") == str(Path.home() / "a.mp4")
    assert absolute_source_uri("s3://bucket/inbox/a.mp4") == "s3://bucket/inbox/a.mp4"
