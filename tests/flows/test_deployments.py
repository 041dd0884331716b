"""prefect.yaml against the flows it deploys: only keys the flows take, no setting re-typed.

A deployment that re-types a default (`epochs: 25`, `size: 1280x720`) stops following the config
when the default changes, and labels at another version than `ghost label`; a misspelt key would
label or train with the default and say nothing.
"""

from __future__ import annotations

import copy
import importlib
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from contextlib import suppress
from pathlib import Path

import pytest
import yaml
from prefect.client.orchestration import get_client
from prefect.deployments import run_deployment
from prefect.exceptions import ParameterTypeError, SignatureMismatchError
from prefect.settings import PREFECT_API_URL, temporary_settings

from ghost_tasks.settings import label_config
from tests.flows.conftest import LABELING

PREFECT_YAML = Path(__file__).resolve().parents[2] / "prefect.yaml"
TEMPLATE = re.compile(r"\{\{\s*\$(\w+)\s*\}\}")
# Keys with a default that a deployment may still set: where things are, not how they are made
# (and any value taken from the environment at deploy time, {{ $VAR }}).
PLACES = {("inputs",), ("config", "checkpoint"), ("config", "report_dir")}


def deployments(text: str | None = None) -> dict[str, dict]:
    loaded = yaml.safe_load(text if text is not None else PREFECT_YAML.read_text())
    return {deployment["name"]: deployment for deployment in loaded["deployments"]}


def deployed_flow(deployment: dict):
    path, name = deployment["entrypoint"].split(":")
    return getattr(importlib.import_module(path.removesuffix(".py").replace("/", ".")), name)


def filled(value):
    """Parameters as the worker gets them: each {{ $VAR }} replaced by a stand-in value."""
    if isinstance(value, dict):
        return {key: filled(item) for key, item in value.items()}
    if isinstance(value, list):
        return [filled(item) for item in value]
    return TEMPLATE.sub(lambda match: f"/deploy/{match.group(1)}", value) if isinstance(value, str) else value


def leaves(parameters: dict, prefix: tuple = ()):
    for key, value in parameters.items():
        if isinstance(value, dict) and value:
            yield from leaves(value, prefix + (key,))
        else:
            yield prefix + (key,)


def at(parameters: dict, path: tuple):
    for key in path:
        parameters = parameters[key]
    return parameters


def without(parameters: dict, path: tuple) -> dict:
    trimmed = copy.deepcopy(parameters)
    parent = trimmed
    for key in path[:-1]:
        parent = parent[key]
    del parent[path[-1]]
    return trimmed


def set_defaults(deployment: dict) -> list[str]:
    """Keys the deployment sets although the flow has a default for them (its places aside):
    removing the key still validates, so the value only repeats or overrides the default."""
    flow = deployed_flow(deployment)
    given = deployment.get("parameters", {})
    parameters = filled(given)
    validated = flow.validate_parameters(parameters)
    found = []
    for path in leaves(parameters):
        if path in PLACES or TEMPLATE.search(str(at(given, path))):
            continue
        try:
            default = flow.validate_parameters(without(parameters, path))
        except (ParameterTypeError, SignatureMismatchError):
            continue  # required: the deployment must give it
        relation = "repeats" if default == validated else "differs from"
        found.append(f"{deployment['name']}: {'.'.join(path)} {relation} the flow's default")
    return found


@pytest.mark.parametrize("name", sorted(deployments()))
def test_every_deployment_gives_only_keys_its_flow_takes(name):
    deployment = deployments()[name]
    deployed_flow(deployment).validate_parameters(filled(deployment.get("parameters", {})))


def test_no_deployment_sets_a_setting_that_has_a_default():
    assert [problem for deployment in deployments().values() for problem in set_defaults(deployment)] == []


def test_the_drift_check_sees_a_repeated_and_a_different_default():
    text = PREFECT_YAML.read_text()
    for epochs, relation in ((25, "repeats"), (20, "differs from")):
        train_epochs = f"run_dir: ./data/runs/train\n        epochs: {epochs}"
        drifted = deployments(text.replace("run_dir: ./data/runs/train", train_epochs))
        assert set_defaults(drifted["train"]) == [f"train: config.epochs {relation} the flow's default"]
    dataset_size = 'store: "{{ $GHOST_STORE }}"\n      labeling: {size: 1280x720}'
    drifted = deployments(text.replace('store: "{{ $GHOST_STORE }}"', dataset_size, 1))
    assert set_defaults(drifted["dataset"]) == ["dataset: labeling.size repeats the flow's default"]


@pytest.mark.parametrize("name", ["dataset", "relabel-nightly"])
def test_label_deployments_label_at_the_clis_version(name):
    deployment = deployments()[name]
    validated = deployed_flow(deployment).validate_parameters(filled(deployment["parameters"]))
    assert validated["labeling"].to_config().label_version == label_config({}).label_version


@pytest.mark.parametrize(
    ("name", "parameters", "key", "accepted"),
    [
        ("dataset", {"labeling": {"fsp": 5}}, "'fsp' in LabelSettings", "size, fps,"),
        ("dataset", {"execution": {"worker": 5}}, "'worker' in Execution", "workers"),
        ("train", {"config": {"epochz": 5}}, "'epochz' in TrainConfig", "epochs"),
        ("train", {"config": {"model": {"encodr": "x"}}}, "'encodr' in ModelConfig", "arch"),
        ("evaluate", {"config": {"chekpoint": "x"}}, "'chekpoint' in EvalConfig", "checkpoint"),
    ],
)
def test_a_misspelt_key_is_an_error_naming_it_and_the_accepted_ones(name, parameters, key, accepted):
    deployment = deployments()[name]
    given = filled(deployment["parameters"])
    for outer, inner in parameters.items():
        given[outer] = given.get(outer, {}) | inner
    with pytest.raises(ParameterTypeError) as raised:
        deployed_flow(deployment).validate_parameters(given)
    (line,) = [line for line in str(raised.value).splitlines() if "unknown key" in line]
    assert key in line and "accepted:" in line and accepted in line.split("accepted:")[1]


def test_a_misspelt_parameter_is_an_error_naming_the_flows_parameters():
    deployment = deployments()["dataset"]
    given = filled(deployment["parameters"]) | {"labelling": {"fps": 5}}
    with pytest.raises(SignatureMismatchError, match="labelling"):
        deployed_flow(deployment).validate_parameters(given)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def served(tmp_path):
    """`make serve` as a user starts it: its own server (SQLite under tmp), the process pool,
    prefect.yaml's deployments and a process worker running flows from this checkout."""
    port = free_port()
    api_url = f"http://127.0.0.1:{port}/api"
    places = {"store": f"file://{tmp_path / 'store'}", "inbox": tmp_path / "inbox"}
    places["inbox"].mkdir()
    env = os.environ | {
        "GHOST_REPO": str(PREFECT_YAML.parent),
        "GHOST_STORE": places["store"],
        "GHOST_INBOX": str(places["inbox"]),
        "GHOST_TRAIN_POOL": "ghost-process",
        "PREFECT_WORKER_QUERY_SECONDS": "2",  # the worker polls every 2 s, not every 10
    }
    env.pop("PREFECT_API_URL", None)
    serve = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flows.serve",
            "--port",
            str(port),
            "--home",
            str(tmp_path / "prefect"),
            "--deploy",
        ],
        cwd=PREFECT_YAML.parent,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        with temporary_settings(updates={PREFECT_API_URL: api_url}):
            deadline = time.monotonic() + 240
            names = set(deployments())
            while True:
                assert serve.poll() is None, serve.stdout.read()
                with suppress(Exception), get_client(sync_client=True) as client:
                    if {deployment.name for deployment in client.read_deployments()} >= names:
                        break
                assert time.monotonic() < deadline, "prefect.yaml's deployments were not registered"
                time.sleep(2)
            yield places
    finally:
        serve.terminate()
        serve.wait(timeout=60)


@pytest.mark.slow  # a server, a deploy and a worker's flow runs (make test-slow, by hand)
def test_served_deployments_label_a_clip_and_an_inbox_into_the_store(served, inbox):
    """The dataset deployment on one clip, then the nightly relabel on the inbox: a worker runs
    both from this checkout, and the results are read back from the store."""
    from storage import open_store

    shutil.copy(inbox / "b.mp4", served["inbox"] / "b.mp4")
    small = {"labeling": LABELING.model_dump(exclude_defaults=True)}
    runs = {}
    for deployment, parameters in (
        ("dataset/dataset", {"inputs": [str(inbox / "a.mp4")], "inbox": None} | small),
        ("relabel/relabel-nightly", small),
    ):
        run = run_deployment(deployment, parameters=parameters, timeout=600)
        assert run.state.is_completed(), f"{deployment}: {run.state}"
        runs[deployment] = run
    store = open_store(served["store"])
    assert len(store.videos()) == 2
    (version,) = store.label_versions()
    assert version == LABELING.to_config().label_version
    sources = sorted(store.video_meta(video)["source_uri"] for video in store.videos())
    assert sources == sorted([str(inbox / "a.mp4"), str(served["inbox"] / "b.mp4")])
    assert all(store.label_rows(video, version).num_rows for video in store.videos())
