"""Batch at scale: millions of points and ensembles of floats, as tasks run in this process or
on dask.distributed (``engine``); points in and out as Parquet or CSV (``points``); the plan
that groups points by snapshot and tile (``run``); what a task does (``tasks``); the ensemble
(``ensemble``). dask is imported only when a cluster is asked for."""

from typing import TYPE_CHECKING

from ..lazy import lazy_names

if TYPE_CHECKING:
    from .engine import Engine, Progress
    from .ensemble import run_ensemble, starts
    from .points import Points, read_points, write_results
    from .run import DEFAULT_TASK_POINTS, BatchResult, plan, run_batch

__all__ = ["DEFAULT_TASK_POINTS", "BatchResult", "Engine", "Points", "Progress", "plan",
           "read_points", "run_batch", "run_ensemble", "starts", "write_results"]

# Each name imported from its module when first used (ocean_current_core.lazy).
__getattr__, __dir__ = lazy_names(__name__, {
    "Engine": ".engine",
    "Progress": ".engine",
    "run_ensemble": ".ensemble",
    "starts": ".ensemble",
    "Points": ".points",
    "read_points": ".points",
    "write_results": ".points",
    "DEFAULT_TASK_POINTS": ".run",
    "BatchResult": ".run",
    "plan": ".run",
    "run_batch": ".run",
})
