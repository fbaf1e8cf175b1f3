"""The Dask runner: evaluate on an existing dask.distributed cluster.

Imported only for `--dask` (distributed is an optional dependency: cosim-opt[dask]).

Each Dask worker simulates in a child process of its own, a local worker (local.ProcessRunner)
that it supervises as a local run does: a design that takes longer than the study's timeout_s
has its child killed and replaced and is stored as a timeout; the rest of its batch goes on. Dask
itself cannot stop a running task, and restarting the whole Dask worker would lose its batch's
finished designs with it.
"""
from __future__ import annotations

import hashlib
import json
import multiprocessing
import shutil
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from cosim_opt.errors import CosimOptError
from cosim_opt.fmi.models import loop_info_for
from cosim_opt.fmi.scratch import process_folder
from cosim_opt.problem.records import Evaluation
from cosim_opt.execution.local import ProcessRunner, from_wire, to_wire
from cosim_opt.execution.termination import raise_if_interrupted
from cosim_opt.execution.protocol import DesignResponses, Job, OnResponses, OnResult, Settle, lost_result
from cosim_opt.problem.study import Study

try:
    from distributed import Client, KilledWorker, wait
    from distributed import TimeoutError as DaskTimeout
    from distributed.diagnostics.plugin import WorkerPlugin
except ImportError:
    raise CosimOptError("--dask needs the 'distributed' package: pip install 'cosim-opt[dask]'") from None


# Per Dask worker process: the FMU files installed by the plugin (sha256 -> path), and the one-child
# runners that simulate, keyed by everything their answer depends on (FMU sha256, the study's
# problem) and their timeout.
_dask_fmus: dict[str, Path] = {}
_dask_runners: dict[tuple[str, str, float], ProcessRunner] = {}
_dask_lock = threading.Lock()  # one simulating child per worker process: its threads take turns


def problem_key(study: Study) -> str:
    """A digest of what a study's answers depend on (not where or how it runs)."""
    text = json.dumps(study.problem().to_dict(), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


class FmuPlugin(WorkerPlugin):
    """A Dask worker plugin that writes the FMU into every worker's temporary folder: the
    workers there when the run starts, those that join later and those a nanny restarts
    (the scheduler installs registered plugins on every worker that registers)."""

    idempotent = True

    def __init__(self, data: bytes, sha256: str, filename: str) -> None:
        """filename: the file's own name, which the failures of its designs name, and whose
        suffix tells an FMU (.fmu) from a system (.ssp)."""
        self.data, self.sha256, self.filename = data, sha256, filename
        self.name = f"cosim-opt-fmu-{sha256[:16]}"

    def setup(self, worker: object = None) -> None:
        # in this process's unpacking folder: removed at exit, or by the next process if this one is killed
        path = process_folder() / self.sha256 / self.filename
        if not path.exists():
            path.parent.mkdir(exist_ok=True)
            partial = path.with_name(".partial")
            partial.write_bytes(self.data)
            partial.replace(path)
        _dask_fmus[self.sha256] = path

    def teardown(self, worker: object = None) -> None:
        path = _dask_fmus.pop(self.sha256, None)
        for key in [k for k in _dask_runners if k[0] == self.sha256]:
            _dask_runners.pop(key).close()
        if path is not None:
            shutil.rmtree(path.parent, ignore_errors=True)


def _dask_evaluate(job: Job, batch: list[tuple[int, np.ndarray]], study: Study, sha256: str, key: str,
                   timeout_s: float) -> list[tuple[int, Any]]:
    with _dask_lock:
        runner = _dask_runners.get((sha256, key, timeout_s))
        if runner is None:
            path = _dask_fmus.get(sha256)
            if path is None:
                raise CosimOptError(f"the FMU {sha256[:12]}... is not installed on this Dask worker")
            # a nanny starts its worker as a daemonic process, which multiprocessing forbids to have
            # children; this one's child is daemonic and ends with it, however it ends (local._worker_main)
            multiprocessing.current_process().daemon = False
            runner = _dask_runners[(sha256, key, timeout_s)] = ProcessRunner(study, path, 1, timeout_s=timeout_s)
        answers: dict[int, Evaluation | DesignResponses | None] = {}
        run = runner.responses if job == "responses" else runner.evaluate  # the Dask runner does not stream
        try:
            run(np.array([x for _, x in batch]), lambda row, answer: answers.__setitem__(batch[row][0], answer))
        except BaseException:
            _dask_runners.pop((sha256, key, timeout_s)).close()  # a child that cannot start: none kept
            raise
        return [(index, to_wire(answer)) for index, answer in answers.items()]  # half the head node's unpickling


class DaskRunner:
    """Evaluate on an existing dask.distributed cluster (no shared file system needed).

    The FMU reaches every worker through a worker plugin, so no worker holds data that
    others need: any worker may die at any moment. A batch lost with its worker is
    submitted again; a batch that kills workers repeatedly is split, and a design that
    does so on its own is stored as failed. A design that takes longer than `timeout_s` is
    stopped on its worker and stored as a timeout. A cluster without any worker for
    `no_worker_timeout_s` ends the run (resumable once workers are back).
    """

    name = "dask"

    def __init__(self, study: Study, fmu: str | Path, address: str, *, timeout_s: float = 60.0,
                 batch_size: int | None = None, start_timeout_s: float = 30.0,
                 no_worker_timeout_s: float = 300.0) -> None:
        if Path(fmu).suffix.lower() == ".ssd":
            raise CosimOptError(f"{fmu}: a Dask cluster gets the model as one file; pack the .ssd with its FMUs "
                                "into an .ssp archive (SystemStructure.ssd at its root, the FMUs under resources/)")
        data = Path(fmu).read_bytes()
        self.study, self.address = study, address
        self.sha256, self.key = hashlib.sha256(data).hexdigest(), problem_key(study)
        self.timeout_s, self.batch_size, self.no_worker_timeout_s = timeout_s, batch_size, no_worker_timeout_s
        try:
            self.client = Client(address, timeout="20s")
        except Exception as e:
            raise CosimOptError(f"cannot reach the Dask scheduler at {address}: {e}") from None
        try:
            self.client.wait_for_workers(1, timeout=start_timeout_s)
        except Exception:
            self.client.close()
            raise CosimOptError(f"the Dask scheduler at {address} has no worker (waited {start_timeout_s:g} s): "
                                f"start some with 'dask worker {address} --nthreads 1'") from None
        self.client.register_plugin(FmuPlugin(data, self.sha256, Path(fmu).name))
        # each worker builds (or not) its own compiled loop: this machine's view, said as such
        self.loop_info: dict[str, Any] = {**loop_info_for(fmu, study.simulation.master), "loop": "chosen on each Dask worker",
                                          "reason": None}

    @property
    def live_workers(self) -> int:
        try:
            return len(self.client.scheduler_info()["workers"])
        except Exception:
            return 0

    def _submit(self, job: Job, batch: list[tuple[int, np.ndarray]]) -> Any:
        return self.client.submit(_dask_evaluate, job, batch, self.study, self.sha256, self.key, self.timeout_s,
                                  pure=False)

    def evaluate(self, X: np.ndarray, on_result: OnResult, settle: Settle | None = None) -> None:
        self._run("evaluate", X, on_result, settle)

    def responses(self, X: np.ndarray, on_result: OnResponses) -> None:
        self._run("responses", X, on_result)

    def _run(self, job: Job, X: np.ndarray, on_result: Callable[[int, Any], None],
             settle: Settle | None = None) -> None:
        X = np.asarray(X, dtype=float)
        workers = max(1, self.live_workers)
        # fewer, larger tasks than locally: each one costs a scheduler round trip
        size = self.batch_size or max(1, -(-len(X) // (2 * workers)))
        batches = [[(i, X[i]) for i in range(s, min(s + size, len(X)))] for s in range(0, len(X), size)]
        pending = {self._submit(job, b): b for b in batches}
        without_workers_since = None
        while pending:
            raise_if_interrupted()
            done = {f for f in pending if f.done()}  # arrived while the last were handed on: no wait
            if not done:
                if settle is not None:
                    settle()  # about to block: what was handed on is committed
                try:
                    done, _ = wait(list(pending), timeout=2.0, return_when="FIRST_COMPLETED")
                except (DaskTimeout, TimeoutError):
                    done = set()
            if not done:
                if self.live_workers:
                    without_workers_since = None
                elif without_workers_since is None:
                    without_workers_since = time.monotonic()
                elif time.monotonic() - without_workers_since > self.no_worker_timeout_s:
                    for f in pending:
                        f.cancel()
                    raise CosimOptError(f"the Dask cluster at {self.address} has had no worker for "
                                        f"{self.no_worker_timeout_s:g} s; what was simulated is stored: start "
                                        "workers, then resume the run")
                continue
            for future in done:
                batch = pending.pop(future)
                if future.status == "finished":
                    for index, answer in future.result():
                        on_result(index, from_wire(answer))
                    continue
                error = future.exception() if future.status == "error" else None
                if error is not None and not isinstance(error, KilledWorker):
                    raise CosimOptError(f"a Dask task failed: {type(error).__name__}: {error}")
                if error is not None and len(batch) == 1:  # it killed workers on its own
                    index, x = batch[0]
                    on_result(index, lost_result(job, self.study, x, "failed",
                                                 f"the Dask workers died simulating it ({error})", 0.0, "dask"))
                    continue
                # lost with its worker (cancelled) or a suspect batch: again, split if suspect
                parts = [batch] if error is None else [[item] for item in batch]
                pending.update({self._submit(job, p): p for p in parts})

    def close(self) -> None:
        try:
            self.client.unregister_worker_plugin(f"cosim-opt-fmu-{self.sha256[:16]}")
        except Exception:
            pass  # workers that are gone need no teardown
        self.client.close()
