"""Where designs are evaluated: the runner protocol (protocol.Runner), in this process or
in local worker processes (local), on a Dask cluster (cluster)."""
from __future__ import annotations

from pathlib import Path

from cosim_opt.execution.local import ProcessRunner, SerialRunner
from cosim_opt.execution.protocol import Runner
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study import Study

def make_runner(study: Study, fmu: str | Path, *, workers: int, dask: str | None = None,
                timeout_s: float = 60.0, evaluator: Evaluator | None = None) -> Runner:
    """workers 0: in this process (with `evaluator`, if given); N: N local processes;
    dask: that scheduler's cluster."""
    if dask:
        from cosim_opt.execution.cluster import DaskRunner  # distributed is an optional dependency
        return DaskRunner(study, fmu, dask, timeout_s=timeout_s)
    if workers <= 0:
        return SerialRunner(study, fmu, evaluator)
    return ProcessRunner(study, fmu, workers, timeout_s=timeout_s)
