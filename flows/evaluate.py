"""The `evaluate` flow: Soft IoU on OpenLaneV2 (`config`) or against truth masks (`truth`), one task.

The parameters are the configs themselves: EvalConfig (OpenLaneV2 root, predictions or a
checkpoint) or MaskEvalConfig (truth folder, training store for the baselines, predictions or
a checkpoint); exactly one is given.
"""

from __future__ import annotations

from prefect import flow, task
from prefect.artifacts import create_markdown_artifact, create_table_artifact
from prefect.cache_policies import NO_CACHE

from flows.settings import known_keys
from flows.train import GPU_TAG
from ghost_tasks.errors import GhostError
from ghost_tasks.evaluate import EvalConfig, EvalResult, MaskEvalConfig, MaskEvalResult, headline

EvalParameters = known_keys(EvalConfig)
MaskEvalParameters = known_keys(MaskEvalConfig)


@task(name="evaluate-predictions", tags=[GPU_TAG], cache_policy=NO_CACHE)
def evaluate_predictions(config: EvalConfig) -> EvalResult:
    from ghost_tasks.evaluate import evaluate as run_evaluation

    return run_evaluation(config)


@task(name="evaluate-against-masks", tags=[GPU_TAG], cache_policy=NO_CACHE)
def evaluate_against_masks(config: MaskEvalConfig) -> MaskEvalResult:
    from ghost_tasks.evaluate import evaluate_masks

    return evaluate_masks(config)


@flow(name="evaluate")
def evaluate(config: EvalParameters | None = None, truth: MaskEvalParameters | None = None) -> dict:
    """Score and publish the headline numbers; the full report stays in `report_dir` / `json_path`."""
    if (config is None) == (truth is None):
        raise GhostError(
            "the evaluate flow takes exactly one of `config` (OpenLaneV2) or `truth` (truth masks)"
        )
    if truth is not None:
        return _publish_mask_evaluation(truth, evaluate_against_masks(truth))
    result = evaluate_predictions(config)
    figures = headline(result.summary)
    create_table_artifact(
        [figures], key="ghost-evaluation", description=f"OpenLaneV2 at {config.openlanev2_root}"
    )
    if result.report_path is not None:
        create_markdown_artifact(
            f"# ghost evaluation\n\nSoft IoU {figures['soft_iou']}, multi-lane "
            f"{figures['soft_iou_multilane']}.\n\n"
            f"Report with best and worst frames: `{result.report_path}`",
            key="ghost-evaluation-report",
        )
    return figures | {
        "json_path": str(result.json_path) if result.json_path else None,
        "report_path": str(result.report_path) if result.report_path else None,
    }


def _publish_mask_evaluation(config: MaskEvalConfig, result: MaskEvalResult) -> dict:
    """One table row for the model and one per baseline, so the UI shows the comparison."""
    rows = [{"source": "model", "soft_iou": result.soft_iou, "frames": result.frames}]
    rows += [
        {"source": name, "soft_iou": values["soft_iou"], "frames": values["frames"]}
        for name, values in result.baselines.items()
    ]
    create_table_artifact(rows, key="ghost-evaluation", description=f"truth masks at {config.truth_dir}")
    figures = headline(result.summary)
    return figures | {
        "baselines": {name: values["soft_iou"] for name, values in result.baselines.items()},
        "json_path": str(result.json_path) if result.json_path else None,
        "report_path": None,
    }
