"""Robust design: what is uncertain in a study (`Robustness`, the study file's [robust]) and
the worlds a design meets (its checks: problem.robust_checks; the statistics over them:
problem.statistics).

Each of `samples` worlds is a point of the unit cube, one dimension per [[robust.uncertain]]
entry, drawn by scipy.stats.qmc (scrambled Sobol', Latin hypercube) or numpy's default_rng
from `seed`, and mapped to a parameter's value by its scipy.stats distribution's ppf. The
points depend on the [robust] settings alone: every design meets the same worlds (common
random numbers), and a rerun gives the same numbers. A relative entry is a tolerance: its value
d applies as nominal x (1 + d) (a lognormal's, a positive factor, as nominal x d), the nominal
being the design's value of a design variable, else the fixed value, else the FMU's start.
The ISO 8608 signals named in `seeds` ("road": the [road]'s, else an input's name) are drawn
afresh in each world, from a seed that numpy's SeedSequence makes of (seed, sample, the
signal's own seed): wheels that shared a road keep sharing it, and a left and a right track
keep their own streams (problem.signals).

A design's row in a robust study's work is its design vector with the sample's index appended
([x..., s]): the Evaluator simulates sample s of x (`split_row`), and execution.robust gathers
the samples of a design into its statistics.
"""
from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import Any
from dataclasses import dataclass

import numpy as np

from cosim_opt.problem.signals import Input

METHODS = ("sobol", "lhs", "random")
# distribution -> its parameters, in the order scipy's frozen distribution is built from them
DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "normal": ("mean", "std"),
    "truncnormal": ("mean", "std", "low", "high"),
    "lognormal": ("median", "sigma"),
    "uniform": ("low", "high"),
    "triangular": ("low", "mode", "high"),
}
ROAD = "road"  # in `seeds`: the [road]'s iso8608 signals


@dataclass(frozen=True)
class Uncertain:
    """One FMU parameter's scatter: a distribution of its value (relative: of its deviation
    from the nominal), in every load case or in those named."""

    parameter: str
    distribution: str
    mean: float | None = None
    std: float | None = None
    low: float | None = None
    high: float | None = None
    mode: float | None = None
    median: float | None = None
    sigma: float | None = None
    relative: bool = False
    load_cases: tuple[str, ...] = ()

    def frozen(self) -> Any:
        """The scipy.stats distribution (of a checked entry). scipy.stats imported here, not with
        the module: it costs every process that loads a study ~0.45 s and ~40 MB, a robust one or not."""
        from scipy import stats
        m, s, lo, hi = self.mean, self.std, self.low, self.high
        if self.distribution == "normal":
            return stats.norm(loc=m, scale=s)
        if self.distribution == "truncnormal":
            assert m is not None and s is not None and lo is not None and hi is not None
            return stats.truncnorm((lo - m) / s, (hi - m) / s, loc=m, scale=s)
        if self.distribution == "lognormal":
            return stats.lognorm(s=self.sigma, scale=self.median)
        assert lo is not None and hi is not None
        if self.distribution == "uniform":
            return stats.uniform(loc=lo, scale=hi - lo)
        assert self.mode is not None
        return stats.triang(c=(self.mode - lo) / (hi - lo), loc=lo, scale=hi - lo)

    def applies_to(self, case: str | None) -> bool:
        """Whether it scatters in a load case (None: in every one)."""
        return not self.load_cases or case in self.load_cases

    def value(self, drawn: float, nominal: Callable[[str], float]) -> float:
        """The parameter's value in a world where its distribution gave `drawn`."""
        if not self.relative:
            return drawn
        base = nominal(self.parameter)
        return base * drawn if self.distribution == "lognormal" else base * (1.0 + drawn)


@dataclass(frozen=True)
class Robustness:
    """[robust]: every design is simulated in `samples` worlds drawn by `method` from `seed`;
    `uncertain`: the parameters that scatter; `seeds`: the iso8608 signals drawn afresh per world."""

    samples: int = 32
    method: str = "sobol"
    seed: int = 1
    seeds: tuple[str, ...] = ()
    uncertain: tuple[Uncertain, ...] = ()

    def drawn(self) -> np.ndarray:
        """Each world's draw of each uncertain entry (samples x entries), as its distribution gives it."""
        return _drawn(self)


@functools.cache
def _drawn(robust: Robustness) -> np.ndarray:
    u = unit_points(robust.samples, robust.method, robust.seed, len(robust.uncertain))
    columns = [entry.frozen().ppf(u[:, j]) for j, entry in enumerate(robust.uncertain)]
    return np.column_stack(columns) if columns else np.empty((robust.samples, 0))


def unit_points(samples: int, method: str, seed: int, dimensions: int) -> np.ndarray:
    """`samples` points of the open unit cube of `dimensions` (a row each)."""
    rng = np.random.default_rng(seed)
    if dimensions == 0:
        return np.empty((samples, 0))
    from scipy.stats import qmc
    if method == "sobol":  # robust_checks: samples a power of 2, where Sobol' points balance
        u = qmc.Sobol(dimensions, scramble=True, rng=rng).random(samples)
    elif method == "lhs":
        u = qmc.LatinHypercube(dimensions, rng=rng).random(samples)
    else:
        u = rng.random((samples, dimensions))
    tiny = np.finfo(float).eps  # a point on the cube's face is an infinite normal value
    return np.asarray(np.clip(u, tiny, 1.0 - tiny), dtype=float)


def sample_parameters(robust: Robustness, sample: int, case: str | None, nominal: Callable[[str], float]
                      ) -> dict[str, float]:
    """The uncertain parameters' values in world `sample` of load case `case` (None: those that
    scatter in every case)."""
    drawn = robust.drawn()[sample]
    return {entry.parameter: entry.value(float(drawn[j]), nominal)
            for j, entry in enumerate(robust.uncertain) if entry.applies_to(case)}


def sample_seed(robust: Robustness, sample: int, own_seed: int) -> int:
    """The seed of a signal whose own seed is `own_seed`, in world `sample`."""
    return int(np.random.SeedSequence([robust.seed, sample, own_seed]).generate_state(1)[0])


def varied_inputs(robust: Robustness, road_inputs: Sequence[str]) -> set[str]:
    """The FMU inputs whose iso8608 signal is drawn afresh per world (`road_inputs`: the [road]'s)."""
    return {*(road_inputs if ROAD in robust.seeds else ()), *(s for s in robust.seeds if s != ROAD)}


def sample_signals(robust: Robustness, sample: int, signals: Sequence[Input], varied: set[str]
                   ) -> tuple[Input, ...]:
    """The signals of world `sample`: each varied iso8608 one with its sample's seed."""
    return tuple(dataclasses.replace(s, seed=sample_seed(robust, sample, s.seed if s.seed is not None else 1))
                 if s.signal == "iso8608" and s.input in varied else s for s in signals)


def split_row(robust: Robustness | None, n_design: int, row: np.ndarray) -> tuple[np.ndarray, int | None]:
    """(design, sample) of a row of a robust study's work ([x..., s]); a plain design: (x, None)."""
    row = np.asarray(row, dtype=float)
    if robust is None or len(row) != n_design + 1:
        return row, None
    return row[:-1], int(row[-1])


def sample_rows(X: np.ndarray, samples: int) -> np.ndarray:
    """Every design's rows, sample after sample: [x..., s] for s in 0..samples-1."""
    X = np.asarray(X, dtype=float).reshape(len(X), -1)
    index = np.tile(np.arange(samples, dtype=float), len(X))[:, None]
    return np.hstack([np.repeat(X, samples, axis=0), index])
