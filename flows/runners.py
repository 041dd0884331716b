"""Task runners: threads on one machine, or an existing Dask / Ray cluster (local one if no address).

Cluster runners are imported only when asked for, so a missing extra is a one-line error.
"""

from __future__ import annotations

from prefect.settings import get_current_settings
from prefect.task_runners import ThreadPoolTaskRunner

from flows.settings import Execution
from ghost_tasks.errors import GhostError


def _require_api_server(runner: str) -> None:
    """Cluster workers are other processes: with no API URL each would start its own
    ephemeral server on the same SQLite file ("database is locked"), so refuse early."""
    if not get_current_settings().api.url:
        raise GhostError(
            f"runner {runner!r} needs a Prefect server: run `make serve` and "
            "export PREFECT_API_URL=http://127.0.0.1:4200/api (see docs/orchestration.md)"
        )


def build_task_runner(execution: Execution):
    """The task runner `execution` asks for."""
    if execution.runner == "threads":
        return ThreadPoolTaskRunner(max_workers=execution.workers)
    _require_api_server(execution.runner)
    if execution.runner == "dask":
        try:
            from prefect_dask import DaskTaskRunner
        except ImportError:
            raise GhostError("runner 'dask' needs prefect-dask: pip install -e '.[dask]'") from None
        if execution.address:
            return DaskTaskRunner(address=execution.address)
        # One thread per worker process: COLMAP parallelises inside a unit already.
        return DaskTaskRunner(
            cluster_class="distributed.LocalCluster",
            cluster_kwargs={"n_workers": execution.workers, "threads_per_worker": 1, "processes": True},
        )
    if execution.runner == "ray":
        try:
            from prefect_ray import RayTaskRunner
        except ImportError:
            raise GhostError("runner 'ray' needs prefect-ray: pip install -e '.[ray]'") from None
        if execution.address:
            return RayTaskRunner(address=execution.address)
        return RayTaskRunner(init_kwargs={"num_cpus": execution.workers})
    raise GhostError(f"unknown runner {execution.runner!r}; choose threads, dask or ray")
