"""NSGA-II over a study (pymoo's ask/tell), with pluggable runners that evaluate designs.

A runner turns a batch of design vectors into `Evaluation`s; a failed simulation is an
evaluation with NaN objectives and its error, which NSGA-II sees as infeasible (a
constraint violation), never as a made-up objective value.
"""
from __future__ import annotations

import concurrent.futures
import multiprocessing
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import CosimOptError
from .evaluate import Evaluator
from .study import Study


@dataclass(frozen=True)
class Settings:
    """NSGA-II as the paper runs it: population 120, crossover 0.9, mutation 0.1.

    generations None runs until the best hypervolume of the front improves by less than
    hv_tolerance (relative) over hv_window generations, at most max_generations.
    The paper's "mutation probability 0.1" is taken per variable (Deb's usual meaning):
    every offspring goes through polynomial mutation, each of its variables with 10 %.
    """

    pop_size: int = 120
    generations: int | None = None
    max_generations: int = 400
    seed: int = 1
    crossover_prob: float = 0.9
    crossover_eta: float = 15.0
    mutation_prob_var: float = 0.1
    mutation_eta: float = 20.0
    hv_window: int = 20
    hv_tolerance: float = 1e-3


@dataclass(frozen=True)
class Evaluation:
    """One simulated design: objectives (NaN if it failed), the error, the wall time."""

    x: np.ndarray
    f: np.ndarray
    error: str | None
    seconds: float
    worker: str = ""


@dataclass(frozen=True)
class Generation:
    """What the progress display and the convergence history record per generation."""

    number: int
    evaluations: int
    failed: int
    seconds: float
    n_front: int
    hypervolume: float
    best: np.ndarray


@dataclass
class Result:
    X: np.ndarray  # final population
    F: np.ndarray
    feasible: np.ndarray  # bool per member of the final population
    front: np.ndarray  # indices of the final population's non-dominated feasible members
    history: list[Generation] = field(default_factory=list)
    evaluations: list[Evaluation] = field(default_factory=list)
    converged: bool = False
    seconds: float = 0.0
    evaluation_seconds: float = 0.0  # of `seconds`, the time spent waiting for the runner


# -- runners -----------------------------------------------------------------------
def evaluate_designs(evaluator: Evaluator, X: np.ndarray, worker: str = "") -> list[Evaluation]:
    """Evaluate each row of X; a failing design becomes an Evaluation with its error."""
    out = []
    for x in X:
        t0 = time.perf_counter()
        try:
            f, error = evaluator.objectives(x), None
        except CosimOptError as e:
            f, error = np.full(len(evaluator.study.objectives), np.nan), str(e)
        except Exception as e:  # an FMU's own crash must not end the run
            f, error = np.full(len(evaluator.study.objectives), np.nan), f"{type(e).__name__}: {e}"
        out.append(Evaluation(np.array(x, dtype=float), f, error, time.perf_counter() - t0, worker))
    return out


class SerialRunner:
    """Evaluates in this process."""

    name = "serial"

    def __init__(self, study: Study, fmu: str | Path):
        self.evaluator = Evaluator(study, fmu)
        self.workers = 1

    def evaluate(self, X: np.ndarray) -> list[Evaluation]:
        return evaluate_designs(self.evaluator, X, "main")

    def close(self) -> None:
        self.evaluator.close()


_worker_evaluator: Evaluator | None = None  # one per worker process, opened once


def _open_worker(study: Study, fmu: str) -> None:
    global _worker_evaluator
    _worker_evaluator = Evaluator(study, fmu)


def _evaluate_batch(X: np.ndarray) -> list[Evaluation]:
    return evaluate_designs(_worker_evaluator, X, f"pid {multiprocessing.current_process().pid}")


class ProcessRunner:
    """N local worker processes (spawned: a PythonFMU library is bound to the interpreter
    that loaded it, so forking after loading one is unsafe). Each opens the FMU once."""

    name = "processes"

    def __init__(self, study: Study, fmu: str | Path, workers: int):
        Evaluator(study, fmu).close()  # fail here, with the study's own message, not in a worker
        self.workers = workers
        self._pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=_open_worker, initargs=(study, str(fmu)))

    def evaluate(self, X: np.ndarray) -> list[Evaluation]:
        # one batch per worker per generation keeps inter-process traffic small
        batches = [b for b in np.array_split(np.asarray(X), self.workers) if len(b)]
        results = self._pool.map(_evaluate_batch, batches)
        return [e for batch in results for e in batch]

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def make_runner(study: Study, fmu: str | Path, workers: int):
    return SerialRunner(study, fmu) if workers <= 1 else ProcessRunner(study, fmu, workers)


# -- the optimiser -----------------------------------------------------------------
def hypervolume(F: np.ndarray, scale: np.ndarray) -> float:
    """Hypervolume of F / scale with the fixed reference point 2 (twice the scale)."""
    from pymoo.indicators.hv import HV
    if len(F) == 0:
        return 0.0
    return float(HV(ref_point=np.full(F.shape[1], 2.0))(F / scale))


def optimise(study: Study, runner, settings: Settings, *,
             on_generation: Callable[[Generation, Settings], None] | None = None) -> Result:
    """Run NSGA-II on the study; `runner` evaluates every batch of designs."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.evaluator import Evaluator as PymooEvaluator
    from pymoo.core.problem import Problem
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.problems.static import StaticProblem

    start = time.perf_counter()
    xl = np.array([d.low for d in study.design_variables])
    xu = np.array([d.high for d in study.design_variables])
    problem = Problem(n_var=len(xl), n_obj=len(study.objectives), n_ieq_constr=1, xl=xl, xu=xu)
    algorithm = NSGA2(pop_size=settings.pop_size,
                      crossover=SBX(prob=settings.crossover_prob, eta=settings.crossover_eta),
                      mutation=PM(prob=1.0, prob_var=settings.mutation_prob_var, eta=settings.mutation_eta))
    cap = settings.generations or settings.max_generations
    algorithm.setup(problem, seed=settings.seed, termination=("n_gen", cap))
    result = Result(X=np.empty((0, len(xl))), F=np.empty((0, problem.n_obj)),
                    feasible=np.empty(0, bool), front=np.empty(0, int))
    scale = None
    while algorithm.has_next():
        pop = algorithm.ask()
        t0 = time.perf_counter()
        evaluations = runner.evaluate(pop.get("X"))
        result.evaluation_seconds += time.perf_counter() - t0
        result.evaluations.extend(evaluations)
        F = np.array([e.f for e in evaluations])
        failed = np.array([e.error is not None for e in evaluations])
        G = failed.astype(float)[:, None]  # <= 0 feasible
        PymooEvaluator().eval(StaticProblem(problem, F=F, G=G), pop)
        algorithm.tell(infills=pop)
        front_F = _front_of(algorithm.pop)[1]
        if scale is None and len(front_F):
            # normalise the hypervolume by the first front's worst values: fixed for the run
            scale = np.where(front_F.max(axis=0) > 0, front_F.max(axis=0), 1.0)
        hv = hypervolume(front_F, scale) if scale is not None else 0.0
        best = front_F.min(axis=0) if len(front_F) else np.full(problem.n_obj, np.nan)
        record = Generation(len(result.history) + 1, len(result.evaluations), int(failed.sum()),
                            time.perf_counter() - start, len(front_F), hv, best)
        result.history.append(record)
        if on_generation is not None:
            on_generation(record, settings)
        if settings.generations is None and _converged(result.history, settings):
            result.converged = True
            break
    X = algorithm.pop.get("X")
    F = algorithm.pop.get("F")
    feasible = algorithm.pop.get("CV")[:, 0] <= 0
    result.X, result.F, result.feasible = X, F, feasible
    result.front = _front_of(algorithm.pop)[0]
    result.seconds = time.perf_counter() - start
    return result


def _front_of(pop) -> tuple[np.ndarray, np.ndarray]:
    """Indices and objectives of the non-dominated feasible members of a population."""
    from .decision import non_dominated
    F = pop.get("F")
    feasible = np.flatnonzero(pop.get("CV")[:, 0] <= 0)
    if len(feasible) == 0:
        return np.empty(0, int), np.empty((0, F.shape[1]))
    keep = feasible[non_dominated(F[feasible])]
    return keep, F[keep]


def _converged(history: list[Generation], settings: Settings) -> bool:
    """Has the best hypervolume seen improved by less than the tolerance over the window?

    The best so far, not the current value: once the whole population is non-dominated,
    crowding truncation makes the current hypervolume jitter, which would stop a run early.
    """
    w = settings.hv_window
    if len(history) <= w:
        return False
    best = np.maximum.accumulate([g.hypervolume for g in history])
    return best[-1] > 0 and (best[-1] - best[-1 - w]) / best[-1] < settings.hv_tolerance
