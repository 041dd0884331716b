import fsspec
import pytest

from ghost_tasks.errors import InputError
from storage.sources import content_digest, local_source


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
