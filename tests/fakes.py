"""In-memory fakes of the seams, for the fast tests: the run store's part the ask/tell loop uses,
a runner that evaluates a pymoo test problem instead of simulating (the execution seam), and a
model without an FMU under the Evaluator (the model runner seam)."""
from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

import numpy as np
from pymoo.core.problem import Problem

from cosim_opt.fmi.model import Grid, Variable
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.records import Evaluation, Generation


class FakeStore:
    """The run store's part the loop uses (protocol.Store), in memory; like the run store it
    keeps only the last generation's algorithm state."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, Evaluation]] = []
        self.records: list[Generation] = []
        self.state: bytes | None = None
        self.state_generation = 0  # the generation `state` is of
        self.population = np.empty(0)
        self.populations: dict[int, np.ndarray] = {}  # generation -> its members
        self.scale: np.ndarray | None = None
        self.ties_from: int | None = None

    def history(self) -> list[Generation]:
        return list(self.records)

    def last_algorithm(self) -> tuple[int, bytes] | None:
        return None if self.state is None else (self.state_generation, self.state)

    def evaluations(self, before_generation: int | None = None) -> list[Evaluation]:
        return [e for g, e in self.rows if before_generation is None or g < before_generation]

    def known(self, X: np.ndarray) -> dict[int, Evaluation]:
        index = {np.asarray(e.x, float).tobytes(): e for _, e in self.rows}
        return {i: index[x.tobytes()] for i, x in enumerate(np.asarray(X, float)) if x.tobytes() in index}

    def add_evaluation(self, generation: int, e: Evaluation) -> None:
        self.rows.append((generation, e))

    def add_evaluations(self, generation: int, evaluations) -> None:
        self.rows.extend((generation, e) for e in evaluations)

    def save_generation(self, record: Generation, population: np.ndarray, algorithm: bytes | None) -> None:
        self.records.append(record)
        self.population = self.populations[record.number] = population
        if algorithm is not None:
            self.state, self.state_generation = algorithm, record.number

    def hv_scale(self) -> np.ndarray | None:
        return self.scale

    def set_hv_scale(self, scale: np.ndarray) -> None:
        self.scale = scale

    def population_of(self, generation: int) -> np.ndarray:
        return self.populations.get(generation, np.empty((0, 0)))

    def stable_ties_from(self) -> int | None:
        return self.ties_from

    def set_stable_ties_from(self, generation: int) -> None:
        self.ties_from = generation


class FakeProposalStore(FakeStore):
    """FakeStore with the asynchronous surrogate's proposals (protocol.ProposalStore)."""

    def __init__(self) -> None:
        super().__init__()
        self.recorded: list = []  # protocol.Proposal, in order
        self.proposal_state: tuple[int, bytes] | None = None
        self.responses: dict[bytes, dict] = {}  # design -> its time responses

    def add_proposal(self, proposal, state: bytes | None) -> None:
        self.recorded = [p for p in self.recorded if p.number != proposal.number] + [proposal]
        if state is not None:
            self.proposal_state = (proposal.number, state)

    def proposals(self) -> list:
        return list(self.recorded)

    def last_proposal_state(self) -> tuple[int, bytes] | None:
        return self.proposal_state

    def add_responses(self, x: np.ndarray, responses: dict, outputs: dict) -> None:
        self.responses[np.asarray(x, float).tobytes()] = responses

    def keep_responses(self, X: np.ndarray) -> None:
        keep = {np.asarray(x, float).tobytes() for x in X}
        self.responses = {k: v for k, v in self.responses.items() if k in keep}


class Killed(Exception):
    """A run killed by a test (FakeRunner's kill_after, killed_after)."""


def killed_after(generation: int) -> Callable[[Generation, Settings], None]:
    """An on_generation of optimise that kills the run once `generation` is recorded."""
    def on_generation(record: Generation, settings: Settings) -> None:
        if record.number == generation:
            raise Killed
    return on_generation


class FakeRunner:
    """Evaluates a pymoo test problem, or a function of the design matrix giving its objectives
    (a row each), in blocking batches; `broken(x)` marks designs that come back with inf
    objectives; `kill_after`: raise Killed once that many designs are simulated (a kill
    mid-batch, the evaluations before it delivered)."""

    name = "fake"
    live_workers = 1

    def __init__(self, problem: Problem | Callable[[np.ndarray], np.ndarray], broken=None, constraint=None,
                 kill_after: int | None = None) -> None:
        self.problem, self.broken, self.constraint = problem, broken, constraint
        self.kill_after = kill_after
        self.simulated: list[np.ndarray] = []

    def evaluate(self, X: np.ndarray, on_result, settle=None) -> None:
        problem = self.problem
        F = problem.evaluate(X, return_values_of=["F"]) if isinstance(problem, Problem) else problem(X)
        for i, (x, f) in enumerate(zip(X, F)):
            if len(self.simulated) == self.kill_after:
                raise Killed
            self.simulated.append(x)
            if self.broken is not None and self.broken(x):
                f = np.full(len(f), np.inf)
            g = np.array([self.constraint(f)]) if self.constraint is not None else np.zeros(0)
            on_result(i, Evaluation(np.array(x, float), np.array(f, float), "ok", None, 0.0, "fake", g, g))

    def close(self) -> None:
        pass


def tunable(names: Iterable[str], start: str, unit: str = "") -> dict[str, Variable]:
    """Tunable real parameters, each of the start value `start`, as a model description lists them."""
    return {name: Variable(name, i, "parameter", "tunable", "Real", unit, start, None, None, None)
            for i, name in enumerate(names)}


# the outputs' samples (a column each) at the output times t, of the parameter values given
Law = Callable[[np.ndarray, dict[str, float], list[str]], np.ndarray]


class FakeModel:
    """A model runner without an FMU (fmi.models.ModelRunner as the Evaluator and the study's
    checks use it: variables, simulate, step_problems, sources): each simulation's outputs are
    `law(t, values, outputs)`, values the parameters it is given over the variables' start
    values. It remembers the parameters of every simulation; without a law it must never simulate."""

    sources: dict[str, str] = {}  # a system's connections: none

    def __init__(self, variables: Mapping[str, Variable], law: Law | None = None) -> None:
        self.variables, self.law = dict(variables), law
        self.simulated: list[dict[str, float]] = []
        self.closed = False

    def step_problems(self, step_s: float) -> list[str]:
        return []

    def simulate(self, *, grid: Grid, parameters: dict[str, float], outputs: list[str], **_: object) -> np.ndarray:
        assert self.law is not None, "this model is not to be simulated"
        self.simulated.append(dict(parameters))
        start = {n: float(v.start) for n, v in self.variables.items() if v.start is not None}
        return self.law(grid.output_times, {**start, **parameters}, outputs)

    def close(self) -> None:
        self.closed = True
