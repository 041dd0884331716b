"""Command line for the flows: `python -m flows.dataset ...` or `ghost flow dataset ...`.

Flags for labeling and execution are generated from the pydantic parameter models, so the
CLI, the UI form and prefect.yaml cannot drift apart.
"""

from __future__ import annotations

import argparse
import json
import sys
import typing
from pathlib import Path

from pydantic import BaseModel

from ghost_tasks.errors import GhostError


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_model_arguments(parser: argparse.ArgumentParser, model: type[BaseModel], title: str) -> None:
    """One flag per field: Literal -> choices, bool -> on/off switch, Optional -> its inner type."""
    group = parser.add_argument_group(title)
    for name, field in model.model_fields.items():
        annotation = field.annotation
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if typing.get_origin(annotation) is not typing.Literal and args:
            annotation = args[0]  # X | None
        help_text = field.description if "default" in field.description else f"{field.description} (default: {field.default})"
        if annotation is bool:
            group.add_argument(_flag(name), dest=name, action=argparse.BooleanOptionalAction, default=field.default, help=help_text)
        elif typing.get_origin(annotation) is typing.Literal:
            group.add_argument(_flag(name), dest=name, choices=typing.get_args(annotation), default=field.default, help=help_text)
        else:
            group.add_argument(_flag(name), dest=name, type=annotation, default=field.default, help=help_text)


def _model_from(args: argparse.Namespace, model: type[BaseModel]) -> BaseModel:
    return model(**{name: getattr(args, name) for name in model.model_fields})


def _add_store(parser: argparse.ArgumentParser) -> None:
    from ghost_tasks.cli.label import add_store_argument

    add_store_argument(parser)


def _config_json(text: str) -> dict:
    """Inline JSON, or @FILE holding it."""
    try:
        return json.loads(Path(text[1:]).read_text() if text.startswith("@") else text)
    except (OSError, ValueError) as error:
        raise GhostError(f"config must be a JSON object or @file.json: {error}") from None


def register(subparsers) -> None:
    """Add dataset, relabel, train and evaluate subcommands (also used by `ghost flow`)."""
    from flows.settings import Execution, LabelSettings

    for name, text in (("dataset", "label videos and/or an inbox into a store"),
                       ("relabel", "label inbox videos the store lacks at the current label version")):
        parser = subparsers.add_parser(name, help=text, description=text)
        _add_store(parser)
        if name == "dataset":
            parser.add_argument("--inputs", nargs="*", default=[], metavar="URI", help="video files or image folders")
            parser.add_argument("--inbox", default=None, help="folder or fsspec glob, e.g. 's3://bucket/inbox/*.mp4'")
        else:
            parser.add_argument("--inbox", required=True, help="folder or fsspec glob, e.g. 's3://bucket/inbox/*.mp4'")
            parser.add_argument("--all", action="store_true", help="also every video in the store (for a new label version)")
        add_model_arguments(parser, LabelSettings, "labeling (changes the label version)")
        add_model_arguments(parser, Execution, "execution")
        parser.set_defaults(flow_command=name)
    for name in ("train", "evaluate"):
        parser = subparsers.add_parser(name, help=f"run the {name} flow", description=f"run the {name} flow")
        parser.add_argument("config", help="the flow's config as JSON (TrainConfig / EvalConfig fields, or "
                            "MaskEvalConfig fields with truth_dir) or @file.json")
        parser.set_defaults(flow_command=name)


def run(args: argparse.Namespace) -> int:
    from flows.runners import build_task_runner
    from flows.settings import Execution, LabelSettings

    if args.flow_command in ("train", "evaluate"):
        import importlib

        flow_function = getattr(importlib.import_module(f"flows.{args.flow_command}"), args.flow_command)
        config = _config_json(args.config)
        # A MaskEvalConfig (it names a truth folder) goes to the evaluate flow's `truth` parameter.
        result = flow_function(truth=config) if args.flow_command == "evaluate" and "truth_dir" in config \
            else flow_function(config)
        print(json.dumps(result, indent=2, default=str))
        return 0
    labeling, execution = _model_from(args, LabelSettings), _model_from(args, Execution)
    labeling.to_config()  # bad flags fail here, in one line, before any run starts
    build_task_runner(execution)
    if args.flow_command == "dataset":
        from flows.dataset import dataset

        result = dataset(store=args.store, inputs=args.inputs, inbox=args.inbox, labeling=labeling, execution=execution)
    else:
        from flows.relabel import relabel

        result = relabel(inbox=args.inbox, store=args.store, all=args.all, labeling=labeling, execution=execution)
    for video in result["videos"]:
        line = f"{video['source_uri']}: {video['status']}"
        if video["summary"]:
            line += f", {video['summary']['frames']} frames, yield {video['summary']['yield']:.1%}"
        print(line + (f" ({video['reason']})" if video["reason"] else ""))
    print(f"store: {result['store']}, label version {result['label_version']}"
          f" (inspect: ghost store info --store {result['store']}; UI: docs/orchestration.md)")
    return 1 if result["counts"]["failed"] else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m flows", description="ghost's Prefect flows")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return run(args)
    except GhostError as error:
        print(f"ghost: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
