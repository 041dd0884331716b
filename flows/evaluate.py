"""The `evaluate` flow: Soft IoU on OpenLaneV2 (ghost_tasks.evaluate.evaluate) as one task.

The parameter is EvalConfig itself: a predictions folder or a checkpoint, and the dataset root.
"""

from __future__ import annotations


from prefect import flow, task
from prefect.artifacts import create_markdown_artifact, create_table_artifact
from prefect.cache_policies import NO_CACHE

from flows.train import GPU_TAG
from ghost_tasks.evaluate import EvalConfig, EvalResult

HEADLINE = ("soft_iou", "soft_iou_multilane", "frames", "frames_multilane", "skipped", "missing_predictions")


@task(name="evaluate-predictions", tags=[GPU_TAG], cache_policy=NO_CACHE)
def evaluate_predictions(config: EvalConfig) -> EvalResult:
    from ghost_tasks.evaluate import evaluate as run_evaluation

    return run_evaluation(config)


@flow(name="evaluate")
def evaluate(config: EvalConfig) -> dict:
    """Score and publish the headline numbers; the full report stays in `report_dir`."""
    result = evaluate_predictions(config)
    headline = {key: result.summary.get(key) for key in HEADLINE}
    create_table_artifact([headline], key="ghost-evaluation", description=f"OpenLaneV2 at {config.openlanev2_root}")
    if result.report_path is not None:
        create_markdown_artifact(
            f"# ghost evaluation\n\nSoft IoU {headline['soft_iou']}, multi-lane {headline['soft_iou_multilane']}.\n\n"
            f"Report with best and worst frames: `{result.report_path}`",
            key="ghost-evaluation-report",
        )
    return headline | {"json_path": str(result.json_path) if result.json_path else None,
                       "report_path": str(result.report_path) if result.report_path else None}
