"""Executors for scale-out (DESIGN §9): dagster-dask's Dask executor, made safe for this graph.

`run_safe_dask_executor` is dagster-dask's own executor, same config and worker
function, with two fixes found here (dagster-dask 0.29.27, distributed 2026.11):

1. It hands the `DagsterRun` to `Client.submit`, and distributed >= 2024.12 walks every tuple argument
   looking for futures. A run of a *dynamic* partition carries a `KeyRangesPartitionsSubset`, a dagster
   `@record` that forbids iteration, so every submit fails ("Iteration is not allowed on `@record`
   KeyRangesPartitionsSubset"). The run now reaches Dask wrapped; it unpickles on the worker as itself.
2. It names Dask tasks "<job>.<step>", so two runs of the same job on one cluster share task keys:
   Dask hands the second run the first run's futures and the second partition is silently never
   computed (its run still "succeeds"). The task names now carry the run id.
"""

from __future__ import annotations

import dagster as dg
from dagster._core.execution.context.system import PlanOrchestrationContext
from dagster_dask import dask_executor
from dagster_dask.executor import DaskExecutor


def _same(value):
    return value


class _OpaqueToDask:
    """Holds a value Dask must not traverse; pickles as the bare value."""

    def __init__(self, value):
        self.value = value

    def __reduce__(self):
        return _same, (self.value,)


class _RunSafeContext(PlanOrchestrationContext):
    """The orchestration context, except that the run reaches Dask wrapped and task names are per run."""

    def __init__(self, inner: PlanOrchestrationContext):   # no super().__init__: everything is delegated
        self._inner = inner

    def __getattr__(self, name):
        return getattr(self._inner, name)

    @property
    def dagster_run(self):
        return _OpaqueToDask(self._inner.dagster_run)

    @property
    def job_name(self) -> str:
        # DaskExecutor uses it only to name tasks ("<job_name>.<step>") and, for clusters it starts, the cluster
        return f"{self._inner.job_name}-{self._inner.run_id}"


class RunSafeDaskExecutor(DaskExecutor):
    def execute(self, plan_context, execution_plan):
        return super().execute(_RunSafeContext(plan_context), execution_plan)


def _create_executor(init_context) -> RunSafeDaskExecutor:
    plain = dask_executor.executor_creation_fn(init_context)
    return RunSafeDaskExecutor(plain.cluster_type, plain.cluster_configuration)


run_safe_dask_executor = dg.ExecutorDefinition(
    name="dask", config_schema=dask_executor.config_schema, requirements=dg.multiple_process_executor_requirements(),
    executor_creation_fn=_create_executor,
    description="dagster-dask's executor, safe for dynamic partitions and for concurrent runs of one job.")
