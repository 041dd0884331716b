"""`ghost eval-gt` and `ghost evaluate` end to end on the fixture, plus the Python entry point."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from ghost_cli import main
from ghost_tasks.errors import InputError
from ghost_tasks.evaluate import EvalConfig, GroundTruthConfig, evaluate
from ghost_tasks.evaluate.openlanev2 import read_frame
from tests.evaluate.conftest import LANE_IDS, SEGMENT, SPLIT, frame_json, timestamp

USABLE = [timestamp(index) for index in range(11)]
MULTILANE = USABLE[:7]  # ego on A: the junction (3 successors) is within the 50 m budget


def _eval_gt(openlane, out: Path, *extra: str) -> dict:
    assert main(["eval-gt", "--openlanev2", str(openlane.root), "--out", str(out), *extra]) == 0
    return json.loads((out / "index.json").read_text())


def test_eval_gt_writes_masks_and_index(openlane, tmp_path):
    index = _eval_gt(openlane, tmp_path / "gt")
    assert sorted(p.stem for p in (tmp_path / "gt").glob("*.png")) == USABLE
    assert index["frames"] == 11 and index["skipped"] == 10 and index["frames_multilane"] == 7
    lanes = {row["timestamp"]: row["lanes"] for row in index["frame_list"]}
    assert [lanes[t] for t in USABLE] == [4, 4, 4, 5, 5, 5, 5, 2, 2, 2, 2]
    assert all(str(LANE_IDS["O"]) not in row["lane_ids"].split() for row in index["frame_list"])
    assert all(row["budget_m"] == pytest.approx(50.0) for row in index["frame_list"])
    mask = cv2.imread(str(tmp_path / "gt" / f"{USABLE[0]}.png"), cv2.IMREAD_UNCHANGED)
    assert mask.shape == (900, 1600) and set(np.unique(mask)) == {0, 255}
    with (tmp_path / "gt" / "index.csv").open() as handle:
        assert [row["timestamp"] for row in csv.DictReader(handle)] == USABLE


def test_eval_gt_size_rescales(openlane, tmp_path):
    _eval_gt(openlane, tmp_path / "gt", "--size", "800x450")
    assert cv2.imread(str(tmp_path / "gt" / f"{USABLE[0]}.png"), cv2.IMREAD_UNCHANGED).shape == (450, 800)


def test_evaluate_predictions_end_to_end(openlane, tmp_path, capsys):
    _eval_gt(openlane, tmp_path / "gt")
    predictions = tmp_path / "pred"
    predictions.mkdir()
    for stamp in USABLE[1:-1]:  # exact copies: score 1
        (predictions / f"{stamp}.png").write_bytes((tmp_path / "gt" / f"{stamp}.png").read_bytes())
    cv2.imwrite(str(predictions / f"{USABLE[0]}.png"), np.zeros((900, 1600), np.uint8))  # score 0
    # USABLE[-1] has no prediction: counted, not scored.
    out_json, report_dir = tmp_path / "metrics.json", tmp_path / "report"
    argv = [
        "evaluate",
        "--openlanev2",
        str(openlane.root),
        "--predictions",
        str(predictions),
        "--json",
        str(out_json),
        "--report",
        str(report_dir),
    ]
    assert main(argv) == 0
    metrics = json.loads(out_json.read_text())
    assert metrics["frames"] == 10 and metrics["skipped"] == 10 and metrics["missing_predictions"] == 1
    assert metrics["missing_prediction_timestamps"] == [USABLE[-1]]
    assert metrics["soft_iou"] == pytest.approx(9 / 10)
    assert metrics["frames_multilane"] == 7
    assert metrics["soft_iou_multilane"] == pytest.approx(6 / 7)
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["soft_iou"] == pytest.approx(0.9)
    overlays = sorted(p.name for p in report_dir.glob("*.png"))
    assert len(overlays) == 6 and f"worst_1_{USABLE[0]}.png" in overlays
    report_text = (report_dir / "report.md").read_text()
    assert "0.9000" in report_text and f"worst_1_{USABLE[0]}.png" in report_text
    worst = cv2.imread(str(report_dir / f"worst_1_{USABLE[0]}.png"))
    assert worst[..., 1].max() > worst[..., 2].max()  # green ground truth, no red prediction


def test_multilane_subset_is_null_when_empty(openlane, tmp_path):
    _eval_gt(openlane, tmp_path / "gt")
    result = evaluate(
        EvalConfig(
            openlane.root,
            predictions_dir=tmp_path / "gt",
            ground_truth=GroundTruthConfig(multilane_min_lanes=10),
        )
    )
    assert result.soft_iou == pytest.approx(1.0) and result.frames == 11
    assert result.soft_iou_multilane is None and result.frames_multilane == 0
    assert result.json_path is None and result.overlay_paths == ()


def test_evaluate_checkpoint_runs_the_model_on_the_images(openlane_with_images, tmp_path, monkeypatch):
    seen: list[tuple[str, str, tuple]] = []

    def fake_predict(checkpoint_path, images, device):
        for image in images:  # lazily, like the real one
            seen.append((str(checkpoint_path), device, image.shape))
            yield np.full(image.shape[:2], 0.5, np.float32)

    monkeypatch.setattr("ghost_tasks.train.predict.predict_probabilities", fake_predict)
    result = evaluate(
        EvalConfig(
            openlane_with_images.root,
            checkpoint=tmp_path / "best.pt",
            device="cpu",
            report_dir=tmp_path / "report",
            json_path=tmp_path / "m.json",
        )
    )
    assert len(seen) == 11 and seen[0] == (str(tmp_path / "best.pt"), "cpu", (450, 800, 3))
    # Ground truth follows the model's output size (800x450 photos): compare with eval-gt --size.
    _eval_gt(openlane_with_images, tmp_path / "gt_half", "--size", "800x450")
    assert [s.timestamp for s in result.per_frame] == USABLE
    for score in result.per_frame:
        truth = cv2.imread(str(tmp_path / "gt_half" / f"{score.timestamp}.png"), cv2.IMREAD_UNCHANGED) > 0
        expected = 0.5 * truth.sum() / (truth.sum() + 0.5 * (~truth).sum())
        assert score.soft_iou == pytest.approx(expected, rel=1e-6)
    assert json.loads((tmp_path / "m.json").read_text())["frames"] == 11
    assert len(result.overlay_paths) == 6 and all(p.exists() for p in result.overlay_paths)


def test_corrupt_and_missing_inputs_are_one_line_errors(openlane, tmp_path, capsys):
    openlane.info_path(3).write_text("{ not json")
    assert main(["eval-gt", "--openlanev2", str(openlane.root), "--out", str(tmp_path / "gt")]) == 2
    message = capsys.readouterr().err.strip()
    assert message.startswith("ghost: error:") and timestamp(3) in message and "\n" not in message
    with pytest.raises(InputError, match="no such split"):
        evaluate(
            EvalConfig(openlane.root, predictions_dir=tmp_path, ground_truth=GroundTruthConfig(split="test"))
        )
    data = json.loads(openlane.info_path(4).read_text())
    del data["sensor"]["CAM_FRONT"]["extrinsic"]
    openlane.info_path(4).write_text(json.dumps(data))
    with pytest.raises(InputError, match="missing key 'extrinsic'"):
        read_frame(openlane.info_path(4), SPLIT, SEGMENT)


def test_prediction_of_the_wrong_size_is_refused_with_size(openlane, tmp_path):
    _eval_gt(openlane, tmp_path / "gt")
    with pytest.raises(InputError, match="--size 800x450"):
        evaluate(EvalConfig(openlane.root, predictions_dir=tmp_path / "gt", size=(800, 450)))


def test_split_list_keeps_other_subsets_out(openlane, tmp_path, capsys):
    """Subset A segments share the root; the subset B split list decides which frames count."""
    other = openlane.root / SPLIT / "10000" / "info"
    other.mkdir(parents=True)
    subset_a = frame_json(0)
    subset_a["sensor"] = {"ring_front_center": subset_a["sensor"]["CAM_FRONT"]}
    (other / "315970276749927222.json").write_text(json.dumps(subset_a))
    assert main(["eval-gt", "--openlanev2", str(openlane.root), "--out", str(tmp_path / "a")]) == 2
    assert "no camera 'CAM_FRONT' (has ring_front_center)" in capsys.readouterr().err
    listing = {SPLIT: {SEGMENT: [f"{stamp}.json" for stamp in USABLE[:3]]}}
    (openlane.root / "data_dict_subset_B.json").write_text(json.dumps(listing))
    index = _eval_gt(openlane, tmp_path / "b")
    assert index["frames"] == 0 and index["skipped"] == 3  # three listed frames, no 5 s future among them
    listing[SPLIT][SEGMENT].append("1.json")
    (tmp_path / "list.json").write_text(json.dumps(listing))
    with pytest.raises(InputError, match="file not found"):
        evaluate(EvalConfig(openlane.root, predictions_dir=tmp_path, data_dict=tmp_path / "list.json"))
