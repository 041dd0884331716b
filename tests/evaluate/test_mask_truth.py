"""`ghost evaluate --truth`: Soft IoU against truth masks (analytic cases), the baselines, a real model."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from ghost_cli import main
from ghost_tasks.errors import GhostError, InputError
from ghost_tasks.evaluate import MaskEvalConfig, evaluate_masks
from ghost_tasks.evaluate.metrics import soft_iou
from tests.evaluate.conftest import TRUTH_SIZE, left_half_mask, write_truth

FULL = np.full((TRUTH_SIZE[1], TRUTH_SIZE[0]), 255, np.uint8)
HALF_INTENSITY = 128  # the 8-bit value nearest p = 0.5: the PNG holds 128/255
HALF = float(np.float32(HALF_INTENSITY) / np.float32(255))  # as metrics.probabilities_from_png reads it


def analytic_case(tmp_path: Path) -> tuple[Path, Path]:
    """Truth a, b (left half) and c (full); predictions: a identical, b disjoint, c half intensity."""
    truth = tmp_path / "truth"
    write_truth(truth / "clip", {"000001": left_half_mask(), "000002": left_half_mask(), "000003": FULL})
    predictions = tmp_path / "pred" / "clip"
    predictions.mkdir(parents=True)
    cv2.imwrite(str(predictions / "000001.png"), left_half_mask())
    cv2.imwrite(str(predictions / "000002.png"), 255 - left_half_mask())
    cv2.imwrite(str(predictions / "000003.png"), np.full_like(FULL, HALF_INTENSITY))
    return truth, tmp_path / "pred"


def test_identical_disjoint_and_half_intensity(straight_store, tmp_path):
    truth, predictions = analytic_case(tmp_path)
    result = evaluate_masks(MaskEvalConfig(truth, straight_store, predictions_dir=predictions))
    scores = {score.frame: score.soft_iou for score in result.per_frame}
    assert scores == {"000001": 1.0, "000002": 0.0, "000003": pytest.approx(HALF, abs=1e-12)}
    assert result.soft_iou == pytest.approx((1.0 + 0.0 + HALF) / 3, abs=1e-12)
    assert result.frames == 3 and result.missing_predictions == 0 and result.frames_empty_ground_truth == 0
    # The store's mean mask is 1 on the left half and 0.5 on the right (tests/evaluate/conftest.py):
    # against a left-half truth min/max = 0.5 / 0.75, against a full truth 0.75 / 1.
    mean_mask = {score.frame: score.baselines["mean_mask"] for score in result.per_frame}
    assert mean_mask == {
        "000001": pytest.approx(2 / 3),
        "000002": pytest.approx(2 / 3),
        "000003": pytest.approx(0.75),
    }
    assert result.baselines["mean_mask"]["soft_iou"] == pytest.approx((2 / 3 + 2 / 3 + 0.75) / 3)
    assert (
        result.baselines["mean_mask"]["frames"] == 3 and result.baselines["mean_mask"]["masks_averaged"] == 10
    )


def test_cli_writes_the_openlanev2_keys_plus_baselines(straight_store, tmp_path, capsys):
    truth, predictions = analytic_case(tmp_path)
    (predictions / "clip" / "000003.png").unlink()  # counted as missing, not scored
    (truth / "clip" / "frames.csv").write_text(
        "frame_index,timestamp_s,status,reason,camera_height,model_id\n"
        "1,0.1,ok,,1.5,0\n2,0.2,ok,,1.5,0\n3,0.3,ok,,1.5,0\n"
        "4,0.4,stationary,,,\n5,0.5,null,no mask,,\n6,0.6,null,x,,\n"
    )
    out = tmp_path / "metrics.json"
    argv = [
        "evaluate",
        "--truth",
        str(truth),
        "--predictions",
        str(predictions),
        "--store",
        straight_store,
        "--json",
        str(out),
    ]
    assert main(argv) == 0
    metrics = json.loads(out.read_text())
    openlanev2_keys = {
        "soft_iou",
        "soft_iou_multilane",
        "frames",
        "frames_multilane",
        "skipped",
        "skipped_by_reason",
        "missing_predictions",
        "missing_prediction_timestamps",
        "frames_empty_ground_truth",
        "both_empty_score",
        "multilane_min_lanes",
        "split",
        "source",
        "ground_truth_config",
    }
    assert openlanev2_keys <= set(metrics) and set(metrics["baselines"]) == {"mean_mask", "straight_ribbon"}
    assert metrics["soft_iou"] == pytest.approx(0.5) and metrics["frames"] == 2
    assert metrics["missing_predictions"] == 1 and metrics["missing_prediction_timestamps"] == ["clip/000003"]
    assert metrics["skipped"] == 3 and metrics["skipped_by_reason"] == {"stationary": 1, "null": 2}
    assert metrics["per_video"] == {"clip": {"soft_iou": pytest.approx(0.5), "frames": 2}}
    assert metrics["baselines"]["mean_mask"]["frames"] == 2  # the baselines are scored on the model's frames
    headline = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert headline["soft_iou"] == pytest.approx(0.5) and headline["baselines"]["mean_mask"] == pytest.approx(
        2 / 3
    )


def test_one_video_folder_is_truth_too(straight_store, tmp_path):
    truth = write_truth(tmp_path / "clip", {"000001": FULL})
    predictions = tmp_path / "pred"
    predictions.mkdir()
    cv2.imwrite(str(predictions / "000001.png"), FULL)
    result = evaluate_masks(MaskEvalConfig(truth, straight_store, predictions_dir=predictions))
    assert result.soft_iou == 1.0 and result.frames == 1


def test_bad_inputs_are_one_line_errors(straight_store, tmp_path, capsys):
    truth, predictions = analytic_case(tmp_path)
    cv2.imwrite(str(predictions / "clip" / "000001.png"), np.zeros((45, 80), np.uint8))
    (tmp_path / "empty").mkdir()
    cases = [
        (["--truth", str(truth), "--predictions", str(predictions)], "--store"),
        (["--truth", str(truth), "--predictions", str(predictions), "--store", straight_store], "80x45"),
        (
            [
                "--truth",
                str(tmp_path / "empty"),
                "--predictions",
                str(predictions),
                "--store",
                straight_store,
            ],
            "masks/",
        ),
        (
            [
                "--truth",
                str(truth),
                "--predictions",
                str(predictions),
                "--store",
                straight_store,
                "--size",
                "80x45",
            ],
            "--size",
        ),
        (
            ["--truth", str(truth), "--predictions", str(predictions), "--store", str(tmp_path / "no-store")],
            "label version",
        ),
        (
            ["--truth", str(truth), "--checkpoint", str(tmp_path / "none.pt"), "--store", straight_store],
            "frames",
        ),
        (
            ["--openlanev2", str(tmp_path), "--predictions", str(predictions), "--store", straight_store],
            "--store",
        ),
    ]
    for argv, needle in cases:
        assert main(["evaluate", *argv]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("ghost: error:") and "\n" not in err and needle in err, (argv, err)
    with pytest.raises(SystemExit) as exit_info:  # argparse: the two truths exclude each other
        main(
            [
                "evaluate",
                "--truth",
                str(truth),
                "--openlanev2",
                str(tmp_path),
                "--predictions",
                str(predictions),
            ]
        )
    assert exit_info.value.code == 2 and "not allowed with" in capsys.readouterr().err
    with pytest.raises(GhostError, match="exactly one"):
        MaskEvalConfig(truth, straight_store)


def test_checkpoint_end_to_end_on_an_exported_store(tiny_checkpoint, tmp_path, capsys):
    """A real model on `ghost export --frames` of its own store: the score is the model's, frame by frame."""
    from ghost_tasks.train import predict_probabilities

    checkpoint, store = tiny_checkpoint
    truth = tmp_path / "truth"
    assert main(["export", "--store", store, "--out", str(truth), "--frames"]) == 0
    frames = sorted(truth.glob("*/frames/*.png"))
    assert len(frames) == 8 and len(list(truth.glob("*/masks/*.png"))) == 8
    out = tmp_path / "metrics.json"
    argv = [
        "evaluate",
        "--truth",
        str(truth),
        "--checkpoint",
        str(checkpoint),
        "--store",
        store,
        "--device",
        "cpu",
        "--json",
        str(out),
    ]
    assert main(argv) == 0
    metrics = json.loads(out.read_text())
    images = [cv2.imread(str(path))[..., ::-1].copy() for path in frames]
    probabilities = predict_probabilities(checkpoint, images, device="cpu")
    expected = [
        soft_iou(cv2.imread(str(path.parent.parent / "masks" / path.name), cv2.IMREAD_GRAYSCALE) > 0, prob)
        for path, prob in zip(frames, probabilities)
    ]
    assert metrics["frames"] == 8 and metrics["soft_iou"] == pytest.approx(float(np.mean(expected)), abs=1e-6)
    assert metrics["source"] == str(checkpoint)
    # The model is not any of the priors: its score differs from each.
    assert metrics["baselines"]["mean_mask"]["soft_iou"] != pytest.approx(metrics["soft_iou"], abs=1e-4)
    ribbon = metrics["baselines"]["straight_ribbon"]
    assert ribbon["soft_iou"] is None and "no readable SfM model" in ribbon["reason"]  # the store has no SfM


def test_checkpoint_without_frame_images_counts_them_missing(tiny_checkpoint, tmp_path):
    checkpoint, store = tiny_checkpoint
    truth = tmp_path / "truth"
    main(["export", "--store", store, "--out", str(truth), "--frames"])
    removed = min(truth.glob("*/frames/*.png"))
    removed.unlink()
    result = evaluate_masks(MaskEvalConfig(truth, store, checkpoint=checkpoint, device="cpu"))
    assert result.frames == 7 and result.summary["missing_prediction_timestamps"] == [
        f"{removed.parent.parent.name}/{removed.stem}"
    ]
    with pytest.raises(InputError, match="not found"):
        evaluate_masks(MaskEvalConfig(tmp_path / "nope", store, checkpoint=checkpoint))
