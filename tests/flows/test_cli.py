"""`ghost flow ...`: the flows' command line lives in ghost_cli, above flows/."""

from __future__ import annotations

import argparse

from ghost_cli import flow as ghost_flow


def test_ghost_flow_subcommand_parses_labeling_and_execution_flags():
    parser = argparse.ArgumentParser()
    ghost_flow.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        [
            "flow",
            "relabel",
            "--inbox",
            "s3://b/in/*.mp4",
            "--all",
            "--mapper",
            "global",
            "--runner",
            "dask",
            "--address",
            "tcp://127.0.0.1:8786",
            "--workers",
            "4",
        ]
    )
    assert (args.flow_command, args.all, args.mapper, args.runner, args.workers) == (
        "relabel",
        True,
        "global",
        "dask",
        4,
    )
    assert args.func.__module__ == "ghost_cli.flow"


def _startup_timeout_prefect_reads(tmp_path, **env) -> int:
    """Runs `ghost flow train` on a config it refuses, then asks Prefect its server start timeout."""
    import os
    import subprocess
    import sys

    script = (
        "import ghost_cli\n"
        "ghost_cli.main(['flow', 'train', 'not json'])\n"
        "from prefect.settings import PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS as timeout\n"
        "print(timeout.value())\n"
    )
    environment = {
        key: value
        for key, value in os.environ.items()
        if key != "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS"
    }
    run = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**environment, **env},
    )
    assert run.returncode == 0, run.stderr
    assert "config must be a JSON object" in run.stderr
    return int(run.stdout.split()[-1])


def test_flows_wait_for_the_temporary_server_longer_than_prefects_default(tmp_path):
    assert _startup_timeout_prefect_reads(tmp_path) == ghost_flow.SERVER_STARTUP_SECONDS > 20


def test_a_users_server_startup_timeout_is_kept(tmp_path):
    assert _startup_timeout_prefect_reads(tmp_path, PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS="7") == 7
