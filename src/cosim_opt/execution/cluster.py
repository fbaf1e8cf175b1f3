"""The Dask runner: evaluate on an existing dask.distributed cluster.

Imported only for `--dask` (distributed is an optional dependency: cosim-opt[dask]).

Each Dask worker simulates in a child process of its own, a local worker (local.ProcessRunner)
that it supervises as a local run does: a design that takes longer than the study's timeout_s
has its child killed and replaced and is stored as a timeout; the rest of its batch goes on. Dask
itself cannot stop a running task, and restarting the whole Dask worker would lose its batch's
finished designs with it.

A Dask task evaluates a chunk of designs and its results come back together (chunk_size): on
many workers and fast FMUs the head node would otherwise spend its time on the round trip of a
task per design. The runner streams (protocol.Streaming) as local workers do, so an asynchronous
algorithm proposes a design the moment a worker frees.
"""
from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import pickle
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
from cosim_opt.execution.chunks import chunk_size, pack, per_task, unpack
from cosim_opt.execution.local import STREAM_DEPTH, ProcessRunner
from cosim_opt.execution.termination import raise_if_interrupted
from cosim_opt.execution.protocol import DesignResponses, Job, OnResponses, OnResult, Propose, Settle, lost_result
from cosim_opt.problem.study import Study

try:
    from distributed import Client, KilledWorker, as_completed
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


Chunk = list[tuple[int, np.ndarray]]  # (index, design) for the designs of one Dask task
Answer = Evaluation | DesignResponses | None

WORKERS_EVERY_S = 1.0  # how often the runner asks the scheduler how many workers it has
MAX_STREAM_CHUNK = 16  # designs a streamed task holds at most: an asynchronous algorithm's proposals stay fresh


def _dask_evaluate(job: Job, index: np.ndarray, X: np.ndarray, study: bytes, sha256: str, key: str,
                   timeout_s: float) -> tuple[Any, ...]:
    """A Dask task: a chunk's designs (X's rows, the run's `index` for each) through this worker's
    simulating child, the answers packed together (chunks.pack). `study` pickled once by the head
    node, unpickled here only for a new child."""
    with _dask_lock:
        runner = _dask_runners.get((sha256, key, timeout_s))
        if runner is None:
            path = _dask_fmus.get(sha256)
            if path is None:
                raise CosimOptError(f"the FMU {sha256[:12]}... is not installed on this Dask worker")
            # a nanny starts its worker as a daemonic process, which multiprocessing forbids to have
            # children; this one's child is daemonic and ends with it, however it ends (local._worker_main)
            multiprocessing.current_process().daemon = False
            runner = _dask_runners[(sha256, key, timeout_s)] = ProcessRunner(pickle.loads(study), path, 1,
                                                                             timeout_s=timeout_s)
        answers: dict[int, Answer] = {}
        try:
            _run_on(runner, job, X, lambda row, answer: answers.__setitem__(int(index[row]), answer))
        except BaseException:
            _dask_runners.pop((sha256, key, timeout_s)).close()  # a child that cannot start: none kept
            raise
        return pack(list(answers.items()))


def _run_on(runner: ProcessRunner, job: Job, X: np.ndarray, on_answer: Callable[[int, Any], None]) -> None:
    if job == "evaluate":
        runner.evaluate(X, on_answer)
    elif job == "responses":
        runner.responses(X, on_answer)
    else:  # each evaluation with its responses: the child's stream, given the chunk's designs in turn
        rest = [X]

        def propose(room: int) -> np.ndarray:
            given, rest[0] = rest[0][:room], rest[0][room:]
            return given

        runner.stream(propose, on_answer, keep_responses=True)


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
        self._study = pickle.dumps(study)  # once, not with every task
        self._seconds: float | None = None  # a design's simulation, as the workers report it (chunk_size)
        self._workers_seen, self._workers_at = 0, -math.inf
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

    def _workers(self) -> int:
        """live_workers, asked of the scheduler at most every WORKERS_EVERY_S (a round trip each time)."""
        now = time.monotonic()
        if now - self._workers_at >= WORKERS_EVERY_S:
            self._workers_seen, self._workers_at = self.live_workers, now
        return self._workers_seen

    def _submit(self, job: Job, chunks: list[Chunk]) -> list[Any]:
        """A task per chunk, submitted together (one message to the scheduler)."""
        if not chunks:
            return []
        # arrays, not lists of pairs: Dask walks a task's arguments looking for its own objects
        indices = [np.array([i for i, _ in c], dtype=np.int64) for c in chunks]
        designs = [np.array([x for _, x in c]) for c in chunks]
        n = len(chunks)
        return self.client.map(_dask_evaluate, [job] * n, indices, designs, [self._study] * n, [self.sha256] * n,
                               [self.key] * n, [self.timeout_s] * n, pure=False)

    def _chunks(self, items: Chunk, streamed: bool = False) -> list[Chunk]:
        if self.batch_size:
            size = self.batch_size
        elif streamed:  # room for whole tasks only is asked for: this many designs make one
            size = self._stream_chunk()
        else:
            size = chunk_size(len(items), self._workers(), self._seconds)
        return [items[s:s + size] for s in range(0, len(items), size)]

    def _stream_chunk(self) -> int:
        """Designs a streamed task holds: a task's worth of the designs' reported cost, fresh enough."""
        return self.batch_size or min(per_task(self._seconds), MAX_STREAM_CHUNK)

    def _timed(self, answers: list[tuple[int, Answer]]) -> None:
        """The cost of a design as the workers report it, for the next chunks' size."""
        seconds = [a.seconds for _, a in answers if isinstance(a, Evaluation) and a.ok]
        if seconds:
            mean = sum(seconds) / len(seconds)
            self._seconds = mean if self._seconds is None else 0.8 * self._seconds + 0.2 * mean

    def evaluate(self, X: np.ndarray, on_result: OnResult, settle: Settle | None = None) -> None:
        self._run("evaluate", X, on_result, settle)

    def responses(self, X: np.ndarray, on_result: OnResponses) -> None:
        self._run("responses", X, on_result)

    def stream(self, propose: Propose, on_result: OnResult, keep_responses: bool = False,
               settle: Settle | None = None) -> None:
        """protocol.Streaming: designs in flight up to STREAM_DEPTH per worker (the scheduler holds
        the next task of each), `propose` asked for more whenever results have come in."""
        given = [0]

        def more(room: int) -> Chunk:
            X = np.asarray(propose(room), dtype=float)
            start, given[0] = given[0], given[0] + len(X)
            return [(start + i, x) for i, x in enumerate(X)]

        self._run("evaluate_responses" if keep_responses else "evaluate", np.empty((0, 0)), on_result, settle, more)

    def _run(self, job: Job, X: np.ndarray, on_result: Callable[[int, Any], None], settle: Settle | None = None,
             more: Callable[[int], Chunk] | None = None) -> None:
        """X's designs in chunks over the workers; with `more`, asked for more (up to the room
        left) after each arrival, until it gives none and none is in flight."""
        X = np.asarray(X, dtype=float)
        pending: dict[Any, Chunk] = {}
        # one watcher per task for the whole run (distributed.wait would start one per task it waits on, each time)
        arrivals = as_completed(loop=self.client.loop)

        def submit(chunks: list[Chunk]) -> None:
            futures = dict(zip(self._submit(job, chunks), chunks))
            pending.update(futures)
            arrivals.update(futures)

        submit(self._chunks([(i, X[i]) for i in range(len(X))]))
        in_flight = len(X)
        without_workers_since = None
        while pending or more is not None:
            raise_if_interrupted()
            if settle is not None and not arrivals.has_ready():
                settle()  # about to block (and to ask for more): what was handed on is committed
            if more is not None:
                task = self._stream_chunk()
                room = STREAM_DEPTH * max(1, self._workers()) * task - in_flight
                new = more(room) if room >= task or not pending else []
                if not new and not pending:
                    break  # nothing more to give and nothing in flight
                submit(self._chunks(new, streamed=True))
                in_flight += len(new)
            with arrivals.thread_condition:  # held while looking: an arrival's notice cannot slip in between
                if not arrivals.has_ready():
                    arrivals.thread_condition.wait(timeout=2.0)
            done = [f for f in arrivals.next_batch(block=False) if f in pending]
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
            finished = [f for f in done if f.status == "finished"]
            # the finished chunks' answers in one round trip to the workers that hold them
            for future, packed in zip(finished, self.client.gather(finished)):
                pending.pop(future)
                answers = unpack(packed)
                self._timed(answers)
                for index, answer in answers:
                    on_result(index, answer)
                in_flight -= len(answers)
            for future in done:
                if future not in pending:
                    continue
                chunk = pending.pop(future)
                error = future.exception() if future.status == "error" else None
                if error is not None and not isinstance(error, KilledWorker):
                    raise CosimOptError(f"a Dask task failed: {type(error).__name__}: {error}")
                if error is not None and len(chunk) == 1:  # it killed workers on its own
                    index, x = chunk[0]
                    on_result(index, lost_result(job, self.study, x, "failed",
                                                 f"the Dask workers died simulating it ({error})", 0.0, "dask"))
                    in_flight -= 1
                    continue
                # lost with its worker (cancelled) or a suspect chunk: again, split if suspect
                submit([chunk] if error is None else [[item] for item in chunk])

    def close(self) -> None:
        try:
            self.client.unregister_worker_plugin(f"cosim-opt-fmu-{self.sha256[:16]}")
        except Exception:
            pass  # workers that are gone need no teardown
        self.client.close()
