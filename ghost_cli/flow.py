"""`ghost flow dataset|relabel|train|evaluate`: the Prefect flows (flows/, docs/orchestration.md).

Labeling flags come from the same declaration as `ghost label`'s (ghost_tasks.settings) and
execution flags from the flows' `Execution` model, so the CLI, the UI form and prefect.yaml
cannot drift apart.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from ghost_cli.arguments import add_label_arguments, add_model_arguments, add_store_argument, model_from
from ghost_tasks.errors import GhostError

INBOX_HELP = "folder or fsspec glob, e.g. 's3://bucket/inbox/*.mp4'"
# Seconds a flow waits for Prefect's temporary local server (no PREFECT_API_URL). Prefect's 20 s
# default failed one `make dataset` in three on a 2-core machine (2026-12-23: a fresh clone's
# first; after `make clean`, and in a second clone, it started in time).
SERVER_STARTUP_SECONDS = 180


def _config_json(text: str) -> dict:
    """Inline JSON, or @FILE holding it."""
    try:
        return json.loads(Path(text[1:]).read_text() if text.startswith("@") else text)
    except (OSError, ValueError) as error:
        raise GhostError(f"config must be a JSON object or @file.json: {error}") from None


def register(subparsers) -> None:
    """`ghost flow` with its dataset, relabel, train and evaluate subcommands."""
    from flows.settings import Execution  # pydantic only; prefect is imported when a flow runs

    flow_parser = subparsers.add_parser("flow", help="run a Prefect flow: dataset, relabel, train, evaluate")
    flows = flow_parser.add_subparsers(dest="flow_command", required=True)
    flow_parser.set_defaults(func=run)
    for name, text in (
        ("dataset", "label videos and/or an inbox into a store"),
        ("relabel", "label inbox videos the store lacks at the current label version"),
    ):
        parser = flows.add_parser(name, help=text, description=text)
        add_store_argument(parser)
        if name == "dataset":
            parser.add_argument(
                "--inputs", nargs="*", default=[], metavar="URI", help="video files or image folders"
            )
            parser.add_argument("--inbox", default=None, help=INBOX_HELP)
        else:
            parser.add_argument("--inbox", required=True, help=INBOX_HELP)
            parser.add_argument(
                "--all", action="store_true", help="also every video in the store (for a new label version)"
            )
        add_label_arguments(parser)
        add_model_arguments(parser, Execution, "execution")
    for name in ("train", "evaluate"):
        parser = flows.add_parser(name, help=f"run the {name} flow", description=f"run the {name} flow")
        parser.add_argument(
            "config",
            help="the flow's config as JSON (TrainConfig / EvalConfig fields, or MaskEvalConfig fields "
            "with truth_dir) or @file.json",
        )


def run(args: argparse.Namespace) -> int:
    # Prefect reads its settings when first imported, so this comes first; a user's value stays.
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", str(SERVER_STARTUP_SECONDS))
    from flows.report import FAILED
    from flows.runners import build_task_runner
    from flows.settings import Execution, LabelSettings

    if args.flow_command in ("train", "evaluate"):
        import importlib

        flow_function = getattr(importlib.import_module(f"flows.{args.flow_command}"), args.flow_command)
        config = _config_json(args.config)
        # A MaskEvalConfig (it names a truth folder) goes to the evaluate flow's `truth` parameter.
        if args.flow_command == "evaluate" and "truth_dir" in config:
            result = flow_function(truth=config)
        else:
            result = flow_function(config)
        print(json.dumps(result, indent=2, default=str))
        return 0
    labeling, execution = model_from(args, LabelSettings), model_from(args, Execution)
    labeling.to_config()  # bad flags fail here, in one line, before any run starts
    build_task_runner(execution)
    if args.flow_command == "dataset":
        from flows.dataset import dataset

        result = dataset(
            store=args.store, inputs=args.inputs, inbox=args.inbox, labeling=labeling, execution=execution
        )
    else:
        from flows.relabel import relabel

        result = relabel(
            inbox=args.inbox, store=args.store, all=args.all, labeling=labeling, execution=execution
        )
    for video in result["videos"]:
        line = f"{video['source_uri']}: {video['status']}"
        if video["summary"]:
            line += f", {video['summary']['frames']} frames, yield {video['summary']['yield']:.1%}"
        print(line + (f" ({video['reason']})" if video["reason"] else ""))
    print(
        f"store: {result['store']}, label version {result['label_version']}"
        f" (inspect: ghost store info --store {result['store']}; UI: docs/orchestration.md)"
    )
    return 1 if result["counts"][FAILED] else 0
