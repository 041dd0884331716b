"""Architectures and offline ImageNet weights: from a file or a cache this test writes, never downloaded."""

from __future__ import annotations

import logging
from dataclasses import replace

import pytest
import torch

from ghost_tasks.errors import InputError
from ghost_tasks.train import model as model_module
from ghost_tasks.train.model import ModelConfig, build_model, find_encoder_weights

RESNET34 = ModelConfig(arch="unet-resnet34")  # the paper's: ImageNet weights from the caches only


@pytest.fixture
def empty_caches(tmp_path, monkeypatch):
    """Point the HF and torch hub caches at empty folders; tests fill them as needed."""
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hf"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setattr(model_module, "_WARNED", set())
    return tmp_path


def random_resnet34_classifier() -> dict[str, torch.Tensor]:
    """A torchvision-layout ResNet34 ImageNet state dict (with its fc head), random values."""
    import torchvision

    torch.manual_seed(123)
    return torchvision.models.resnet34(weights=None).state_dict()


def assert_encoder_holds(model: torch.nn.Module, state: dict[str, torch.Tensor]) -> None:
    own = model.encoder.state_dict()
    for key in ("conv1.weight", "layer4.2.conv2.weight", "bn1.running_var"):
        torch.testing.assert_close(own[key], state[key])


def test_unet_loads_torchvision_file_from_torch_hub_cache(empty_caches):
    state = random_resnet34_classifier()
    folder = empty_caches / "torch" / "hub" / "checkpoints"
    folder.mkdir(parents=True)
    torch.save(state, folder / "resnet34-b627a593.pth")
    model = build_model(RESNET34)
    assert_encoder_holds(model, state)


def test_unet_loads_smp_hub_entry_from_hf_cache(empty_caches):
    from safetensors.torch import save_file
    from segmentation_models_pytorch.encoders import encoders

    settings = encoders["resnet34"]["pretrained_settings"]["imagenet"]
    state = {k: v for k, v in random_resnet34_classifier().items() if not k.startswith("fc.")}
    repo = empty_caches / "hf" / ("models--" + settings["repo_id"].replace("/", "--"))
    snapshot = repo / "snapshots" / settings["revision"]
    snapshot.mkdir(parents=True)
    save_file(state, str(snapshot / "model.safetensors"))
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text(settings["revision"])
    assert find_encoder_weights("resnet34") == snapshot / "model.safetensors"
    assert_encoder_holds(build_model(RESNET34), state)


def test_explicit_weights_file_wins_and_bad_files_are_input_errors(empty_caches):
    state = random_resnet34_classifier()
    path = empty_caches / "r34.pth"
    torch.save({"state_dict": state}, path)
    assert_encoder_holds(build_model(replace(RESNET34, encoder_weights=str(path))), state)

    with pytest.raises(InputError, match="does not exist"):
        build_model(replace(RESNET34, encoder_weights=str(empty_caches / "missing.pth")))
    wrong = empty_caches / "wrong.pth"
    torch.save({"conv1.weight": torch.zeros(1)}, wrong)
    with pytest.raises(InputError, match="do not fit"):
        build_model(replace(RESNET34, encoder_weights=str(wrong)))


def test_no_weights_warns_once_and_uses_random_init(empty_caches, caplog):
    with caplog.at_level(logging.WARNING, logger="ghost_tasks.train.model"):
        build_model(RESNET34)
        build_model(RESNET34)
    warnings = [r for r in caplog.records if "random init" in r.getMessage()]
    assert len(warnings) == 1
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="ghost_tasks.train.model"):
        model_module._WARNED.clear()
        build_model(replace(RESNET34, pretrained=False))
    assert not caplog.records


def test_segformer_outputs_one_logit_channel_at_input_size(empty_caches):
    model = build_model(ModelConfig(arch="segformer", pretrained=False)).eval()
    with torch.inference_mode():
        out = model(torch.randn(1, 3, 128, 256))
    assert out.shape == (1, 1, 128, 256)
    assert torch.isfinite(out).all()


def test_unknown_arch_is_input_error():
    with pytest.raises(InputError, match="unknown architecture"):
        build_model(ModelConfig(arch="vgg"))


def test_an_architecture_is_one_registry_entry(empty_caches, monkeypatch):
    from ghost_cli import build_parser
    from ghost_tasks.train import TrainConfig
    from ghost_tasks.train.loop import _check_config
    from ghost_tasks.train.model import ARCHITECTURES, Architecture

    monkeypatch.setitem(
        ARCHITECTURES, "unet-resnet18", Architecture("unet", lambda config: "resnet18", 32, "test")
    )
    args = build_parser().parse_args(
        ["train", "--store", "memory://s", "--run-dir", "r", "--arch", "unet-resnet18"]
    )
    assert args.arch == "unet-resnet18"
    config = ModelConfig(arch="unet-resnet18", pretrained=False)
    _check_config(TrainConfig(store="memory://s", run_dir="r", model=config))
    model = build_model(config)
    assert type(model).__name__ == "Unet" and model.encoder.layer1[0].conv1.in_channels == 64
    assert sum(p.numel() for p in model.parameters()) < 15e6  # ResNet18, not the default ResNet34
