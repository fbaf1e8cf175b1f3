"""The order of tied designs in a genetic algorithm's survival, the same on every CPU.

pymoo orders designs by sorts that are not stable: NSGA-II's crowding distances through
`randomized_argsort` (a random permutation, then `np.argsort(kind="quicksort")`), every
survival's infeasible designs by their violation, SPEA2's remaining designs by fitness, AGE-MOEA's
last front by its crowding, MOEA/D's neighbourhoods by distance. numpy picks the quicksort for
the CPU (AVX-512, AVX2 and a CPU without either each sort otherwise), and an unstable sort
leaves equal values in whatever order its kernel happens to give. Equal values are common
here: every extreme design of a front has an infinite crowding distance, every failed design
the same violation. So the same seed gave another run on another CPU.

The classes below are pymoo's survivals with each such sort made stable (kind="stable": equal
values keep the order of the random permutation, or of the population, as pymoo hands them
over), so one seed gives one run everywhere. Nothing else changes: the same random numbers are
drawn, the same values are compared. `order_ties` gives an algorithm one order or the other:
a run stored before the order was recorded (campaigns.meta.RunMeta.stable_ties_from) replays
its generations with pymoo's own (optimisers.algorithms.replayed).

While every design told is feasible (StableSplit.all_feasible), the split by feasibility is
left out, and so is NSGA-II's look for a feasible design when it takes its first front as its
optimum (NSGA2Told): both read every design's feasibility through pymoo's Individual, and both
would find every design feasible.

Imported only by the code that builds or restores a pymoo algorithm: pymoo is slow to import.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from pymoo.algorithms.moo.age import AGEMOEASurvival
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.algorithms.moo.nsga3 import ReferenceDirectionSurvival
from pymoo.algorithms.moo.rvea import APDSurvival
from pymoo.algorithms.moo.sms import LeastHypervolumeContributionSurvival
from pymoo.algorithms.moo.spea2 import SPEA2Survival
from pymoo.core.population import Population
from pymoo.core.survival import Survival
from pymoo.operators.survival.rank_and_crowding import RankAndCrowding
from pymoo.util import default_random_state
from scipy.spatial.distance import cdist


def randomized_argsort(A: np.ndarray, order: str, random_state: Any) -> np.ndarray:
    """pymoo's randomized_argsort (method "numpy"), stable: ties in the permutation's order."""
    P: np.ndarray = random_state.permutation(len(A))
    I = P[np.argsort(A[P], kind="stable")]  # noqa: E741  # pymoo's name
    return I if order == "ascending" else np.flip(I, axis=0)


def split_by_feasibility(pop: Any) -> tuple[np.ndarray, np.ndarray]:
    """pymoo's split_by_feasibility (infeasible by violation), stable: ties in population order."""
    CV, feasible = pop.get("CV", "FEAS")
    infeasible: np.ndarray = np.where(~feasible)[0]
    return np.where(feasible)[0], infeasible[np.argsort(CV[infeasible, 0], kind="stable")]


class StableSplit(Survival):  # type: ignore[misc]  # pymoo has no type hints
    """pymoo's Survival.do with the feasibility split made stable (survival.py in pymoo 0.6.2).

    `all_feasible`: set by whoever tells the algorithm (genetic.PymooAlgorithm) while every
    design it was ever told is feasible. The split would then keep every design, in its order,
    and it costs about as much as the ranking (each design's violation and feasibility read
    through pymoo's Individual): it is left out, the survivors are the same."""

    all_feasible = False

    @default_random_state  # type: ignore[untyped-decorator]  # pymoo's: fills in random_state
    def do(self, problem: Any, pop: Any, *args: Any, n_survive: int | None = None, random_state: Any = None,
           return_indices: bool = False, **kwargs: Any) -> Any:
        if len(pop) == 0:
            return pop
        n_survive = len(pop) if n_survive is None else min(n_survive, len(pop))
        if self.filter_infeasible and problem.has_constraints() and not self.all_feasible:
            feasible, infeasible = split_by_feasibility(pop)
            survivors = Population() if len(feasible) == 0 else self._do(
                problem, pop[feasible], *args, n_survive=min(len(feasible), n_survive),
                random_state=random_state, **kwargs)
            n_remaining = n_survive - len(survivors)
            if n_remaining > 0:
                survivors = Population.merge(survivors, pop[infeasible[:n_remaining]])
        else:
            survivors = self._do(problem, pop, *args, n_survive=n_survive, random_state=random_state, **kwargs)
        if return_indices:
            position = {individual: k for k, individual in enumerate(pop)}
            return [position[survivor] for survivor in survivors]
        return survivors


class NSGA2Told(NSGA2):  # type: ignore[misc]  # pymoo has no type hints
    """pymoo's NSGA2, its optimum (the first front, or the least infeasible design when none is
    feasible) taken without reading every design's feasibility while its survival knows that
    every design told is feasible (StableSplit.all_feasible): a quarter of telling a generation."""

    def _set_optimum(self, **kwargs: Any) -> None:
        if getattr(self.survival, "all_feasible", False) and len(self.pop):
            self.opt = self.pop[self.pop.get("rank") == 0]
        else:
            super()._set_optimum(**kwargs)


class StableRankAndCrowding(StableSplit, RankAndCrowding):  # type: ignore[misc]
    """NSGA-II's survival: rank, then crowding distance, ties of crowding in the permutation's
    order (pymoo 0.6.2's RankAndCrowding._do with the stable randomized_argsort)."""

    def _do(self, problem: Any, pop: Any, *args: Any, random_state: Any = None, n_survive: int | None = None,
            **kwargs: Any) -> Any:
        F = pop.get("F").astype(float, copy=False)
        n_survive = len(pop) if n_survive is None else n_survive
        survivors: list[int] = []
        for k, front in enumerate(self.nds.do(F, n_stop_if_ranked=n_survive)):
            I = np.arange(len(front))  # noqa: E741
            if len(survivors) + len(I) > n_survive:  # the front that is cut: by crowding, the least crowded kept
                n_remove = len(survivors) + len(front) - n_survive
                crowding = self.crowding_func.do(F[front, :], n_remove=n_remove)
                I = randomized_argsort(crowding, "descending", random_state)[:-n_remove]  # noqa: E741
            else:
                crowding = self.crowding_func.do(F[front, :], n_remove=0)
            for j, i in enumerate(front):
                pop[i].set("rank", k)
                pop[i].set("crowding", crowding[j])
            survivors.extend(front[I])
        return pop[survivors]


class StableReferenceDirectionSurvival(StableSplit, ReferenceDirectionSurvival):  # type: ignore[misc]
    """NSGA-III's and U-NSGA-III's (niching draws at random and takes the first minimum: no sort)."""


class StableLeastHypervolumeContributionSurvival(StableSplit, LeastHypervolumeContributionSurvival):  # type: ignore[misc]
    """SMS-EMOA's (the least contribution: the first minimum, no sort)."""


class StableAPDSurvival(StableSplit, APDSurvival):  # type: ignore[misc]
    """RVEA's (the least angle-penalised distance: the first minimum, no sort)."""


class StableSPEA2Survival(StableSplit, SPEA2Survival):  # type: ignore[misc]
    """SPEA2's: when the non-dominated designs are too few, the rest are added by fitness, ties
    in population order. pymoo's _do does everything else and leaves each design's fitness and
    raw fitness (SPEA_F, SPEA_R) set; only its unstable sort of the rest is done again here."""

    def _do(self, problem: Any, pop: Any, *args: Any, n_survive: int | None = None, **kwargs: Any) -> Any:
        chosen = super()._do(problem, pop, *args, n_survive=n_survive, **kwargs)
        raw = pop.get("SPEA_R")
        non_dominated = np.flatnonzero(raw == 0)  # nobody dominates them: pymoo's survivors before the fill
        if n_survive is None or len(non_dominated) >= n_survive:
            return chosen  # all of them, or cut by sorted distances (a stable lexsort)
        rest = np.flatnonzero(raw != 0)
        by_fitness = rest[np.argsort(pop.get("SPEA_F")[rest], kind="stable")]
        return pop[[*non_dominated, *by_fitness[:n_survive - len(non_dominated)]]]


class StableAGEMOEASurvival(StableSplit, AGEMOEASurvival):  # type: ignore[misc]
    """AGE-MOEA's: the last front kept by crowding, ties in population order reversed (pymoo
    sorts ascending and reads it backwards). pymoo's _do leaves every design's front ("rank")
    and crowding set; only its unstable sort of the last front is done again here."""

    def _do(self, problem: Any, pop: Any, *args: Any, n_survive: int | None = None, **kwargs: Any) -> Any:
        super()._do(problem, pop, *args, n_survive=n_survive, **kwargs)
        front, crowding = pop.get("rank"), pop.get("crowding")
        last_front = front[front != np.iinfo(int).max].max()
        selected = front < last_front
        last = np.flatnonzero(front == last_front)
        rank = np.argsort(crowding[last], kind="stable")[::-1]
        selected[last[rank[:n_survive - np.sum(selected)]]] = True
        return pop[selected]


STABLE: dict[type, type] = {cls.__mro__[2]: cls for cls in (
    StableRankAndCrowding, StableReferenceDirectionSurvival, StableLeastHypervolumeContributionSurvival,
    StableAPDSurvival, StableSPEA2Survival, StableAGEMOEASurvival)}  # pymoo's class -> its stable one
STOCK = {stable: stock for stock, stable in STABLE.items()}


def order_ties(algorithm: Any, stable: bool) -> None:
    """Set how a pymoo algorithm (set up) orders ties from now on: stably, or as pymoo does.
    Its survival keeps its state (SPEA2's and NSGA-III's normalisation, RVEA's vectors): only
    its class changes, to the stable subclass or back."""
    survival = getattr(algorithm, "survival", None)
    if survival is not None:
        stock = STOCK.get(type(survival), type(survival))
        if stock not in STABLE:
            raise TypeError(f"no stable tie order for pymoo's {stock.__name__}")
        survival.__class__ = STABLE[stock] if stable else stock
    if getattr(algorithm, "neighbors", None) is not None:  # MOEA/D: each direction's nearest, itself first
        distances = cdist(algorithm.ref_dirs, algorithm.ref_dirs)
        algorithm.neighbors = np.argsort(distances, axis=1, kind="stable" if stable else "quicksort")[
            :, :algorithm.n_neighbors]
