"""Store fixtures: local, memory:// and S3 against a real moto server on 127.0.0.1."""

from __future__ import annotations

import os
import uuid

import pytest

import storage

BUCKET = "ghost-test"
S3_ENV = {
    "AWS_ACCESS_KEY_ID": "testing",
    "AWS_SECRET_ACCESS_KEY": "testing",
    "AWS_DEFAULT_REGION": "us-east-1",
}


@pytest.fixture(scope="session")
def s3_endpoint() -> str:
    """A moto S3 server in this process; the s3fs client talks HTTP to it like to AWS."""
    import boto3
    import moto.server as server_module  # test dependencies: a missing one fails, never skips
    import s3fs  # noqa: F401

    server = server_module.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    endpoint = f"http://{host}:{port}"
    boto3.client(
        "s3",
        endpoint_url=endpoint,
        region_name="us-east-1",
        aws_access_key_id="testing",
        aws_secret_access_key="testing",
    ).create_bucket(Bucket=BUCKET)
    yield endpoint
    server.stop()


@pytest.fixture
def s3_env(s3_endpoint, monkeypatch) -> dict[str, str]:
    """AWS_* variables that point any s3fs client (here or in a subprocess) at the moto server."""
    env = {**S3_ENV, "AWS_ENDPOINT_URL": s3_endpoint}
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    return env


def s3_options(endpoint: str) -> dict:
    return {
        "key": "testing",
        "secret": "testing",
        "client_kwargs": {"endpoint_url": endpoint, "region_name": "us-east-1"},
        "skip_instance_cache": True,
    }


@pytest.fixture
def s3_uri(s3_env) -> str:
    return f"s3://{BUCKET}/{uuid.uuid4().hex[:8]}/store"


@pytest.fixture
def memory_uri() -> str:
    return f"memory://ghost-{uuid.uuid4().hex[:8]}"


@pytest.fixture(params=["local", "memory", "s3"])
def store_uri(request, tmp_path) -> str:
    if request.param == "local":
        return str(tmp_path / "store")
    if request.param == "memory":
        return request.getfixturevalue("memory_uri")
    return request.getfixturevalue("s3_uri")


@pytest.fixture
def store(store_uri):
    return storage.open_store(store_uri)


@pytest.fixture
def local_store(tmp_path):
    return storage.open_store(str(tmp_path / "store"))


def subprocess_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for writer subprocesses: the repo on sys.path, one thread each."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = {**os.environ, "PYTHONPATH": root, "OMP_NUM_THREADS": "1", **(extra or {})}
    return env
