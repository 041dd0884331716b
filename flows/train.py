"""The `train` flow: ghost_tasks.train.train on a store's labels, as one task (tag "gpu").

The parameter is TrainConfig itself (a dataclass of plain fields), so the UI form and
prefect.yaml take the same fields as `ghost train`. No retries: a rerun with
`resume: true` continues from RUN_DIR/last.pt instead of starting over.
"""

from __future__ import annotations

import dataclasses

from prefect import flow, task
from prefect.artifacts import create_markdown_artifact, create_table_artifact
from prefect.cache_policies import NO_CACHE

from flows.settings import known_keys
from ghost_tasks.train.config import TrainConfig, TrainResult
from storage.names import resolve_store_uri

GPU_TAG = "gpu"  # `prefect concurrency-limit create gpu 1` per GPU worker
TrainParameters = known_keys(TrainConfig)


@task(name="train-model", tags=[GPU_TAG], cache_policy=NO_CACHE)
def train_model(config: TrainConfig) -> TrainResult:
    from ghost_tasks.train import train as run_training

    return run_training(config)


@flow(name="train")
def train(config: TrainParameters) -> dict:
    """Train (or finetune with `init`, or continue with `resume`) and show where the checkpoints are."""
    result = train_model(dataclasses.replace(config, store=resolve_store_uri(config.store)))
    metrics = {key: value for key, value in result.metrics.items() if isinstance(value, int | float | str)}
    create_table_artifact(
        [{"metric": key, "value": value} for key, value in metrics.items()],
        key="ghost-train-metrics",
        description=f"last epoch of {result.run_dir}",
    )
    create_markdown_artifact(
        "\n".join(
            [
                "# ghost training run",
                "",
                f"- label version `{result.label_version}`, {result.epochs_done} epoch(s)",
                f"- best checkpoint `{result.best_checkpoint}`",
                f"- last checkpoint `{result.last_checkpoint}`",
                f"- metrics per epoch: `{result.run_dir}/metrics.jsonl`",
            ]
        ),
        key="ghost-train-report",
    )
    return {
        "run_dir": result.run_dir,
        "best_checkpoint": result.best_checkpoint,
        "last_checkpoint": result.last_checkpoint,
        "epochs_done": result.epochs_done,
        "label_version": result.label_version,
        "metrics": metrics,
    }
