"""Arguments several subcommands share: the store, the labeling settings, a pydantic model's fields.

The labeling flags are generated from `ghost_tasks.settings.LABEL_SETTINGS`, so `ghost label`,
`ghost flow dataset|relabel` and the flows' parameters cannot drift apart.
"""

from __future__ import annotations

import argparse
import typing

from ghost_tasks.errors import GhostError
from ghost_tasks.settings import LABEL_SETTINGS


def store_uri_argument(text: str) -> str:
    """argparse `type`: the store's absolute identity (local paths resolved here, at the edge)."""
    from storage.names import resolve_store_uri

    try:
        return resolve_store_uri(text)
    except GhostError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def add_store_argument(parser: argparse.ArgumentParser) -> None:
    from storage.names import default_store_uri

    parser.add_argument(
        "--store",
        type=store_uri_argument,
        default=default_store_uri(),
        help="store URI (default: $GHOST_STORE or ./data/store)",
    )


def _with_default(help_text: str, default) -> str:
    return help_text if default is None or "default" in help_text else f"{help_text} (default: {default})"


def add_label_arguments(
    parser: argparse.ArgumentParser, title: str = "labeling (changes the label version)"
) -> None:
    """One flag per labeling setting; values are checked together by `label_config`."""
    group = parser.add_argument_group(title)
    for setting in LABEL_SETTINGS:
        group.add_argument(
            setting.flag,
            dest=setting.name,
            type=setting.type,
            choices=setting.choices,
            default=setting.default,
            help=_with_default(setting.help, setting.default),
        )


def label_values(args: argparse.Namespace) -> dict:
    """The labeling settings a parsed command line holds, by setting name."""
    return {setting.name: getattr(args, setting.name) for setting in LABEL_SETTINGS}


def add_model_arguments(parser: argparse.ArgumentParser, model, title: str) -> None:
    """One flag per field of a pydantic model: Literal -> choices, bool -> on/off, X | None -> X."""
    group = parser.add_argument_group(title)
    for name, field in model.model_fields.items():
        annotation = field.annotation
        inner = [arg for arg in typing.get_args(annotation) if arg is not type(None)]
        if typing.get_origin(annotation) is not typing.Literal and inner:
            annotation = inner[0]  # X | None
        flag, help_text = "--" + name.replace("_", "-"), _with_default(field.description, field.default)
        if annotation is bool:
            group.add_argument(
                flag, dest=name, action=argparse.BooleanOptionalAction, default=field.default, help=help_text
            )
        elif typing.get_origin(annotation) is typing.Literal:
            group.add_argument(
                flag, dest=name, choices=typing.get_args(annotation), default=field.default, help=help_text
            )
        else:
            group.add_argument(flag, dest=name, type=annotation, default=field.default, help=help_text)


def model_from(args: argparse.Namespace, model):
    """The pydantic model instance a parsed command line holds."""
    return model(**{name: getattr(args, name) for name in model.model_fields})
