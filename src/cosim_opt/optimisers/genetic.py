"""pymoo's genetic algorithms through the optimisers' ask/tell (protocol.Algorithm).

A failed design (protocol: not pareto.succeeded) is told to an algorithm that handles
constraints as infeasible, FAILED_VIOLATION in every constraint column, never as a made-up
objective value; the problem always has a constraint column for that (one in all when the
study has none). An algorithm without constraint handling (MOEA/D) sees an unconstrained
problem and a failed design as FAILED_OBJECTIVE in every objective: worse than any design
that simulated, so it is replaced at the first chance.
"""
from __future__ import annotations

import importlib
import io
import pickle
import sys
import types
from typing import Any

import numpy as np

from cosim_opt.optimisers.pareto import succeeded
from cosim_opt.optimisers.protocol import Known
from cosim_opt.optimisers.recorded import nearest
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import Study

# what the optimisers see of a design that failed: infeasible, and worse than any real violation
FAILED_VIOLATION = 1e12
# what an algorithm without constraint handling sees of it instead: worse than any real objective
FAILED_OBJECTIVE = 1e12


def pymoo_problem(study: Study, constrained: bool = True) -> Any:
    """The study as a pymoo Problem: its objectives and, when `constrained`, one inequality
    column per constraint (one in all when it has none: a failed design must still be infeasible).
    Its box is the study's sampling box: a discrete variable's widened by half a step, so that
    after rounding (discrete_repair) its end values are as likely as the others."""
    from pymoo.core.problem import Problem
    xl, xu = study.sampling_box()
    return Problem(n_var=len(xl), n_obj=len(study.objectives),
                   n_ieq_constr=max(1, len(study.constraints)) if constrained else 0, xl=xl, xu=xu)


def discrete_repair(study: Study) -> Any:
    """pymoo's repair that puts every design a genetic algorithm proposes (sampled, crossed and
    mutated) on the study's grid: its discrete columns rounded, the others untouched."""
    from pymoo.core.repair import Repair

    class OnGrid(Repair):  # type: ignore[misc]  # defined here: pymoo takes half a second to import; Repair is Any
        def _do(self, problem: Any, X: np.ndarray, **kwargs: Any) -> np.ndarray:
            return study.on_grid(X)

        def __reduce__(self) -> tuple[Any, tuple[Study]]:  # pickled (the run's state) as how to build it
            return discrete_repair, (study,)

    return OnGrid()


def design_matrix(pop: Any) -> np.ndarray:
    """pymoo's default_attr (pop.get("X"), the designs its duplicate elimination compares) read
    through each Individual's X: the same matrix, without pymoo's lookup of the attribute by name
    for each design."""
    return np.array([individual.X for individual in pop])


def pymoo_values(evaluations: list[Evaluation], n_objectives: int, n_constraints: int) -> tuple[np.ndarray, np.ndarray]:
    """F and G for pymoo: a failure is NaN objectives and FAILED_VIOLATION in every column."""
    ok = [succeeded(e) for e in evaluations]
    F = np.array([e.f if good else np.full(n_objectives, np.nan) for e, good in zip(evaluations, ok)])
    G = np.array([(e.g if n_constraints else np.zeros(1)) if good else np.full(max(1, n_constraints),
                                                                                 FAILED_VIOLATION)
                  for e, good in zip(evaluations, ok)])
    return F.reshape(len(evaluations), n_objectives), G.reshape(len(evaluations), max(1, n_constraints))


class PymooAlgorithm:
    """A pymoo genetic algorithm (set up for its problem) through ask/tell."""

    keeps_population = True
    model_error: float | None = None

    def __init__(self, algorithm: Any, n_objectives: int, n_constraints: int):
        self.algorithm, self.n_objectives, self.n_constraints = algorithm, n_objectives, n_constraints
        self._asked: Any = None
        self._candidates: Any = None  # the last tell's members and offspring, for take_members

    def order_ties(self, stable: bool) -> None:
        """Order tied designs by stable sorts from now on (the same on every CPU: ties.py), or
        as pymoo does (a run stored before the tie order was recorded)."""
        from cosim_opt.optimisers.ties import order_ties
        order_ties(self.algorithm, stable)

    def ask(self, limit: int | None = None) -> np.ndarray:
        """The next generation's designs; none when it would pass `limit` (a budget is not split)."""
        pop = self.algorithm.ask()
        if limit is not None and len(pop) > limit:
            return np.empty((0, self.algorithm.problem.n_var))
        self._asked = pop
        return np.asarray(pop.get("X"))

    def tell(self, evaluations: list[Evaluation]) -> None:
        from pymoo.core.evaluator import Evaluator as PymooEvaluator
        from pymoo.problems.static import StaticProblem
        F, G = pymoo_values(evaluations, self.n_objectives, self.n_constraints)
        if self.algorithm.problem.has_constraints():
            static = StaticProblem(self.algorithm.problem, F=F, G=G)
        else:
            static = StaticProblem(self.algorithm.problem, F=np.where(np.isnan(F), FAILED_OBJECTIVE, F))
        stored = np.array([e.x for e in evaluations], dtype=float).reshape(len(evaluations), -1)
        if not np.array_equal(stored, self._asked.get("X")):  # a replay on another CPU (recorded.py)
            self._asked.set("X", stored)
        PymooEvaluator().eval(static, self._asked)
        survival = getattr(self.algorithm, "survival", None)
        if survival is not None:  # ties.StableSplit: no split while every design told is feasible (pymoo's
            # violation, with its default eps of 0: the sum of the positive G); a state saved before it: split
            survival.all_feasible = vars(survival).get("all_feasible", not self.algorithm.is_initialized) and \
                not np.any(G > 0)
        from pymoo.core.population import Population
        self._candidates = self._asked if self.algorithm.pop is None else \
            Population.merge(self.algorithm.pop, self._asked)
        self.algorithm.tell(infills=self._asked)
        self._asked = None

    def take_members(self, X: np.ndarray) -> bool:
        """After a replayed tell: make the members the run stored for that generation (rows, in
        their order) its own, from the members and offspring it was told of (each the nearest
        within REPLAY_RTOL, as a replay finds designs: recorded.py); False when one of them is
        neither (the replay went elsewhere). Another CPU's survival, ordering ties as pymoo
        does, may keep others of equally crowded designs, or the same in another order; the
        stored ones are what the run went on from. Their rank and crowding are set: the
        survival set them on every design of the fronts it looked at."""
        from pymoo.core.population import Population
        told = np.array([individual.X for individual in self._candidates], dtype=float)
        chosen = [nearest(told, x) for x in np.asarray(X, dtype=float)]
        if any(j is None for j in chosen):
            return False
        # one design twice is one individual twice (MOEA/D puts an offspring in every
        # neighbourhood it improves)
        self.algorithm.pop = Population.create(*(self._candidates[j] for j in chosen))
        return True

    def members(self, known: Known) -> list[Evaluation]:
        """The population (every member of it is in the store by now)."""
        X = self.algorithm.pop.get("X")
        found = known(X)
        return [found[i] for i in range(len(X))]

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_candidates": None}  # a replay's only, never part of a saved state

    def state(self) -> bytes:
        """The algorithm pickled, without its last offspring and its optimum (pymoo's `off` and
        `opt`): no ask reads them, the next tell makes them anew, and they were half the state."""
        buffer = io.BytesIO()
        algorithm = self.algorithm
        kept = algorithm.off, algorithm.opt
        algorithm.off = algorithm.opt = None
        try:
            _Pickler(buffer).dump(self)
        finally:
            algorithm.off, algorithm.opt = kept
        return buffer.getvalue()

    def resumed(self, told: list[Evaluation]) -> None:
        pass  # its population is in its state


class _Pickler(pickle.Pickler):
    """pickle, also for the module-level functions pymoo wraps in a closure (its tournaments'
    `default_random_state`): they are saved by their module and name.

    Kept although a state that cannot be read is replayed (algorithms.replay): loading a state
    costs nothing, replaying re-runs every generation's survival (and the surrogate's model
    fits), so the state is the fast path and replay the fallback for another pymoo or cosim-opt.
    """

    def reducer_override(self, obj: Any) -> Any:
        if isinstance(obj, types.FunctionType) and "<locals>" in obj.__qualname__ and obj.__closure__:
            for cell in obj.__closure__:
                inner = cell.cell_contents
                if isinstance(inner, types.FunctionType) and \
                        getattr(sys.modules.get(inner.__module__), inner.__name__, None) is obj:
                    return module_attribute, (inner.__module__, inner.__name__)
        return NotImplemented


def module_attribute(module: str, name: str) -> Any:
    """What a state saved by _Pickler calls on loading: the module's attribute of that name."""
    return getattr(importlib.import_module(module), name)
