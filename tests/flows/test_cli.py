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
