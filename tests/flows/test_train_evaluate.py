"""The train and evaluate flows take their config as JSON, as a deployment passes it."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from ghost_tasks.errors import GhostError
from tests.evaluate.conftest import FRAME_COUNT, timestamp, write_split


def test_train_flow_from_a_json_config(tmp_path):
    import torch

    from flows.train import train
    from ghost_tasks.train.synthetic import write_synthetic_store

    torch.set_num_threads(1)
    store = write_synthetic_store(str(tmp_path / "store"), {"clip-a": 4, "clip-b": 4}, (320, 160), "test-v1")
    result = train(
        {
            "store": store,
            "run_dir": str(tmp_path / "run"),
            "model": {"pretrained": False},
            "size": [256, 128],
            "batch_size": 2,
            "epochs": 1,
            "max_steps": 1,
            "device": "cpu",
        }
    )
    assert result["epochs_done"] == 1 and result["label_version"] == "test-v1"
    assert (tmp_path / "run" / "best.pt").is_file()


def test_evaluate_flow_scores_a_predictions_folder(tmp_path):
    from flows.evaluate import evaluate
    from ghost_tasks.evaluate import GroundTruthExportConfig, export_ground_truth

    root = write_split(tmp_path / "OpenLane-V2").root
    predictions = tmp_path / "predictions"
    predictions.mkdir()
    for index in range(FRAME_COUNT):
        cv2.imwrite(str(predictions / f"{timestamp(index)}.png"), np.full((90, 160), 255, np.uint8))
    result = evaluate(
        {
            "openlanev2_root": str(root),
            "predictions_dir": str(predictions),
            "report_dir": str(tmp_path / "report"),
        }
    )
    # An all-ones prediction scores |G| / |image| per frame (sum min = |G|, sum max = every pixel).
    gt_dir = tmp_path / "gt"
    export_ground_truth(GroundTruthExportConfig(root, gt_dir, size=(160, 90)))
    truths = [cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) > 0 for path in sorted(gt_dir.glob("*.png"))]
    assert result["frames"] == len(truths) == 11
    assert result["soft_iou"] == pytest.approx(float(np.mean([truth.mean() for truth in truths])), abs=1e-12)
    assert 0.0 < result["soft_iou"] < 0.5  # the fixture's lanes cover a minority of the image
    assert result["report_path"].endswith(".md")


def test_evaluate_flow_truth_parameter_scores_against_masks(tmp_path):
    from flows.evaluate import evaluate
    from ghost_cli import main as ghost
    from tests.evaluate.conftest import left_half_mask, write_straight_store, write_truth

    store = write_straight_store(str(tmp_path / "store"), tmp_path / "colmap")
    truth = write_truth(tmp_path / "truth" / "clip", {"000001": left_half_mask()}).parent
    predictions = tmp_path / "pred" / "clip"
    predictions.mkdir(parents=True)
    cv2.imwrite(str(predictions / "000001.png"), np.full_like(left_half_mask(), 255))
    config = {
        "truth_dir": str(truth),
        "store": store,
        "predictions_dir": str(tmp_path / "pred"),
        "json_path": str(tmp_path / "m.json"),
    }
    result = evaluate(truth=config)
    assert result["soft_iou"] == pytest.approx(0.5) and result["frames"] == 1  # half the image is the path
    assert result["baselines"]["mean_mask"] == pytest.approx(2 / 3)  # the store's mean: 1 left, 0.5 right
    assert result["json_path"] == str(tmp_path / "m.json")
    with pytest.raises(GhostError, match="exactly one"):
        evaluate()
    # `ghost flow evaluate JSON` sends a config naming truth_dir to the `truth` parameter.
    (tmp_path / "m.json").unlink()
    assert ghost(["flow", "evaluate", json.dumps(config)]) == 0
    assert json.loads((tmp_path / "m.json").read_text())["soft_iou"] == pytest.approx(0.5)
