"""NSGA-II over a study (pymoo's ask/tell), every evaluation saved in the run store.

A failed simulation is an evaluation with NaN objectives and its reason; NSGA-II sees it
as infeasible (a constraint violation), never as a made-up objective value. The
optimiser's state is saved at the end of every generation, so a run killed at any
moment resumes from its last generation, re-using every evaluation already stored:
the same seed gives the same designs, hence the same front as an uninterrupted run.
"""
from __future__ import annotations

import pickle
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .decision import non_dominated
from .errors import AllDesignsFailed, CosimOptError
from .records import Evaluation, Generation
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


# what NSGA-II sees of a design that failed: infeasible, and worse than any real violation
FAILED_VIOLATION = 1e12


@dataclass
class Result:
    population: list[Evaluation]  # the final population
    front: np.ndarray  # indices of its non-dominated feasible members
    history: list[Generation]
    converged: bool
    seconds: float  # this session's optimisation time
    evaluation_seconds: float  # of which waiting for the runner
    simulated: int  # designs simulated in this session (the rest came from the store)

    @property
    def X(self) -> np.ndarray:
        return np.array([e.x for e in self.population])


def hypervolume(F: np.ndarray, scale: np.ndarray) -> float:
    """Hypervolume of F / scale with the fixed reference point 2 (twice the scale)."""
    from pymoo.indicators.hv import HV
    if len(F) == 0:
        return 0.0
    return float(HV(ref_point=np.full(F.shape[1], 2.0))(F / scale))


def pymoo_problem(study: Study):
    """The study as a pymoo Problem: its objectives, one inequality column per constraint
    (one in all when it has none: a failed design must still be infeasible)."""
    from pymoo.core.problem import Problem
    xl = np.array([d.low for d in study.design_variables])
    xu = np.array([d.high for d in study.design_variables])
    return Problem(n_var=len(xl), n_obj=len(study.objectives), n_ieq_constr=max(1, len(study.constraints)),
                   xl=xl, xu=xu)


def pymoo_values(evaluations: list[Evaluation], n_objectives: int, n_constraints: int) -> tuple[np.ndarray, np.ndarray]:
    """F and G for pymoo: a failure is NaN objectives and FAILED_VIOLATION in every column."""
    F = np.array([e.f for e in evaluations]).reshape(len(evaluations), n_objectives)
    G = np.array([(e.g if n_constraints else np.zeros(1)) if e.ok else np.full(max(1, n_constraints),
                                                                                FAILED_VIOLATION)
                  for e in evaluations]).reshape(len(evaluations), max(1, n_constraints))
    return F, G


def new_algorithm(study: Study, settings: Settings):
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM

    algorithm = NSGA2(pop_size=settings.pop_size,
                      crossover=SBX(prob=settings.crossover_prob, eta=settings.crossover_eta),
                      mutation=PM(prob=1.0, prob_var=settings.mutation_prob_var, eta=settings.mutation_eta))
    algorithm.setup(pymoo_problem(study), seed=settings.seed,
                    termination=("n_gen", settings.generations or settings.max_generations))
    return algorithm


def optimise(study: Study, runner, settings: Settings, store, *,
             on_generation: Callable[[Generation, Settings], None] | None = None) -> Result:
    """Run (or continue) NSGA-II on the study; `runner` simulates, `store` keeps everything."""
    from pymoo.core.evaluator import Evaluator as PymooEvaluator
    from pymoo.problems.static import StaticProblem

    start = time.perf_counter()
    saved = store.last_algorithm()
    algorithm = pickle.loads(saved) if saved else new_algorithm(study, settings)
    history = store.history()
    scale = store.meta().get("hv_scale")
    scale = None if scale is None else np.array(scale)
    waited, simulated = 0.0, 0
    elapsed_before = history[-1].seconds if history else 0.0
    while algorithm.has_next() and not (settings.generations is None and _converged(history, settings)):
        generation = len(history) + 1
        pop = algorithm.ask()
        X = pop.get("X")
        evaluations: list[Evaluation | None] = [None] * len(X)
        for i, e in store.known(X).items():  # simulated before this process was killed
            evaluations[i] = e
        missing = [i for i, e in enumerate(evaluations) if e is None]

        def on_result(j: int, e) -> None:
            evaluations[missing[j]] = e
            store.add_evaluation(generation, e)

        t0 = time.perf_counter()
        if missing:
            runner.evaluate(X[missing], on_result)
        waited += time.perf_counter() - t0
        simulated += len(missing)
        done = [e for e in evaluations if e is not None]
        assert len(done) == len(X), "the runner left designs unevaluated"
        F, G = pymoo_values(done, len(study.objectives), len(study.constraints))
        failed = np.array([not e.ok for e in done])
        PymooEvaluator().eval(StaticProblem(algorithm.problem, F=F, G=G), pop)
        algorithm.tell(infills=pop)
        population = _members(algorithm.pop, store)
        front_F = np.array([population[i].f for i in front_of(population)]).reshape(-1, F.shape[1])
        if scale is None and len(front_F):
            # normalise the hypervolume by the first front's worst values: fixed for the run
            scale = np.where(front_F.max(axis=0) > 0, front_F.max(axis=0), 1.0)
            store.set_meta(hv_scale=scale.tolist())
        record = Generation(generation, (history[-1].evaluations if history else 0) + len(X),
                            int(failed.sum()), elapsed_before + time.perf_counter() - start, len(front_F),
                            hypervolume(front_F, scale) if scale is not None else 0.0,
                            front_F.min(axis=0) if len(front_F) else np.full(F.shape[1], np.nan))
        history.append(record)
        store.save_generation(record, algorithm.pop.get("X"), pickle.dumps(algorithm))
        if on_generation is not None:
            on_generation(record, settings)
        if failed.all():  # the next generation would fail the same way: stop and say why
            raise AllDesignsFailed(f"every one of the {len(X)} designs of generation {generation} failed, "
                                   "so NSGA-II has nothing to work with; the reasons:")
    population = final_population(store)
    return Result(population, front_of(population), history,
                  settings.generations is None and _converged(history, settings),
                  time.perf_counter() - start, waited, simulated)


def _members(pop, store) -> list[Evaluation]:
    """The survivors' Evaluations (every one of them is in the store by now)."""
    known = store.known(pop.get("X"))
    return [known[i] for i in range(len(pop))]


def final_population(store) -> list[Evaluation]:
    """The last saved generation's population, from the store's rows (no pickle)."""
    if store.last_algorithm() is None:
        raise CosimOptError(f"{store.run_dir} has no finished generation yet: nothing to report")
    return store.last_population()


def front_of(population: list[Evaluation]) -> np.ndarray:
    """Indices of the non-dominated feasible members of a population."""
    feasible = np.flatnonzero([e.feasible for e in population])
    if len(feasible) == 0:
        return np.empty(0, int)
    return feasible[non_dominated(np.array([population[i].f for i in feasible]))]


def _converged(history: list[Generation], settings: Settings) -> bool:
    """Has the best hypervolume seen improved by less than the tolerance over the window?

    The best so far, not the current value: once the whole population is non-dominated,
    crowding truncation makes the current hypervolume jitter, which would stop a run early.
    """
    w = settings.hv_window
    if len(history) <= w:
        return False
    best = np.maximum.accumulate([g.hypervolume for g in history])
    return bool(best[-1] > 0 and (best[-1] - best[-1 - w]) / best[-1] < settings.hv_tolerance)
