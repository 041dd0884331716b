"""Path-proposal networks: smp UNet-ResNet34 (the paper's) and SegFormer, one logit channel.

Encoders start from ImageNet weights found on this machine, never downloaded: an explicit
file, else the Hugging Face cache entry smp itself would download (`smp-hub/<encoder>.imagenet`
at smp's pinned revision, then any cached revision), else for ResNet34 torchvision's file in
the torch hub cache. With none, one warning and a random init, so offline runs still work.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ghost_tasks.errors import InputError

if TYPE_CHECKING:
    import torch

logger = logging.getLogger(__name__)

_WARNED: set[str] = set()  # encoders whose missing weights were already reported


@dataclass(frozen=True)
class ModelConfig:
    arch: str = "unet-resnet34"  # paper, Trajectory as Segmentation: UNet, ResNet34 encoder
    segformer_encoder: str = (
        "mit_b2"  # paper names SegFormer without a size; B2 ~ UNet-R34 size (24.7M vs 24.4M params)
    )
    pretrained: bool = True  # paper: encoder initialised with ImageNet weights
    encoder_weights: str | None = None  # a local weights file; None: look in the HF / torch hub caches


@dataclass(frozen=True)
class Architecture:
    """One network `--arch` can name: how smp builds it and what input it takes."""

    smp_arch: str  # `arch` of smp.create_model
    encoder: Callable[[ModelConfig], str]  # the smp encoder name for a config
    size_multiple: int  # input sides must divide by this (the encoder's total stride)
    about: str  # where it comes from, for --help and the docs


# One entry per architecture: the CLI's --arch choices and the config check read this.
ARCHITECTURES: dict[str, Architecture] = {
    "unet-resnet34": Architecture(
        "unet", lambda config: "resnet34", 32, "paper, Trajectory as Segmentation: UNet, ResNet34 encoder"
    ),
    "segformer": Architecture(
        "segformer",
        lambda config: config.segformer_encoder,
        32,
        "paper's alternative; encoder ModelConfig.segformer_encoder (mit_b2)",
    ),
}


def architecture(config: ModelConfig) -> Architecture:
    """The registry entry for `config.arch`; an unknown name is a one-line InputError."""
    try:
        return ARCHITECTURES[config.arch]
    except KeyError:
        raise InputError(
            f"unknown architecture {config.arch!r}; choose one of {', '.join(ARCHITECTURES)}"
        ) from None


def encoder_name(config: ModelConfig) -> str:
    return architecture(config).encoder(config)


def build_model(config: ModelConfig) -> torch.nn.Module:
    """The network for `config.arch`, its encoder loaded with ImageNet weights when asked and found."""
    import segmentation_models_pytorch as smp

    name = encoder_name(config)
    model = smp.create_model(
        architecture(config).smp_arch, encoder_name=name, encoder_weights=None, classes=1, activation=None
    )
    if config.pretrained:
        path = find_encoder_weights(name, config.encoder_weights)
        if path is None:
            if name not in _WARNED:
                _WARNED.add(name)
                logger.warning(
                    "no ImageNet weights for %s on this machine (file, HF cache or torch hub cache);"
                    " starting from random init (pass --no-pretrained to silence)",
                    name,
                )
        else:
            load_encoder_weights(model.encoder, path)
            logger.info("encoder %s initialised from %s", name, path)
    return model


def find_encoder_weights(name: str, explicit: str | None = None) -> Path | None:
    """The first local ImageNet weights file for smp encoder `name`, or None; never downloads."""
    if explicit is not None:
        path = Path(explicit).expanduser()
        if not path.is_file():
            raise InputError(f"encoder weights file {explicit} does not exist")
        return path
    return _hf_cached(name) or _torch_hub_cached(name)


def _hf_cached(name: str) -> Path | None:
    from huggingface_hub import hf_hub_download
    from segmentation_models_pytorch.encoders import encoders

    settings = encoders.get(name, {}).get("pretrained_settings", {}).get("imagenet")
    if settings is None:
        return None
    # Read the cache location now, not at huggingface_hub's import, so HF_HOME set later counts.
    cache_dir = os.environ.get("HF_HUB_CACHE") or (
        os.path.join(os.environ["HF_HOME"], "hub") if os.environ.get("HF_HOME") else None
    )
    for revision in (settings.get("revision"), None):
        try:
            return Path(
                hf_hub_download(
                    settings["repo_id"],
                    filename="model.safetensors",
                    revision=revision,
                    cache_dir=cache_dir,
                    local_files_only=True,
                )
            )
        except Exception:
            continue
    return None


def _torch_hub_cached(name: str) -> Path | None:
    """torchvision's ResNet34 download (resnet34-<hash>.pth) shares smp's key names."""
    if name != "resnet34":
        return None
    import torch

    found = sorted((Path(torch.hub.get_dir()) / "checkpoints").glob("resnet34-*.pth"))
    return found[0] if found else None


def load_encoder_weights(encoder: torch.nn.Module, path: Path) -> None:
    """Load a classifier or encoder state dict into `encoder`; a file that does not fit is an InputError."""
    import torch

    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(path), device="cpu")
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise InputError(f"cannot read encoder weights {path}: {error}") from error
    for key in ("state_dict", "model"):
        if isinstance(state, dict) and isinstance(state.get(key), dict):
            state = state[key]
    if not isinstance(state, dict):
        raise InputError(f"encoder weights {path} hold no state dict")
    if state and all(k.startswith("encoder.") for k in state):
        state = {k.removeprefix("encoder."): v for k, v in state.items()}
    # ImageNet classifiers carry a head the segmentation encoder drops.
    own = encoder.state_dict()
    state = {k: v for k, v in state.items() if k in own or not k.startswith(("fc.", "head."))}
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        raise InputError(
            f"encoder weights {path} do not fit: {len(missing)} missing (e.g. {missing[:2]}),"
            f" {len(unexpected)} unexpected (e.g. {unexpected[:2]})"
        )
    try:
        encoder.load_state_dict(state)
    except RuntimeError as error:
        raise InputError(f"encoder weights {path} do not fit: {str(error).splitlines()[0]}") from error
