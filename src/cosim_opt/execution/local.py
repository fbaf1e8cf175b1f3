"""Runners: turn a batch of design vectors into Evaluations, reporting each as it finishes.

- `SerialRunner`: in this process (no timeout protection).
- `ProcessRunner`: N spawned local worker processes, each opening the FMU once. A worker
  that exceeds the per-design timeout is killed and replaced (the design is stored as a
  timeout); a worker that dies costs only its designs in flight, which go to another
  worker (a design that has killed two workers is stored as failed). It also streams
  (protocol.Streaming): each worker holds two designs, the one it simulates and its next.
- `cluster.DaskRunner`: an existing dask.distributed cluster (its own module: distributed
  is an optional dependency).

Every runner calls `on_result(index, evaluation)` as soon as a design is done, so the run
store can save it at once, and says through `loop_info` which co-simulation loop simulates.

Workers leave interrupts to their parent (which stops them through their pipe) and exit
quietly when it goes away, even mid-simulation; each unpacks the FMU in its own folder
(fmi.scratch), which a killed worker's successor removes.
"""
from __future__ import annotations

import dataclasses
import multiprocessing
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, Callable

import numpy as np

from cosim_opt.errors import CosimOptError
from cosim_opt.fmi.models import loop_info_for
from cosim_opt.fmi.preflight import contained_process
from cosim_opt.fmi.scratch import remove_own_folder_at_end, remove_stale_folders
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.records import Evaluation
from cosim_opt.execution.termination import deferred, raise_if_interrupted
from cosim_opt.execution.protocol import Job, OnResponses, OnResult, Propose, Settle, design_responses, \
    lost_result, run_job
from cosim_opt.problem.study import Study

STREAM_DEPTH = 2  # designs a streaming worker holds: the one it simulates and its next


class SerialRunner:
    """Evaluates in this process, with the run's own evaluator when given one (it stays open)."""

    name = "serial"

    def __init__(self, study: Study, fmu: str | Path, evaluator: Evaluator | None = None) -> None:
        self._owned = evaluator is None
        self.evaluator = Evaluator.open(study, fmu) if evaluator is None else evaluator

    @property
    def live_workers(self) -> int:
        return 1

    @property
    def loop_info(self) -> dict[str, Any]:
        """fmi.loop_info.loop_info_for: the loop this process simulates with."""
        return self.evaluator.runner.loop_info

    def evaluate(self, X: np.ndarray, on_result: OnResult, settle: Settle | None = None) -> None:
        """settle is never called: this process simulates, it never waits (protocol.Arrivals)."""
        for i, x in enumerate(X):
            raise_if_interrupted()
            evaluation = self.evaluator.evaluate(x, "main")
            raise_if_interrupted()  # a signal during the simulation: no failure of the design's to store
            on_result(i, evaluation)

    def responses(self, X: np.ndarray, on_result: OnResponses) -> None:
        for i, x in enumerate(X):
            raise_if_interrupted()
            responses = design_responses(self.evaluator, x)
            raise_if_interrupted()
            on_result(i, responses)

    def close(self) -> None:
        if self._owned:
            self.evaluator.close()


# -- local worker processes ------------------------------------------------------------
def _worker_main(conn: Connection, study: Study, fmu: str) -> None:
    """A worker: open the FMU once, then do jobs on batches of designs, sending each result at once."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent decides
    _end_with_parent()
    contained_process()  # a crash here costs only this worker: no pre-flight child
    name = f"pid {os.getpid()}"
    evaluator = None
    try:
        try:
            evaluator = Evaluator.open(study, fmu)
        except Exception as e:
            conn.send(("broken", f"{type(e).__name__}: {e}"))
            return
        conn.send(("ready", name))
        while True:
            message = conn.recv()
            if message is None:
                break
            job, batch = message
            for index, x in batch:
                conn.send(("result", index, to_wire(run_job(job, evaluator, x, name))))
    except (EOFError, OSError):
        pass  # the parent went away (a broken pipe): nobody is left to tell
    finally:
        if evaluator is not None:
            evaluator.close()


def to_wire(answer: Any) -> Any:
    """An Evaluation as its fields, each vector as its float64 bytes: a tenth of the pickling in
    the worker and half the unpickling in the parent, which takes every result; anything else
    (time responses) as it is."""
    if not isinstance(answer, Evaluation) or not _WIRES or answer.f_se.size or answer.c_se.size or \
            any(v.dtype != np.float64 or v.ndim != 1 for v in (answer.x, answer.f, answer.g, answer.c)):
        return answer  # as it is: nothing dropped
    e = answer
    return (_WIRE, e.x.tobytes(), e.f.tobytes(), e.status, e.error, e.seconds, e.worker, e.g.tobytes(),
            e.c.tobytes(), e.cases, e.fmi, e.responses)


def from_wire(answer: Any) -> Any:
    """to_wire's answer again: the Evaluation bit for bit."""
    if not (isinstance(answer, tuple) and answer and answer[0] == _WIRE):
        return answer
    _, x, f, status, error, seconds, worker, g, c, cases, fmi, responses = answer
    return Evaluation(_vector(x), _vector(f), status, error, seconds, worker, _vector(g), _vector(c), cases, fmi,
                      responses)


_WIRE = "evaluation"
# the fields to_wire knows (standard errors: none in a worker's answers); an Evaluation with a field
# added later goes as it is rather than without it
_WIRES = tuple(f.name for f in dataclasses.fields(Evaluation)) == (
    "x", "f", "status", "error", "seconds", "worker", "g", "c", "cases", "fmi", "responses", "f_se", "c_se")


def _vector(data: bytes) -> np.ndarray:
    return np.frombuffer(data, dtype=np.float64).copy()  # writable, as every Evaluation's


ORPHAN_GRACE_S = 2.0  # how long a worker whose parent is gone may take to end as usual


def _end_with_parent() -> None:
    """Exit as soon as the parent process is gone, even in the middle of a design: a parent
    killed outright (a Dask worker by its nanny, a run by SIGKILL) never stops its workers,
    and one that hangs would otherwise simulate for ever."""
    parent = multiprocessing.parent_process()
    if parent is not None:
        def watch() -> None:
            wait([parent.sentinel])
            # a worker between designs sees its pipe close and ends as usual (its unpacked FMU
            # removed at exit); one that is still busy (unpacking, or in a hanging FMU) is ended here
            time.sleep(ORPHAN_GRACE_S)
            remove_own_folder_at_end()  # os._exit runs no atexit; the main thread may be unpacking
            os._exit(0)

        threading.Thread(target=watch, name="end with parent", daemon=True).start()


@dataclass
class _Worker:
    process: Any  # a spawned multiprocessing Process
    conn: Connection  # its end of the Pipe
    ready: bool = False
    batch: list[tuple[int, np.ndarray]] = field(default_factory=list)  # still to finish, in order
    started: float = 0.0  # when the design at batch[0] began


class ProcessRunner:
    """N local worker processes, supervised (timeouts, deaths)."""

    name = "processes"

    def __init__(self, study: Study, fmu: str | Path, workers: int, *, timeout_s: float = 60.0,
                 batch_size: int | None = None) -> None:
        # the study was checked against the FMU before (runs.start); a worker that still cannot
        # open it says why in its first message
        self.study, self.fmu = study, str(fmu)
        self.n_workers = workers
        self.timeout_s = timeout_s
        self.batch_size = batch_size
        self._context = multiprocessing.get_context("spawn")  # never fork a loaded PythonFMU
        self._loop_info: dict[str, Any] | None = None
        self._workers: list[_Worker] = []
        self.replaced = 0
        self._failed_starts = 0
        try:
            for _ in range(workers):
                self._start()
        except BaseException:  # Ctrl-C or SIGTERM while starting: the started ones end with their folders
            self.close()
            raise

    def _start(self, at: int | None = None) -> None:
        """A new worker in self._workers (at `at`, in place of a dead one, else appended), recorded
        before a signal that came while it started takes effect: a run ended there still closes
        it, and removes its unpacked FMU (an orphan left to end alone raced its own start-up)."""
        parent, child = self._context.Pipe()
        process = self._context.Process(target=_worker_main, args=(child, self.study, self.fmu),
                                        daemon=True)
        with deferred():  # a start cut short leaves a child that prints a traceback as it dies
            process.start()
            child.close()
            if at is None:
                self._workers.append(_Worker(process, parent))
            else:
                self._workers[at] = _Worker(process, parent)

    @property
    def live_workers(self) -> int:
        return sum(w.process.is_alive() for w in self._workers)

    @property
    def loop_info(self) -> dict[str, Any]:
        """fmi.loop_info.loop_info_for: the loop the workers simulate with (same machine, same code)."""
        if self._loop_info is None:
            self._loop_info = loop_info_for(self.fmu, self.study.simulation.master)
        return self._loop_info

    def _replace(self, worker: _Worker) -> None:
        if worker.process.is_alive():
            worker.process.kill()
        worker.process.join(5)
        worker.conn.close()
        self._start(at=next(i for i, x in enumerate(self._workers) if x is worker))
        self.replaced += 1

    def evaluate(self, X: np.ndarray, on_result: OnResult, settle: Settle | None = None) -> None:
        self._run("evaluate", X, on_result, settle=settle)

    def responses(self, X: np.ndarray, on_result: OnResponses) -> None:
        self._run("responses", X, on_result)

    def stream(self, propose: Propose, on_result: OnResult, keep_responses: bool = False,
               settle: Settle | None = None) -> None:
        """protocol.Streaming: each worker holds STREAM_DEPTH designs, the one it simulates and
        its next, so it goes on at once when one finishes while propose works out another."""
        given = [0]

        def more(room: int) -> list[tuple[int, np.ndarray]]:
            X = np.asarray(propose(room), dtype=float)
            start, given[0] = given[0], given[0] + len(X)
            return [(start + i, x) for i, x in enumerate(X)]

        self._run("evaluate_responses" if keep_responses else "evaluate", np.empty((0, 0)), on_result, more,
                  STREAM_DEPTH, settle)

    def _run(self, job: Job, X: np.ndarray, on_result: Callable[[int, Any], None],
             more: Callable[[int], list[tuple[int, np.ndarray]]] | None = None, depth: int = 1,
             settle: Settle | None = None) -> None:
        """X's designs over the workers, at most `depth` queued on each; with `more`, asked for
        more (up to the room left) whenever none is waiting, until it gives none and none is in flight.
        Every message waiting on the pipes is read before settle() and a wait that blocks."""
        X = np.asarray(X, dtype=float)
        # small batches: a worker that finishes early soon gets more, so none idles long
        size = self.batch_size or max(1, -(-len(X) // (6 * self.n_workers)))
        pending = [[(i, X[i]) for i in range(s, min(s + size, len(X)))] for s in range(0, len(X), size)]
        crashes: dict[int, int] = {}
        remaining = len(X)
        while remaining or more is not None:
            raise_if_interrupted()
            # results already waiting are read first: a proposal sees every design that has finished
            if more is not None and not pending and not wait([w.conn for w in self._workers if w.batch], 0):
                if settle is not None:
                    settle()  # before the proposal, which may take a while
                room = sum(depth - len(w.batch) for w in self._workers if w.ready)  # 0 until one is ready
                new = more(room) if room > 0 else []
                if room > 0 and not new and not remaining:
                    break  # nothing more to give and nothing in flight
                pending += [[item] for item in new]
                remaining += len(new)
            for w in self._workers:
                if w.ready and len(w.batch) < depth and pending:
                    batch = pending.pop(0)
                    if not w.batch:
                        w.started = time.monotonic()
                    w.batch = w.batch + batch  # the worker takes its messages in order
                    w.conn.send((job, batch))
            busy = [w for w in self._workers if w.batch]
            deadline = min((w.started + self.timeout_s for w in busy), default=time.monotonic() + 1.0)
            handles: dict[Any, _Worker] = {w.conn: w for w in self._workers} | \
                {w.process.sentinel: w for w in self._workers}
            # with settle: what has arrived meanwhile is read before any commit, else it is committed first
            ready = wait(list(handles), timeout=0) if settle is not None else []
            if not ready:
                if settle is not None:
                    settle()  # about to block: what was handed on is committed
                ready = wait(list(handles), timeout=max(0.0, deadline - time.monotonic()))
            for handle in ready:
                w = handles[handle]
                if not any(w is x for x in self._workers):
                    continue  # replaced earlier in this round
                message: tuple[Any, ...] = ("died",)
                if handle != w.process.sentinel:
                    try:
                        message = w.conn.recv()
                    except (EOFError, OSError):
                        pass
                kind = message[0]
                if kind == "ready":
                    w.ready = True
                elif kind == "broken":
                    raise CosimOptError(f"a worker cannot open the FMU: {message[1]}")
                elif kind == "result":
                    _, index, answer = message
                    w.batch.pop(0)
                    w.started = time.monotonic()
                    on_result(index, from_wire(answer))
                    remaining -= 1
                elif kind == "died":
                    if settle is not None:
                        settle()  # what arrived before: the replacement takes a while
                    if not w.ready:
                        self._failed_starts += 1
                        if self._failed_starts >= 3:  # not a design's fault: workers cannot start at all
                            raise CosimOptError(_workers_cannot_start(w.process.exitcode))
                    remaining -= self._recover(job, w, pending, crashes, on_result)
            now = time.monotonic()
            for w in list(self._workers):
                if w.batch and now - w.started > self.timeout_s:
                    index, x = w.batch.pop(0)
                    on_result(index, lost_result(job, self.study, x, "timeout",
                                                 f"no result after {self.timeout_s:g} s: the worker was killed",
                                                 now - w.started, f"pid {w.process.pid}"))
                    remaining -= 1
                    if w.batch:
                        pending.insert(0, w.batch)
                    w.batch = []
                    if settle is not None:
                        settle()  # the timeout too, before the replacement takes a while
                    self._replace(w)

    def _recover(self, job: Job, w: _Worker, pending: list[list[tuple[int, np.ndarray]]], crashes: dict[int, int],
                 on_result: Callable[[int, Any], None]) -> int:
        """A worker died: its running design may be to blame; the rest go elsewhere."""
        w.process.join(1)
        finished = 0
        if w.batch:
            index, x = w.batch[0]
            crashes[index] = crashes.get(index, 0) + 1
            if crashes[index] >= 2:  # it killed two workers: the design itself is the problem
                on_result(index, lost_result(job, self.study, x, "failed",
                                             f"the worker died twice simulating it (exit code {w.process.exitcode})",
                                             0.0, f"pid {w.process.pid}"))
                finished = 1
                w.batch.pop(0)
            if w.batch:
                pending.insert(0, w.batch)
            w.batch = []
        self._replace(w)
        return finished

    def close(self) -> None:
        for w in self._workers:
            try:
                w.conn.send(None)
            except (OSError, BrokenPipeError):
                pass
        for w in self._workers:
            w.process.join(5)
            if w.process.is_alive():
                w.process.kill()
                w.process.join(5)
            w.conn.close()
        remove_stale_folders()  # the unpacked FMUs of workers that were killed


def unguarded_main_script() -> Path | None:
    """The main script, if it has no `if __name__ == "__main__":`: a process started by spawn or
    forkserver runs such a script's top level again (multiprocessing imports it), so one that
    runs cosim-opt there would start it again in every such process."""
    main = sys.modules.get("__main__")
    script = getattr(main, "__file__", None) if getattr(main, "__spec__", None) is None else None
    if script and Path(script).is_file() and "__main__" not in Path(script).read_text(errors="replace"):
        return Path(script)
    return None


def _workers_cannot_start(exitcode: int | None) -> str:
    """Why no worker starts, as far as the parent can tell. A spawned worker imports the main
    script again: one that runs cosim-opt at its top level starts it again in every worker,
    where multiprocessing refuses it."""
    script = unguarded_main_script()
    if script is not None:
        return (f"worker processes cannot start: each imports {script.name}, which runs cosim-opt again at "
                f"its top level; put those calls under `if __name__ == \"__main__\":` in {script} (or use --workers 0)")
    how = "it closed its connection" if exitcode is None else f"exit code {exitcode}"
    return f"worker processes die as they start ({how}); run the same command in the foreground to see why"

