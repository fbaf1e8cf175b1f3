"""The optimisers (pymoo's NSGA-II, NSGA-III, SMS-EMOA, and the surrogate) over a study,
through one ask/tell loop; every evaluation saved in the run store.

A failed simulation is an evaluation with NaN objectives and its reason; the optimisers see
it as infeasible (a constraint violation), never as a made-up objective value. The
optimiser's state is saved at the end of every generation (a round, for the surrogate), so
a run killed at any moment resumes from its last generation, re-using every evaluation
already stored: the same seed gives the same designs, hence the same front as an
uninterrupted run. A run's result is the non-dominated feasible set of every evaluation,
reduced to the population size by hypervolume.
"""
from __future__ import annotations

import importlib
import io
import pickle
import sys
import time
import types
from dataclasses import dataclass
from typing import Callable

import numpy as np

from cosim_opt.optimisers.pareto import hypervolume_subset, non_dominated
from cosim_opt.errors import AllDesignsFailed, CosimOptError
from cosim_opt.execution.protocol import evaluate_missing
from cosim_opt.problem.records import Evaluation, Generation
from cosim_opt.problem.study import ALGORITHMS, Study
from cosim_opt.optimisers.surrogate import Surrogate, SurrogateSettings


@dataclass(frozen=True)
class Settings:
    """NSGA-II as the paper runs it: population 120, crossover 0.9, mutation 0.1.

    generations None runs until the best hypervolume of the front improves by less than
    hv_tolerance (relative) over hv_window generations, at most max_generations;
    max_evaluations caps the designs evaluated (a generation that would pass it is not run).
    The paper's "mutation probability 0.1" is taken per variable (Deb's usual meaning):
    every offspring goes through polynomial mutation, each of its variables with 10 %.
    NSGA-III and SMS-EMOA use the same population and operators. pop_size is also the
    most designs a run's result holds, for every algorithm. batch_size is the surrogate's
    designs per round (None: twice the workers, at least 4), initial_designs its Sobol start,
    confidence > 0 makes it minimise the lower bound mean - confidence x std (rough FMUs).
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
    algorithm: str = "nsga2"
    max_evaluations: int | None = None
    batch_size: int | None = None
    initial_designs: int = 32
    confidence: float = 0.0


def batch_size_for(workers: int) -> int:
    """The surrogate's batch: two designs per worker keep every worker busy while the slowest
    finishes; smaller batches need fewer simulations for the same front."""
    return max(4, 2 * workers)


# what the optimisers see of a design that failed: infeasible, and worse than any real violation
FAILED_VIOLATION = 1e12


@dataclass
class Result:
    front: list[Evaluation]  # the run's result: non-dominated, feasible, at most pop_size
    history: list[Generation]
    converged: bool
    seconds: float  # this session's optimisation time
    evaluation_seconds: float  # of which waiting for the runner
    simulated: int  # designs simulated in this session (the rest came from the store)

    @property
    def X(self) -> np.ndarray:
        return np.array([e.x for e in self.front])


def hypervolume(F: np.ndarray, scale: np.ndarray) -> float:
    """Hypervolume of F / scale with the fixed reference point 2 (twice the scale)."""
    from moocore import hypervolume as exact
    if len(F) == 0:
        return 0.0
    return float(exact(F / scale, ref=np.full(F.shape[1], 2.0)))


def pymoo_problem(study: Study):
    """The study as a pymoo Problem: its objectives, one inequality column per constraint
    (one in all when it has none: a failed design must still be infeasible)."""
    from pymoo.core.problem import Problem
    xl, xu = study.bounds()
    return Problem(n_var=len(xl), n_obj=len(study.objectives), n_ieq_constr=max(1, len(study.constraints)),
                   xl=xl, xu=xu)


def pymoo_values(evaluations: list[Evaluation], n_objectives: int, n_constraints: int) -> tuple[np.ndarray, np.ndarray]:
    """F and G for pymoo: a failure is NaN objectives and FAILED_VIOLATION in every column."""
    F = np.array([e.f for e in evaluations]).reshape(len(evaluations), n_objectives)
    G = np.array([(e.g if n_constraints else np.zeros(1)) if e.ok else np.full(max(1, n_constraints),
                                                                                FAILED_VIOLATION)
                  for e in evaluations]).reshape(len(evaluations), max(1, n_constraints))
    return F, G


class PymooAlgorithm:
    """A pymoo genetic algorithm through the optimisers' ask/tell."""

    model_error = None

    def __init__(self, algorithm, n_objectives: int, n_constraints: int):
        self.algorithm, self.n_objectives, self.n_constraints = algorithm, n_objectives, n_constraints
        self._asked = None

    def ask(self, limit: int | None = None) -> np.ndarray:
        """The next generation's designs; none when it would pass `limit` (a budget is not split)."""
        pop = self.algorithm.ask()
        if limit is not None and len(pop) > limit:
            return np.empty((0, self.algorithm.problem.n_var))
        self._asked = pop
        return pop.get("X")

    def tell(self, evaluations: list[Evaluation]) -> None:
        from pymoo.core.evaluator import Evaluator as PymooEvaluator
        from pymoo.problems.static import StaticProblem
        F, G = pymoo_values(evaluations, self.n_objectives, self.n_constraints)
        PymooEvaluator().eval(StaticProblem(self.algorithm.problem, F=F, G=G), self._asked)
        self.algorithm.tell(infills=self._asked)
        self._asked = None

    def population_x(self) -> np.ndarray:
        return self.algorithm.pop.get("X")


def new_algorithm(study: Study, settings: Settings):
    """The settings' algorithm, set up for the study, with the ask/tell of the optimise loop."""
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM

    n_obj, n_constr = len(study.objectives), len(study.constraints)
    if settings.algorithm == "surrogate":
        xl, xu = study.bounds()
        return Surrogate(xl, xu, n_obj, n_constr, settings.seed,
                         SurrogateSettings(batch_size=settings.batch_size or batch_size_for(1),
                                           initial_designs=settings.initial_designs,
                                           confidence=settings.confidence))
    operators = dict(pop_size=settings.pop_size,
                     crossover=SBX(prob=settings.crossover_prob, eta=settings.crossover_eta),
                     mutation=PM(prob=1.0, prob_var=settings.mutation_prob_var, eta=settings.mutation_eta))
    if settings.algorithm == "nsga2":
        from pymoo.algorithms.moo.nsga2 import NSGA2
        algorithm = NSGA2(**operators)
    elif settings.algorithm == "nsga3":
        from pymoo.algorithms.moo.nsga3 import NSGA3
        from pymoo.util.ref_dirs import get_reference_directions
        # one reference direction per member, spread by Riesz energy (any number of objectives)
        ref_dirs = get_reference_directions("energy", n_obj, settings.pop_size, seed=settings.seed) \
            if n_obj > 1 else np.ones((1, 1))
        algorithm = NSGA3(ref_dirs=ref_dirs, **operators)
    elif settings.algorithm == "smsemoa":
        from pymoo.algorithms.moo.sms import SMSEMOA
        algorithm = SMSEMOA(**operators)
    else:
        raise CosimOptError(f"unknown algorithm {settings.algorithm!r}: choose one of {', '.join(ALGORITHMS)}")
    algorithm.setup(pymoo_problem(study), seed=settings.seed,
                    termination=("n_gen", settings.generations or settings.max_generations))
    return PymooAlgorithm(algorithm, n_obj, n_constr)


def _loaded(state: bytes, study: Study):
    algorithm = pickle.loads(state)
    if isinstance(algorithm, (PymooAlgorithm, Surrogate)):
        return algorithm
    return PymooAlgorithm(algorithm, len(study.objectives), len(study.constraints))  # a run of an earlier version


def optimise(study: Study, runner, settings: Settings, store, *,
             on_generation: Callable[[Generation, Settings], None] | None = None) -> Result:
    """Run (or continue) the settings' algorithm on the study; `runner` simulates, `store` keeps everything."""
    start = time.perf_counter()
    saved = store.last_algorithm()
    algorithm = _loaded(saved, study) if saved else new_algorithm(study, settings)
    history = store.history()
    if isinstance(algorithm, Surrogate):  # its evaluations are the store's, not part of its saved state
        algorithm.evaluations = store.evaluations(before_generation=len(history) + 1)
    scale = store.hv_scale()
    waited, simulated = 0.0, 0
    elapsed_before = history[-1].seconds if history else 0.0
    generation_limit = settings.generations or settings.max_generations
    while len(history) < generation_limit and not (settings.generations is None and _converged(history, settings)):
        generation = len(history) + 1
        done_before = history[-1].evaluations if history else 0
        left = None if settings.max_evaluations is None else settings.max_evaluations - done_before
        if left is not None and left <= 0:
            break
        X = algorithm.ask(left)
        if len(X) == 0:
            break  # the next generation would pass the budget
        t0 = time.perf_counter()
        done, simulated_now = evaluate_missing(store, runner, X, generation)
        waited += time.perf_counter() - t0
        simulated += simulated_now
        algorithm.tell(done)
        failed = np.array([not e.ok for e in done])
        population = _members(algorithm, store)
        front_F = np.array([population[i].f for i in front_of(population)]).reshape(-1, len(study.objectives))
        if scale is None and len(front_F):
            # normalise the hypervolume by the first front's worst values: fixed for the run
            scale = np.where(front_F.max(axis=0) > 0, front_F.max(axis=0), 1.0)
            store.set_hv_scale(scale)
        record = Generation(generation, done_before + len(X), int(failed.sum()),
                            elapsed_before + time.perf_counter() - start, len(front_F),
                            hypervolume(front_F, scale) if scale is not None else 0.0,
                            front_F.min(axis=0) if len(front_F) else np.full(len(study.objectives), np.nan),
                            algorithm.model_error)
        history.append(record)
        kept = np.empty((0, len(X[0]))) if isinstance(algorithm, Surrogate) else np.array([e.x for e in population])
        store.save_generation(record, kept, _dumps(algorithm))  # the surrogate keeps no population
        if on_generation is not None:
            on_generation(record, settings)
        if failed.all():  # the next generation would fail the same way: stop and say why
            raise AllDesignsFailed(f"every one of the {len(X)} designs of generation {generation} failed, "
                                   "so the optimiser has nothing to work with; the reasons:")
    return Result(result_set(store, settings.pop_size), history,
                  settings.generations is None and _converged(history, settings),
                  time.perf_counter() - start, waited, simulated)


def _dumps(obj) -> bytes:
    buffer = io.BytesIO()
    _Pickler(buffer).dump(obj)
    return buffer.getvalue()


class _Pickler(pickle.Pickler):
    """pickle, also for the module-level functions pymoo wraps in a closure (its tournaments'
    `default_random_state`): they are saved by their module and name."""

    def reducer_override(self, obj):
        if isinstance(obj, types.FunctionType) and "<locals>" in obj.__qualname__ and obj.__closure__:
            for cell in obj.__closure__:
                inner = cell.cell_contents
                if isinstance(inner, types.FunctionType) and \
                        getattr(sys.modules.get(inner.__module__), inner.__name__, None) is obj:
                    return _module_attribute, (inner.__module__, inner.__name__)
        return NotImplemented


def _module_attribute(module: str, name: str):
    return getattr(importlib.import_module(module), name)


def _members(algorithm, store) -> list[Evaluation]:
    """The optimiser's population as Evaluations (every one of them is in the store by now)."""
    if isinstance(algorithm, Surrogate):
        return algorithm.population
    X = algorithm.population_x()
    known = store.known(X)
    return [known[i] for i in range(len(X))]


def result_set(store, size: int) -> list[Evaluation]:
    """The run's result: the non-dominated feasible designs of every evaluation it stored, at
    most `size` of them chosen by hypervolume (each objective's best always among them), in
    the order of the first objective."""
    evaluations = [e for e in store.evaluations() if e.feasible]
    if not evaluations:
        return []
    F = np.array([e.f for e in evaluations])
    X = np.array([e.x for e in evaluations])
    order = np.lexsort(np.column_stack([F, X]).T[::-1])  # a canonical order: the store's is the workers'
    F, evaluations = F[order], [evaluations[i] for i in order]
    front = non_dominated(F)
    keep = front[hypervolume_subset(F[front], size)]
    return [evaluations[i] for i in keep]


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
