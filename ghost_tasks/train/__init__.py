"""Path-proposal training and inference (paper: Trajectory as Segmentation, Pre-training, Finetuning).

Public entry points: `train(TrainConfig) -> TrainResult` and
`predict_probabilities(checkpoint, images, device)`. Importing this package does not import torch.
"""

from ghost_tasks.train.config import TrainConfig, TrainResult
from ghost_tasks.train.loop import train
from ghost_tasks.train.loss import LossConfig, asymmetric_loss, soft_iou
from ghost_tasks.train.model import ARCHITECTURES, ModelConfig, build_model
from ghost_tasks.train.predict import predict_path, predict_probabilities

__all__ = [
    "ARCHITECTURES",
    "LossConfig",
    "ModelConfig",
    "TrainConfig",
    "TrainResult",
    "asymmetric_loss",
    "build_model",
    "predict_path",
    "predict_probabilities",
    "soft_iou",
    "train",
]
