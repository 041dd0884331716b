"""The labeling settings a user may change, declared once.

`ghost label`'s flags, `ghost flow dataset|relabel`'s flags and the flows' Prefect parameters
are all generated from `LABEL_SETTINGS`; `label_config` is the one place that turns their
values into a `LabelConfig` and says, in one line, what is wrong with them. Defaults are not
written here: each is read from its config dataclass field (ghost_tasks.config), where the
paper section or measurement behind it is cited. The label version stays
`LabelConfig.label_version`, a hash of the resulting config.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

from ghost_tasks.config import (
    CAMERA_MODEL_CHOICES,
    MAPPERS,
    SFM_DEVICES,
    LabelConfig,
    format_size,
    parse_size,
)
from ghost_tasks.errors import GhostError
from storage.names import IMAGE_FORMATS

# Work units labeled side by side on one machine (`ghost label --workers`, the flows'
# `workers`), each with its share of the cores. One unit keeps two COLMAP threads busy only
# part of the time, so two units at one thread each (extracting at once, matching and mapping in
# turn) labeled a 1200-frame 720p clip 11 % faster than one at two, at 18 % more peak memory
# (benchmarks/label_scaling.py; docs/labeling.md, "Units side by side").
UNIT_WORKERS = 2


WORKERS_HELP = "work units labeled side by side, sharing the threads"


def check_workers(workers: int) -> int:
    """The one rule for `ghost label --workers` and the flows' `execution.workers`."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise GhostError(f"workers must be an int of at least 1, got {workers!r}")
    return workers


def unit_threads(threads: int | None, workers: int) -> int:
    """COLMAP threads for each of `workers` units run at once: their share of `threads`
    (default: this machine's cores), at least one."""
    return max(1, (threads or os.cpu_count() or 1) // max(1, workers))


def _parse_intrinsics(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(value) for value in text.split(","))
    except ValueError:
        raise GhostError(f"--intrinsics must be comma-separated numbers, got {text!r}") from None


def _format_intrinsics(params: tuple[float, ...]) -> str:
    return ",".join(f"{value:g}" for value in params)


@dataclass(frozen=True)
class LabelSetting:
    """One user-facing labeling setting: flag `--<name>`, flow parameter `<name>`."""

    name: str
    target: str  # where the value lands: "<LabelConfig field>.<field of that config>"
    type: type  # the value as a user writes it (flag, JSON)
    help: str
    choices: tuple[str, ...] | None = None
    to_config: Callable[[Any], Any] | None = None  # user value -> config value; None: as is
    from_config: Callable[[Any], Any] | None = None  # config value -> user value; None: as is

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def config_field(self) -> dataclasses.Field:
        section, name = self.target.split(".")
        section_type = LabelConfig.__dataclass_fields__[section].default_factory
        return section_type.__dataclass_fields__[name]

    @property
    def default(self) -> Any:
        """The config field's default in user form; None where the config computes it per machine."""
        value = self.config_field.default
        if value is dataclasses.MISSING:  # a default_factory (e.g. all cores) is the machine's
            return None
        return self.from_config(value) if self.from_config and value is not None else value


LABEL_SETTINGS: tuple[LabelSetting, ...] = (
    LabelSetting(
        "size",
        "frames.size",
        str,
        "WxH box to fit frames in, or 'native'",
        to_config=parse_size,
        from_config=format_size,
    ),
    LabelSetting("fps", "frames.fps", float, "sampling rate in frames per second (paper: 10)"),
    LabelSetting(
        "source_fps", "frames.source_fps", float, "frame rate of image folders (they carry no timing)"
    ),
    LabelSetting(
        "unit_frames",
        "frames.unit_frames",
        int,
        "frames each SfM work unit labels (docs/labeling.md, 'Work units')",
    ),
    LabelSetting(
        "frame_format",
        "frames.image_format",
        str,
        "how the store keeps frames (docs/store.md)",
        choices=IMAGE_FORMATS,
    ),
    LabelSetting("mapper", "sfm.mapper", str, "COLMAP mapper; global = GLOMAP", choices=MAPPERS),
    LabelSetting(
        "camera_model",
        "sfm.camera_model",
        str,
        "COLMAP camera model; auto picks SIMPLE_RADIAL or SIMPLE_RADIAL_FISHEYE per video",
        choices=CAMERA_MODEL_CHOICES,
    ),
    LabelSetting(
        "intrinsics",
        "sfm.intrinsics",
        str,
        "known camera params in COLMAP order at the labeled frame size, e.g. fx,fy,cx,cy "
        "(with --size native: the camera's own K); kept fixed",
        to_config=_parse_intrinsics,
        from_config=_format_intrinsics,
    ),
    LabelSetting("device", "sfm.device", str, "SfM device (cuda needs pycolmap-cuda12)", choices=SFM_DEVICES),
    LabelSetting(
        "threads",
        "sfm.num_threads",
        int,
        "SIFT extraction threads (default: all cores), shared by the work units labeled side by "
        "side (ghost label --workers; the flows' execution.workers); matching and mapping run on one, "
        "the count at which COLMAP is repeatable",
    ),
)
SETTINGS_BY_NAME = {setting.name: setting for setting in LABEL_SETTINGS}


def label_config(values: Mapping[str, Any] | None = None) -> LabelConfig:
    """The LabelConfig for user values by setting name (missing or None: the default)."""
    values = dict(values or {})
    unknown = sorted(set(values) - set(SETTINGS_BY_NAME))
    if unknown:
        raise GhostError(
            f"unknown labeling setting(s) {', '.join(unknown)}; known: {', '.join(SETTINGS_BY_NAME)}"
        )
    user = {
        setting.name: _checked(
            setting, setting.default if values.get(setting.name) is None else values[setting.name]
        )
        for setting in LABEL_SETTINGS
    }
    config = LabelConfig()
    _check_together(user, config)
    changes: dict[str, dict[str, Any]] = {}
    for setting in LABEL_SETTINGS:
        value = user[setting.name]
        if value is None:
            continue
        section, name = setting.target.split(".")
        changes.setdefault(section, {})[name] = setting.to_config(value) if setting.to_config else value
    # Units overlap by at least the mask horizon, so their last owned frames keep their future.
    horizon_frames = int(round(config.masks.horizon_seconds * user["fps"]))
    changes["frames"]["unit_overlap"] = max(config.frames.unit_overlap, horizon_frames)
    chosen = replace(
        config,
        **{section: replace(getattr(config, section), **fields) for section, fields in changes.items()},
    )
    chosen.sfm.check()
    return chosen


def _checked(setting: LabelSetting, value: Any) -> Any:
    """`value` as the setting's type (an int is a fine float), or a one-line GhostError."""
    if value is None:
        return None
    if setting.type is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, setting.type) or isinstance(value, bool):
        raise GhostError(f"{setting.flag} must be a {setting.type.__name__}, got {value!r}")
    if setting.choices is not None and value not in setting.choices:
        raise GhostError(f"{setting.flag} must be one of {', '.join(setting.choices)}, got {value!r}")
    return value


def _check_together(user: dict[str, Any], config: LabelConfig) -> None:
    """Rules between settings, and ranges argparse and the flow parameters do not check."""
    if user["fps"] <= 0 or user["source_fps"] <= 0:
        raise GhostError("--fps and --source-fps must be positive")
    # Shorter units would map more overlap than they label; the horizon is 5 s at the user's fps.
    horizon_frames = int(round(config.masks.horizon_seconds * user["fps"]))
    if user["unit_frames"] < horizon_frames:
        raise GhostError(
            f"--unit-frames must be at least {horizon_frames} (the mask horizon: "
            f"{config.masks.horizon_seconds:g} s at {user['fps']:g} fps)"
        )
    if user["threads"] is not None and user["threads"] < 1:
        raise GhostError(f"--threads must be at least 1, got {user['threads']}")
