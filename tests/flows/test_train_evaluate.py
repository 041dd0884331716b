"""The train and evaluate flows take their config as JSON, as a deployment passes it."""

from __future__ import annotations

import cv2
import numpy as np

from tests.evaluate.conftest import FRAME_COUNT, timestamp, write_split


def test_train_flow_from_a_json_config(tmp_path):
    import torch

    from flows.train import train
    from ghost_tasks.train.synthetic import write_synthetic_store

    torch.set_num_threads(1)
    store = write_synthetic_store(str(tmp_path / "store"), {"clip-a": 4, "clip-b": 4}, (320, 160), "test-v1")
    result = train({"store": store, "run_dir": str(tmp_path / "run"), "model": {"pretrained": False}, "size": [256, 128],
                    "batch_size": 2, "epochs": 1, "max_steps": 1, "device": "cpu"})
    assert result["epochs_done"] == 1 and result["label_version"] == "test-v1"
    assert (tmp_path / "run" / "best.pt").is_file()


def test_evaluate_flow_scores_a_predictions_folder(tmp_path):
    from flows.evaluate import evaluate

    root = write_split(tmp_path / "OpenLane-V2").root
    predictions = tmp_path / "predictions"
    predictions.mkdir()
    for index in range(FRAME_COUNT):
        cv2.imwrite(str(predictions / f"{timestamp(index)}.png"), np.full((90, 160), 255, np.uint8))
    result = evaluate({"openlanev2_root": str(root), "predictions_dir": str(predictions), "report_dir": str(tmp_path / "report")})
    assert 0.0 <= result["soft_iou"] <= 1.0 and result["frames"] > 0
    assert result["report_path"].endswith(".md")
