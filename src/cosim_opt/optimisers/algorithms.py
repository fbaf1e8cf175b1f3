"""Every algorithm a run may use, by name, with what each needs: the one table the command
line's choices, the settings check and the loop read.

- nsga2 (the paper's), nsga3, unsga3, smsemoa, agemoea, spea2, rvea: pymoo 0.6.2's genetic
  algorithms (pymoo's agemoea needs numba, an optional package); each handles constraints (feasible designs first, the infeasible by their
  violation), so a failed design is a constraint violation (genetic.FAILED_VIOLATION).
- moead: pymoo's MOEA/D (ParallelMOEAD: a whole generation asked at once) handles no
  constraints; a study with constraints is refused, naming the algorithms that can, and a
  failed design is told as genetic.FAILED_OBJECTIVE in every objective (worse than any design
  that simulated, so the first successful offspring in its neighbourhood replaces it).
- surrogate: Gaussian-process models propose each batch (surrogate.py); it handles
  constraints and failed designs itself.
- nsga2-async: the asynchronous steady-state NSGA-II (steady_state.py), pymoo's operators and
  survival one offspring at a time, run by the asynchronous driver on every runner; constraints
  and failed designs as the genetic algorithms.

nsga3, unsga3, rvea and moead need reference directions: pop_size of them, spread by Riesz
energy (seeded), so their population is pop_size for any number of objectives; rvea and moead
need at least two objectives. Every genetic algorithm uses the same SBX crossover and
polynomial mutation (Settings).

A resumed run's algorithm is its last saved state, asked and told the generations stored
since again (`continued`); a state that cannot be loaded (another pymoo, another cosim-opt)
is rebuilt by `replay`: the algorithm from its seed, told the stored evaluations of every
generation again.

Tied designs are ordered by stable sorts, the same on every CPU (ties.py: pymoo's quicksort
is unstable and numpy runs it with the CPU's SIMD kernels); a run stored before that order
was recorded replays its generations with pymoo's order and its stored members, and goes on
with the stable one (`continued`).

Every algorithm minimises: it is told the study's minimisation view (pareto.minimised).
"""
from __future__ import annotations

import copy
import importlib.util
import pickle
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from cosim_opt.errors import CosimOptError
from cosim_opt.optimisers import stopping
from cosim_opt.optimisers.genetic import PymooAlgorithm, discrete_repair, pymoo_problem
from cosim_opt.optimisers.pareto import MAX_OBJECTIVES, minimised
from cosim_opt.optimisers.protocol import Algorithm, Store
from cosim_opt.optimisers.recorded import Recorded
from cosim_opt.optimisers.settings import Settings, batch_size_for
from cosim_opt.optimisers.steady_state import SteadyStateNSGA2
from cosim_opt.optimisers.settings import SurrogateSettings
from cosim_opt.optimisers.surrogate import Surrogate
from cosim_opt.problem.study import Study


@dataclass(frozen=True)
class AlgorithmInfo:
    summary: str  # for --help
    build: Callable[[np.ndarray | None, dict[str, Any]], Any] | None  # (reference directions, operators) -> pymoo
    reference_directions: bool = False
    constraints: bool = True  # handles constraints (else: studies with constraints are refused)
    min_objectives: int = 1
    requires: str | None = None  # a package pymoo needs for it, not installed with cosim-opt
    discrete: bool = True  # keeps discrete design variables on their grid (else: such studies are refused)
    streams_only: bool = False  # proposes a design whenever a worker frees, on every runner (asynchronous.py)


def _nsga2(ref_dirs: np.ndarray | None, operators: dict[str, Any]) -> Any:
    from cosim_opt.optimisers.ties import NSGA2Told
    return NSGA2Told(**operators)


def _nsga3(ref_dirs: np.ndarray | None, operators: dict[str, Any]) -> Any:
    from pymoo.algorithms.moo.nsga3 import NSGA3
    return NSGA3(ref_dirs=ref_dirs, **operators)


def _unsga3(ref_dirs: np.ndarray | None, operators: dict[str, Any]) -> Any:
    from pymoo.algorithms.moo.unsga3 import UNSGA3
    return UNSGA3(ref_dirs=ref_dirs, **operators)


def _smsemoa(ref_dirs: np.ndarray | None, operators: dict[str, Any]) -> Any:
    from pymoo.algorithms.moo.sms import SMSEMOA
    return SMSEMOA(**operators)


def _agemoea(ref_dirs: np.ndarray | None, operators: dict[str, Any]) -> Any:
    from pymoo.algorithms.moo.age import AGEMOEA
    return AGEMOEA(**operators)


def _spea2(ref_dirs: np.ndarray | None, operators: dict[str, Any]) -> Any:
    from pymoo.algorithms.moo.spea2 import SPEA2
    return SPEA2(**operators)


def _rvea(ref_dirs: np.ndarray | None, operators: dict[str, Any]) -> Any:
    from pymoo.algorithms.moo.rvea import RVEA
    return RVEA(ref_dirs=ref_dirs, **operators)


def _moead(ref_dirs: np.ndarray | None, operators: dict[str, Any]) -> Any:
    from pymoo.algorithms.moo.moead import ParallelMOEAD
    # one member per direction; its own duplicate elimination (none: a neighbourhood may take a design twice)
    operators = {k: v for k, v in operators.items() if k not in ("pop_size", "eliminate_duplicates")}
    return ParallelMOEAD(ref_dirs=ref_dirs, **operators)


ALGORITHMS: dict[str, AlgorithmInfo] = {
    "nsga2": AlgorithmInfo("NSGA-II, the paper's (default)", _nsga2),
    "nsga3": AlgorithmInfo("NSGA-III, reference directions", _nsga3, reference_directions=True),
    "unsga3": AlgorithmInfo("unified NSGA-III (tournament by rank)", _unsga3, reference_directions=True),
    "smsemoa": AlgorithmInfo("SMS-EMOA, hypervolume contributions", _smsemoa),
    "agemoea": AlgorithmInfo("AGE-MOEA, the front's estimated geometry (needs numba)", _agemoea,
                             requires="numba"),
    "spea2": AlgorithmInfo("SPEA2, strength Pareto", _spea2),
    "rvea": AlgorithmInfo("RVEA, reference vectors (at least 2 objectives)", _rvea, reference_directions=True,
                          min_objectives=2),
    "moead": AlgorithmInfo("MOEA/D, decomposition (no constraints; at least 2 objectives)", _moead,
                           reference_directions=True, constraints=False, min_objectives=2),
    "surrogate": AlgorithmInfo("Gaussian-process models propose each batch, for FMUs costing seconds a "
                               "simulation", None, discrete=False),
    "nsga2-async": AlgorithmInfo("asynchronous steady-state NSGA-II: an offspring the moment a worker frees, "
                                 "each result inserted as it arrives (many workers, uneven simulation times)",
                                 None, streams_only=True),
}
NAMES = tuple(ALGORITHMS)


def proposes_generations(name: str) -> bool:
    """Whether the algorithm asks whole generations of pop_size (the GAs), not batches."""
    return name in ALGORITHMS and ALGORITHMS[name].build is not None


def streams_only(name: str) -> bool:
    """Whether the algorithm proposes a design at a time whenever a worker frees, on every
    runner (the asynchronous driver runs it from its first design on)."""
    return name in ALGORITHMS and ALGORITHMS[name].streams_only


def evolves_population(name: str) -> bool:
    """Whether the algorithm evolves a population of pop_size (a budget below it is refused)."""
    return proposes_generations(name) or streams_only(name)


def problems_with(settings: Settings, study: Study | None = None) -> list[str]:
    """What keeps the settings' algorithm from running (on the study, when given): one line each."""
    info = ALGORITHMS.get(settings.algorithm)
    if info is None:
        return []  # the name itself is the settings check's to report
    problems = []
    if info.requires is not None and importlib.util.find_spec(info.requires) is None:
        problems.append(f"algorithm = {settings.algorithm!r} needs the package {info.requires}, which is not "
                        f"installed: pip install {info.requires}, or choose another algorithm")
    if study is not None and study.constraints and not info.constraints:
        can = ", ".join(n for n, i in ALGORITHMS.items() if i.constraints)
        problems.append(f"algorithm = {settings.algorithm!r} handles no constraints and the study has "
                        f"{len(study.constraints)}: choose one that does ({can})")
    discrete = [d.parameter for d in study.design_variables if d.discrete] if study is not None else []
    if discrete and not info.discrete:
        problems.append(f"algorithm = {settings.algorithm!r} models a continuous design box and the study's "
                        f"{', '.join(discrete)} take whole numbers only: choose nsga2 (or another genetic "
                        "algorithm), which keeps every design on their grid")
    if study is not None and len(study.objectives) > MAX_OBJECTIVES:
        problems.append(f"the study has {len(study.objectives)} objectives; an optimisation takes at most "
                        f"{MAX_OBJECTIVES}: its report names each objective's best design by a letter (A-Y, the "
                        "trade-off Z), and the hypervolume that stops a run and cuts its front grows steeply "
                        "costlier with each objective. Combine some into derived objectives or make them "
                        "constraints (cosim-opt doe and sensitivity take any number)")
    if study is not None and len(study.objectives) < info.min_objectives:
        problems.append(f"algorithm = {settings.algorithm!r} needs at least {info.min_objectives} objectives "
                        f"and the study has {len(study.objectives)}: choose nsga2")
    return problems


def new_algorithm(study: Study, settings: Settings, stable_ties: bool = True) -> Algorithm:
    """The settings' algorithm, set up for the study, with the ask/tell of the optimise loop;
    a genetic one (the surrogate's inner NSGA-II) orders tied designs stably (ties.py) unless
    `stable_ties` is False (pymoo's own order, for the replay of a run stored before the order
    was recorded)."""
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM

    from cosim_opt.optimisers.duplicates import SortedDuplicates

    info = ALGORITHMS.get(settings.algorithm)
    if info is None:
        raise CosimOptError(f"unknown algorithm {settings.algorithm!r}: choose one of {', '.join(NAMES)}")
    problems = problems_with(settings, study)
    if problems:
        raise CosimOptError("; ".join(problems))
    if info.streams_only:
        raise TypeError(f"{settings.algorithm} has no ask/tell: the asynchronous driver runs it (new_steady_state)")
    n_obj, n_constr = len(study.objectives), len(study.constraints)
    if info.build is None:
        xl, xu = study.bounds()
        return Surrogate(xl, xu, n_obj, n_constr, settings.seed,
                         SurrogateSettings(batch_size=settings.batch_size or batch_size_for(1),
                                           initial_designs=settings.initial_designs,
                                           confidence=settings.confidence), stable_ties=stable_ties)
    operators = dict(pop_size=settings.pop_size,
                     crossover=SBX(prob=settings.crossover_prob, eta=settings.crossover_eta),
                     mutation=PM(prob=1.0, prob_var=settings.mutation_prob_var, eta=settings.mutation_eta),
                     eliminate_duplicates=SortedDuplicates())
    if study.discrete_columns().any():  # only then: an all-Real study's runs stay as they were
        operators["repair"] = discrete_repair(study)
    built = info.build(reference_directions(n_obj, settings) if info.reference_directions else None, operators)
    # a copy, as pymoo's minimize makes: some pymoo defaults are one instance shared by every
    # algorithm of a process and hold state (SPEA2's survival keeps its normalisation), so a
    # second run in a process would not repeat the first
    algorithm = copy.deepcopy(built)
    algorithm.setup(pymoo_problem(study, constrained=info.constraints), seed=settings.seed,
                    termination=("n_gen", settings.generations or settings.max_generations))
    wrapped = PymooAlgorithm(algorithm, n_obj, n_constr)
    if stable_ties:
        wrapped.order_ties(True)
    return wrapped


def new_steady_state(study: Study, settings: Settings) -> SteadyStateNSGA2:
    """The steady-state NSGA-II (nsga2-async), set up for the study."""
    problems = problems_with(settings, study)
    if problems:
        raise CosimOptError("; ".join(problems))
    return SteadyStateNSGA2(study, settings)


def reference_directions(n_objectives: int, settings: Settings) -> np.ndarray:
    """One direction per member, spread by Riesz energy (any number of objectives), seeded."""
    from pymoo.util.ref_dirs import get_reference_directions
    if n_objectives == 1:
        return np.ones((1, 1))
    return np.asarray(get_reference_directions("energy", n_objectives, settings.pop_size, seed=settings.seed))


def restore(state: bytes, study: Study) -> Algorithm:
    """The algorithm saved in `state`; raises whatever pickle raises when it cannot be read."""
    from pymoo.core.algorithm import Algorithm as PymooBase
    algorithm = pickle.loads(state)
    if isinstance(algorithm, PymooBase):  # a run of an earlier version saved pymoo's own object
        return PymooAlgorithm(algorithm, len(study.objectives), len(study.constraints))
    if not callable(getattr(algorithm, "ask", None)):
        raise TypeError(f"a {type(algorithm).__name__}, not an algorithm")
    restored: Algorithm = algorithm  # unpickled: whatever has ask, tell and the rest (protocol.Algorithm)
    return restored


def continued(study: Study, settings: Settings, store: Store) -> Algorithm:
    """The run's algorithm as its last generation left it: a new one for a new run; else its
    last saved state (loop.optimise saves one every few seconds) brought up to the last stored
    generation by replaying those since; else, when none loads, every stored generation
    replayed from the seed.

    A genetic algorithm orders tied designs stably from the generation the store records
    (store.stable_ties_from: 1 for every run since the order was recorded). A store without
    the record was made by pymoo's own order: its generations are replayed with it, and it
    goes on with the stable one from its next generation, which is recorded, so that every
    later resume replays it the same way."""
    history = store.history()
    saved = store.last_algorithm()
    if not history:
        store.set_stable_ties_from(1)
        return new_algorithm(study, settings)  # a state without generations (deleted: damaged) is not used
    recorded_from = store.stable_ties_from()
    stable_from = len(history) + 1 if recorded_from is None else recorded_from
    if saved is None or saved[0] > len(history):
        algorithm = replay(study, settings, store, "none saved", stable_from)
    else:
        generation, state = saved
        try:
            restored = restore(state, study)
        except Exception as error:  # another pymoo or cosim-opt wrote it: rebuild it from the evaluations
            algorithm = replay(study, settings, store, f"{type(error).__name__}: {error}", stable_from)
        else:
            restored.resumed(minimised(study, store.evaluations(before_generation=generation + 1)))
            algorithm = replayed(restored, generation, study, settings, store, stable_from,
                                 f"replaying {settings.algorithm} from its state saved after generation "
                                 f"{generation}")
    if recorded_from is None:
        store.set_stable_ties_from(stable_from)
    return algorithm


def replay(study: Study, settings: Settings, store: Store, why: str, stable_from: int) -> Algorithm:
    """The algorithm from its seed, asked and told every stored generation again."""
    return replayed(new_algorithm(study, settings, stable_ties=stable_from <= 1), 0, study, settings, store,
                    stable_from, f"the optimiser's saved state cannot be read ({why}), and replaying "
                    f"{settings.algorithm} from seed {settings.seed}")


def replayed(algorithm: Algorithm, after: int, study: Study, settings: Settings, store: Store,
             stable_from: int, replaying: str) -> Algorithm:
    """The algorithm as it was after generation `after`, asked and told the stored generations
    since: what it asks is deterministic, so every design is in the store (to within a few
    ulps on another CPU: recorded.py) and none is simulated again (`replaying`: how it came to
    be, for the message when one is missing). A genetic algorithm orders ties as each
    generation was made (stably from `stable_from`) and keeps the members the store holds for
    it: on another CPU pymoo's own order may keep others of equally crowded designs."""
    history = store.history()
    rule = stopping.rule_for(settings)
    recorded = Recorded(store)  # another CPU asks for designs a few ulps off the stored ones
    for g in range(after, len(history)):
        allowance = rule.allowance(history[:g])
        algorithm.order_ties(stable=g + 1 >= stable_from)  # before the ask: the surrogate's inner search is in it
        X = algorithm.ask(None if np.isinf(allowance) else int(allowance))
        found = recorded.known(X)
        if len(X) == 0 or len(found) < len(X):
            raise CosimOptError(
                f"{replaying} asks in generation {g + 1} for {len(X) - len(found)} of {len(X)} designs "
                f"the store does not hold, {_CANNOT_CONTINUE}")
        algorithm.tell(minimised(study, [found[i] for i in range(len(X))]))
        members = store.population_of(g + 1)
        if isinstance(algorithm, PymooAlgorithm) and len(members) and not algorithm.take_members(members):
            raise CosimOptError(f"{replaying} keeps in generation {g + 1} designs other than the members the "
                                f"store holds, {_CANNOT_CONTINUE}")
    algorithm.order_ties(stable=True)
    return algorithm


_CANNOT_CONTINUE = ("so the run cannot continue as it began: resume it with the pymoo and cosim-opt versions it "
                    "was started with, or start a new run")
