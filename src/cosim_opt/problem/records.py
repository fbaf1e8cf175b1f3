"""The records that pass between the layers: one design's evaluation, one generation's
summary, one simulation's sampled outputs. Plain frozen data, imported by the problem,
the runners, the optimiser and the store alike."""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

STATUSES = ("ok", "failed", "timeout")


@dataclass(frozen=True)
class FmiFailure:
    """Which FMI call failed, with which status, at which simulated time, and the FMU's log
    (function, status and time are None for a failure that is no FMI call's, e.g. NaN outputs)."""

    function: str | None = None
    status: str | None = None
    time_s: float | None = None
    log: tuple[str, ...] = ()


@dataclass(frozen=True)
class Evaluation:
    """One design's outcome.

    f: objectives; c: each constraint's worst value over its load cases (the metric's own
    unit); g: each constraint's normalised violation (<= 0 satisfied), what the optimiser
    sees; cases: load case -> {objective or constraint name: that case's metric value}.
    All NaN (cases empty) unless status is ok, and all finite when it is (a simulation that
    overflows them is a failure: evaluator.combine). A failure is its status, error and fmi
    record, never a value of g.
    """

    x: np.ndarray
    f: np.ndarray
    status: str
    error: str | None
    seconds: float
    worker: str = ""
    g: np.ndarray = field(default_factory=lambda: np.empty(0))
    c: np.ndarray = field(default_factory=lambda: np.empty(0))
    cases: dict[str, dict[str, float]] = field(default_factory=dict)
    fmi: FmiFailure | None = None
    # load case -> the samples of the outputs it read (a row each, evaluator.case_outputs' order),
    # when the evaluation was asked to keep them (Evaluator.evaluate); never stored with it
    responses: dict[str, np.ndarray] | None = None
    # a robust study's design: the standard error of each objective's and constraint's statistic
    # (problem.statistics); empty otherwise
    f_se: np.ndarray = field(default_factory=lambda: np.empty(0))
    c_se: np.ndarray = field(default_factory=lambda: np.empty(0))

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def feasible(self) -> bool:
        return self.ok and bool(np.all(self.g <= 0))

    @functools.cached_property
    def succeeded(self) -> bool:
        """Simulated, with finite objectives and constraints: something an optimiser may learn
        from (optimisers.pareto.succeeded). Asked of every evaluation four or five times in a
        run's head node: computed once (math over Python floats, several times faster than
        numpy's calls on a few values)."""
        return self.ok and all(map(math.isfinite, np.asarray(self.f).tolist())) and \
            all(map(math.isfinite, np.asarray(self.g).tolist()))

    @classmethod
    def failure(cls, x: np.ndarray, n_objectives: int, n_constraints: int, status: str, error: str,
                seconds: float = 0.0, worker: str = "", fmi: FmiFailure | None = None) -> "Evaluation":
        return cls(np.array(x, dtype=float), np.full(n_objectives, np.nan), status, error, seconds, worker,
                   np.full(n_constraints, np.nan), np.full(n_constraints, np.nan), fmi=fmi)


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
    model_error: float | None = None  # the surrogate's, on this generation's designs


@dataclass(frozen=True)
class Response:
    """Sampled outputs of one simulation: times (n,) and one array per variable name."""

    times: np.ndarray
    outputs: dict[str, np.ndarray]
