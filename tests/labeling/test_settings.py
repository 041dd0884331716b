"""One declaration of the labeling settings: config defaults, `ghost label` flags, flow parameters."""

from __future__ import annotations

import dataclasses

import pytest

from ghost_cli import build_parser, main
from ghost_tasks.config import FramesConfig, LabelConfig, SfmConfig
from ghost_tasks.errors import GhostError
from ghost_tasks.settings import LABEL_SETTINGS, SETTINGS_BY_NAME, label_config


def test_defaults_are_the_config_dataclasses_own():
    assert label_config() == LabelConfig()
    assert label_config().label_version == LabelConfig().label_version
    assert SETTINGS_BY_NAME["unit_frames"].default == FramesConfig.unit_frames
    assert SETTINGS_BY_NAME["size"].default == "x".join(map(str, FramesConfig.size))
    assert SETTINGS_BY_NAME["threads"].default is None  # all cores: the config's default_factory decides


def test_each_setting_lands_where_it_says():
    changed = {
        "size": "native",
        "fps": 5.0,
        "source_fps": 30.0,
        "unit_frames": 200,
        "frame_format": "png",
        "mapper": "global",
        "camera_model": "PINHOLE",
        "intrinsics": "500,500,320,180",
        "device": "cpu",
        "threads": 3,
    }
    assert set(changed) == set(SETTINGS_BY_NAME)
    config = label_config(changed)
    for setting in LABEL_SETTINGS:
        section, field = setting.target.split(".")
        value = getattr(getattr(config, section), field)
        expected = setting.to_config(changed[setting.name]) if setting.to_config else changed[setting.name]
        assert value == expected, setting.name
    assert config.frames.unit_overlap == FramesConfig.unit_overlap  # 5 s at 5 fps is 25 < 50
    assert label_config({"fps": 20}).frames.unit_overlap == 100  # the mask horizon at 20 fps


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"fps": 0}, "--fps and --source-fps must be positive"),
        ({"unit_frames": 10}, "--unit-frames must be at least 50"),
        (
            {"unit_frames": 60, "fps": 20},
            r"--unit-frames must be at least 100 \(the mask horizon: 5 s at 20 fps\)",
        ),
        ({"mapper": "fancy"}, "--mapper must be one of incremental, global"),
        ({"fps": "fast"}, "--fps must be a float"),
        ({"threads": 0}, "--threads must be at least 1"),
        ({"intrinsics": "1,2,3,4"}, "--intrinsics needs --camera-model"),
        ({"intrinsics": "1,2,x", "camera_model": "PINHOLE"}, "comma-separated numbers"),
        ({"intrinsics": "1,2,3", "camera_model": "PINHOLE"}, "takes 4 parameters"),
        ({"size": "12x"}, "size must be WxH"),
        ({"colour": "red"}, "unknown labeling setting"),
    ],
)
def test_bad_values_are_one_line_user_errors(values, message):
    """Each is what a user typed; the message names the flag and the rule."""
    with pytest.raises(GhostError, match=message) as error:
        label_config(values)
    assert "\n" not in str(error.value)


def test_the_horizon_rule_reads_the_users_fps():
    assert label_config({"fps": 5, "unit_frames": 30}).frames.unit_frames == 30  # 5 s at 5 fps: 25


@pytest.mark.parametrize(
    "command", [["label", "in.mp4"], ["flow", "dataset"], ["flow", "relabel", "--inbox", "x"]]
)
def test_label_flags_are_generated_from_the_declaration(command):
    parser = build_parser()
    args = parser.parse_args(command)
    assert {setting.name: getattr(args, setting.name) for setting in LABEL_SETTINGS} == {
        setting.name: setting.default for setting in LABEL_SETTINGS
    }
    subcommand = parser._subparsers._group_actions[0].choices[command[0]]
    if command[0] == "flow":
        subcommand = subcommand._subparsers._group_actions[0].choices[command[1]]
    actions = {action.dest: action for action in subcommand._actions}
    for setting in LABEL_SETTINGS:
        action = actions[setting.name]
        assert action.option_strings == [setting.flag]
        assert action.type is setting.type and action.choices == setting.choices
        assert action.help.startswith(setting.help)
    other = {"unit_frames": "100", "frame_format": "png", "camera_model": "PINHOLE"}
    flags = [part for name, value in other.items() for part in (SETTINGS_BY_NAME[name].flag, value)]
    args = parser.parse_args([*command, *flags])
    assert (args.unit_frames, args.frame_format, args.camera_model) == (100, "png", "PINHOLE")


def test_flow_parameters_are_generated_from_the_declaration():
    from prefect.utilities.callables import parameter_schema

    from flows.dataset import dataset
    from flows.relabel import relabel
    from flows.settings import LabelSettings

    assert LabelSettings().to_config() == LabelConfig()
    assert LabelSettings(size="native", fps=5).to_config() == label_config({"size": "native", "fps": 5})
    for flow in (dataset, relabel):
        schema = parameter_schema(flow.fn).model_dump()
        properties = schema["definitions"]["LabelSettings"]["properties"]
        assert list(properties) == [setting.name for setting in LABEL_SETTINGS]
        for setting in LABEL_SETTINGS:
            assert properties[setting.name]["description"] == setting.help
            assert properties[setting.name]["default"] == setting.default
            if setting.choices:
                assert properties[setting.name]["enum"] == list(setting.choices)
    with pytest.raises(ValueError):  # pydantic refuses what the flags' choices refuse
        LabelSettings(mapper="fancy")


def test_a_bad_setting_on_the_command_line_is_one_line(capsys, tmp_path):
    assert main(["label", "in.mp4", "--store", str(tmp_path / "s"), "--threads", "0"]) == 2
    err = capsys.readouterr().err
    assert err == "ghost: error: --threads must be at least 1, got 0\n"


def test_the_version_ignores_settings_that_do_not_change_labels():
    base = label_config()
    assert label_config({"threads": 1, "device": "cpu"}).label_version == base.label_version
    assert label_config({"mapper": "global"}).label_version != base.label_version
    assert {field.name for field in dataclasses.fields(SfmConfig)} >= {"num_threads", "device"}
