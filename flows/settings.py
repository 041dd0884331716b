"""Flow parameters as pydantic models: JSON in the UI and prefect.yaml, a LabelConfig inside.

Prefect parameters must be JSON-able, so flows take plain settings and build the frozen
`LabelConfig` themselves. `LabelSettings` is generated from ghost_tasks.settings, the one
declaration `ghost label`'s flags come from too: same names, defaults, choices and help.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, Field, create_model, field_validator, model_validator

from ghost_tasks.config import LabelConfig
from ghost_tasks.errors import GhostError
from ghost_tasks.settings import (
    LABEL_SETTINGS,
    UNIT_WORKERS,
    WORKERS_HELP,
    LabelSetting,
    check_workers,
    label_config,
    unit_threads,
)


def check_keys(value: Any, cls: type) -> Any:
    """A misspelt key in prefect.yaml or a UI run must be an error, not the default silently
    (pydantic ignores unknown keys); nested configs are checked too. One line, naming the key and
    the accepted ones."""
    if not isinstance(value, dict):
        return value
    if dataclasses.is_dataclass(cls):
        hints = typing.get_type_hints(cls)  # resolved types, not the strings of `annotations`
        fields = {field.name: hints[field.name] for field in dataclasses.fields(cls)}
    else:
        fields = {name: info.annotation for name, info in cls.model_fields.items()}
    unknown = sorted(set(value) - set(fields))
    if unknown:
        raise ValueError(
            f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))} in "
            f"{cls.__name__}; accepted: {', '.join(fields)}"
        )
    for name, item in value.items():
        nested = fields[name]
        if isinstance(nested, type) and (dataclasses.is_dataclass(nested) or issubclass(nested, BaseModel)):
            check_keys(item, nested)
    return value


def known_keys(cls: type) -> Any:
    """`cls` as a flow parameter type whose unknown keys are an error (see check_keys)."""
    return Annotated[cls, BeforeValidator(lambda value: check_keys(value, cls))]


class KnownKeys(BaseModel):
    """Parameter models whose unknown keys are an error (see check_keys)."""

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, value: Any) -> Any:
        return check_keys(value, cls)


class _LabelSettingsBase(KnownKeys):
    def to_config(self) -> LabelConfig:
        """The frozen config these settings ask for (one-line GhostError when they do not fit)."""
        return label_config(self.model_dump())


def _parameter(setting: LabelSetting) -> tuple:
    """A pydantic field for one setting: choices become a Literal (a drop-down in the UI)."""
    annotation = Literal[setting.choices] if setting.choices else setting.type  # type: ignore[valid-type]
    if setting.default is None:
        annotation = annotation | None
    return annotation, Field(setting.default, description=setting.help)


LabelSettings = create_model(
    "LabelSettings",
    __base__=_LabelSettingsBase,
    __module__=__name__,
    __doc__="What `ghost label` takes as flags; any change here makes a new label version.",
    **{setting.name: _parameter(setting) for setting in LABEL_SETTINGS},
)


class Execution(KnownKeys):
    """Where tasks run and how many at once; none of this changes the labels."""

    runner: Literal["threads", "dask", "ray"] = Field("threads", description="task runner")
    address: str | None = Field(
        None, description="dask scheduler (tcp://host:8786) or ray address; none: a local cluster"
    )
    workers: int = Field(UNIT_WORKERS, description=f"{WORKERS_HELP} (threads, or local cluster workers)")
    reuse_staged: bool = Field(
        True, description="reuse units an earlier run staged in the store (checked intact there)"
    )

    @field_validator("workers")
    @classmethod
    def _workers(cls, workers: int) -> int:
        try:
            return check_workers(workers)
        except GhostError as error:
            raise ValueError(str(error)) from None

    @property
    def remote(self) -> bool:
        """Tasks run on the workers of a cluster at `address`, each machine its own."""
        return self.runner != "threads" and bool(self.address)

    @property
    def units_per_machine(self) -> int:
        """Units that share one machine's cores and scratch disk at a time."""
        return 1 if self.remote else self.workers

    def colmap_threads(self, labeling: LabelSettings) -> int | None:
        """Share this machine's threads (default: its cores) between concurrent units, as
        `ghost label --workers` does; a remote cluster's workers take `threads` per unit, or
        their own cores."""
        if self.remote:
            return labeling.threads
        return unit_threads(labeling.threads, self.units_per_machine)
