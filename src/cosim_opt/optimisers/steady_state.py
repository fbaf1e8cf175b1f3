"""The asynchronous steady-state NSGA-II (`nsga2-async`): a new offspring the moment a worker
frees, each result inserted into the population the moment it arrives.

After LEAP's asynchronous steady-state NSGA-II (arXiv 1804.05208; LEAP issue 249, PR 264) and
the Borg MOEA's master-worker model. The asynchronous driver (optimisers.asynchronous) runs it
over the streaming seam, as it runs the asynchronous surrogate, with pymoo's own operators:

- propose(q, pending): q designs. The first pop_size are the random start (pymoo's
  FloatRandomSampling, as NSGA-II's), handed out in order; then, once two results have
  arrived (before that, more random designs), each design is an offspring of the population
  as it stands: two parents, each the winner of a binary tournament on rank and crowding
  (pymoo's NSGA-II tournament, the feasible before the infeasible), pymoo's SBX (one child of
  the pair) and polynomial mutation with the settings every genetic algorithm uses, put on the
  grid of the study's discrete variables (Study.on_grid). An offspring equal to a design told
  or in flight is drawn again, as pymoo drops duplicates, up to MAX_DRAWS times.
- told(e): the (mu + 1) survival: pymoo's RankAndCrowding over the population and e keeps
  pop_size, feasible designs first by non-dominated rank and crowding distance, then the
  infeasible by their violation (as pymoo handles constraints). A failed design is told as
  the generational loop tells pymoo (genetic.pymoo_values): infeasible, FAILED_VIOLATION in
  every constraint column, so it stays only while the population is not yet full.

Every random draw comes from a generator seeded by the seed and the number of the proposal
(or of the result told), so a proposal is a pure function of the seed, its number, the designs
pending and the results told before it, in the order they arrived: the driver's records replay
it after a kill.
"""
from __future__ import annotations

import pickle
import types
from typing import Any

import numpy as np

from cosim_opt.optimisers.genetic import pymoo_problem, pymoo_values
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import Study

MAX_DRAWS = 100  # pymoo's mating tries as often to replace a duplicate offspring


def _key(x: np.ndarray) -> bytes:
    """A design's bytes, -0.0 as 0.0 (rounding a discrete variable's -0.4 gives -0.0: the same design)."""
    key: bytes = (np.asarray(x, dtype=float) + 0.0).tobytes()
    return key


class SteadyStateNSGA2:
    """NSGA-II, one offspring at a time; picklable between calls (its state)."""

    keeps_population = True  # the store saves its members with each generation record

    def __init__(self, study: Study, settings: Settings) -> None:
        from pymoo.algorithms.moo.nsga2 import binary_tournament
        from pymoo.operators.crossover.sbx import SBX
        from pymoo.operators.mutation.pm import PM
        from pymoo.operators.sampling.rnd import FloatRandomSampling
        from pymoo.operators.selection.tournament import TournamentSelection
        from pymoo.core.population import Population

        from cosim_opt.optimisers.ties import StableRankAndCrowding

        self.study, self.seed, self.pop_size = study, settings.seed, settings.pop_size
        self.n_objectives, self.n_constraints = len(study.objectives), len(study.constraints)
        self.problem = pymoo_problem(study)
        self.selection = TournamentSelection(func_comp=binary_tournament)
        self.crossover = SBX(prob=settings.crossover_prob, eta=settings.crossover_eta, n_offsprings=1)
        self.mutation = PM(prob=1.0, prob_var=settings.mutation_prob_var, eta=settings.mutation_eta)
        self.survival = StableRankAndCrowding()  # tied designs in one order on every CPU (optimisers.ties)
        start = FloatRandomSampling().do(self.problem, self.pop_size,
                                         random_state=np.random.default_rng([self.seed, 0]))
        self.start = study.on_grid(np.asarray(start.get("X"), dtype=float))
        self.population = Population.empty()
        self.proposals = 0  # made so far
        self.started = 0  # of the random start, the designs handed out
        self.results = 0  # told so far
        self.infeasible = 0  # members that are
        self._told: set[bytes] = set()  # every design told (not saved: `resumed` rebuilds it)

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_told": set()}

    # -- the asynchronous driver's protocol (protocol.Asynchronous) ---------------------
    @property
    def start_size(self) -> int:
        return self.pop_size

    @property
    def record_size(self) -> int:
        """Evaluations per generation record: a population's worth, as the generational loop."""
        return self.pop_size

    def propose(self, q: int, pending: np.ndarray) -> tuple[np.ndarray, None]:
        """The next q designs while the rows of `pending` simulate (no prediction: None)."""
        self.proposals += 1
        rng = np.random.default_rng([self.seed, self.proposals])
        X = list(self.start[self.started:self.started + q])
        self.started += len(X)
        avoid = {_key(x) for x in np.asarray(pending, dtype=float)} | {_key(x) for x in X}  # and self._told
        while len(X) < q:
            x = self._random(rng) if self.results < 2 else self._offspring(rng, avoid)
            avoid.add(_key(x))
            X.append(x)
        return np.array(X, dtype=float).reshape(q, -1), None

    def told(self, e: Evaluation) -> None:
        """The (mu + 1) survival of the population and e (minimised)."""
        from pymoo.core.population import Population
        F, G = pymoo_values([e], self.n_objectives, self.n_constraints)
        arrived = Population.new("X", np.asarray(e.x, dtype=float)[None, :], "F", F, "G", G, "evaluation", [e])
        self.results += 1
        self._told.add(_key(e.x))
        feasible = bool(arrived[0].FEAS[0])
        if not feasible and self.infeasible == 0 and len(self.population) == self.pop_size:
            return  # the survival would drop it and leave the rest as they are
        self.infeasible += not feasible
        rng = np.random.default_rng([self.seed, self.results, 1])  # ties at the cut drawn by the result's number
        # every design feasible: no split by feasibility, which costs more than the ranking (ties.StableSplit)
        self.survival.all_feasible = not self.infeasible
        self.population = self.survival.do(self.problem, Population.merge(self.population, arrived),
                                           n_survive=self.pop_size, random_state=rng)
        if self.infeasible:
            self.infeasible = int(np.sum(~self.population.get("FEAS")))

    def order_ties(self, stable: bool) -> None:
        """Every run of it orders ties stably (it came after the order was recorded): nothing to switch."""

    def members(self) -> list[Evaluation]:
        """The population, as it was told (minimised)."""
        return list(self.population.get("evaluation"))

    def state(self) -> bytes:
        return pickle.dumps(self)

    def resumed(self, told: list[Evaluation]) -> None:
        self._told = {_key(e.x) for e in told}

    # -- the designs -------------------------------------------------------------------
    def _random(self, rng: np.random.Generator) -> np.ndarray:
        from pymoo.operators.sampling.rnd import FloatRandomSampling
        X = np.asarray(FloatRandomSampling().do(self.problem, 1, random_state=rng).get("X"), dtype=float)
        x: np.ndarray = self.study.on_grid(X)[0]
        return x

    def _offspring(self, rng: np.random.Generator, avoid: set[bytes]) -> np.ndarray:
        tournament = types.SimpleNamespace(tournament_type="comp_by_rank_and_crowding", random_state=rng)
        for _ in range(MAX_DRAWS):
            parents = self.selection.do(self.problem, self.population, 1, 2, algorithm=tournament, random_state=rng)
            child = self.crossover.do(self.problem, parents, random_state=rng)
            child = self.mutation.do(self.problem, child, random_state=rng)
            x: np.ndarray = self.study.on_grid(np.asarray(child.get("X"), dtype=float))[0]
            if _key(x) not in avoid and _key(x) not in self._told:
                break  # else a copy of a design told or in flight (a parent, when neither operator changed it)
        return x
