"""An optimisation run's settings: which algorithm, its population and operators, when it stops."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Settings:
    """NSGA-II as the paper runs it: population 120, crossover 0.9, mutation 0.1.

    algorithm: a name of optimisers.algorithms.ALGORITHMS (nsga2, the paper's, by default).
    generations None runs until the best hypervolume of the front improves by less than
    hv_tolerance (relative) over hv_window generations, at most max_generations;
    max_evaluations caps the designs evaluated (a generation that would pass it is not run).
    The paper's "mutation probability 0.1" is taken per variable (Deb's usual meaning):
    every offspring goes through polynomial mutation, each of its variables with 10 %.
    Every genetic algorithm uses the same population and operators. pop_size is also the
    most designs a run's result holds, for every algorithm. batch_size is the surrogate's
    designs per round (None: twice the workers, at least 4; on worker processes, where it
    proposes a design whenever one frees (optimisers.asynchronous), the evaluations of one
    generation record and the unit of its inner search's work), initial_designs its Sobol start,
    confidence > 0 makes it minimise the lower bound mean - confidence x std (rough FMUs).
    nsga2-async (the steady-state NSGA-II) takes batch_size as its designs per round on the
    runners that do not stream, and makes a generation record every pop_size evaluations.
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


@dataclass(frozen=True)
class SurrogateSettings:
    """The surrogate's own settings (optimisers.surrogate)."""

    batch_size: int = 8  # designs proposed per round
    initial_designs: int = 32  # the Sobol start
    inner_generations: int = 30  # of NSGA-II on the prediction, per round
    inner_pop_size: int = 100
    confidence: float = 0.0  # > 0: minimise the lower bound mean - confidence * std (rough FMUs)
    min_distance: float = 1e-3  # to any evaluated design, in the unit box
    max_conditioning: int = 1000
    max_fitting: int = 200
