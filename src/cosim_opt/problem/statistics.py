"""A robust design's objectives and constraints: statistics over its samples' values, each with
its standard error (problem.uncertainty says what the samples are).

An objective's or constraint's `statistic` (default "mean"), over the N samples' values v:
- mean: the sample mean; standard error s / sqrt(N) (s: the sample standard deviation, ddof 1);
- std: s; standard error s / sqrt(2 (N - 1)) (the normal approximation);
- mean_plus_std: mean + k s on the bad side (k = 2 unless given; for sense = "max", mean - k s);
  standard error s sqrt(1/N + k^2 / (2 (N - 1))) (mean and s independent, as for normal values);
- quantile: the q-quantile of the bad tail (numpy's linear quantile; for sense = "max" the
  (1 - q)-quantile), worst: the worst sample, cvar: the mean of the ceil((1 - q) N) worst samples;
  their standard errors: the standard deviation of the statistic over 1000 bootstrap resamples
  (numpy default_rng(1), the same for every design);
- probability (constraints only): p, the share of samples whose value lies outside [lower,
  upper]; the constraint holds when p <= max_probability, its violation (p - max_probability) /
  max_probability; its standard error: the half-width of the 95 % Wilson score interval / 1.96
  (not zero when no sample is outside).
The bad side of an objective is its sense's; of a constraint with one bound, beyond that bound
(robust_checks refuses the tail statistics on a constraint with two).

A design's time responses over its samples are shown as a band (`response_band`): at every output
and time, the median and the 5 % and 95 % percentiles of the samples (numpy's linear quantiles).
"""
from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from cosim_opt.problem.objectives import Constraint, Item, Objective
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import Study

STATISTICS = ("mean", "std", "mean_plus_std", "quantile", "worst", "cvar")
PROBABILITY = "probability"  # a chance constraint's
DEFAULT_K = 2.0
BOOTSTRAP_RESAMPLES = 1000
BOOTSTRAP_SEED = 1
Z95 = 1.959963984540054  # the normal distribution's 97.5 % point
BAND = (("median", 0.5), ("q05", 0.05), ("q95", 0.95))  # a response band's rows: (name, quantile)


def high_is_bad(item: Item) -> bool:
    """Whether an item's high values are its bad tail."""
    if isinstance(item, Objective):
        return item.sense != "max"
    return not (item.lower is not None and item.upper is None)


def statistic(values: np.ndarray, item: Item) -> float:
    """The item's statistic of its samples' values (along the last axis for several sets)."""
    return float(_statistic(np.asarray(values, dtype=float), item))


def _statistic(v: np.ndarray, item: Item) -> np.ndarray:
    return np.asarray(_of(v, item), dtype=float)


def _of(v: np.ndarray, item: Item) -> Any:
    name = item.statistic or "mean"
    high = high_is_bad(item)
    if name == "mean":
        return v.mean(axis=-1)
    if name == "std":
        return v.std(axis=-1, ddof=1)
    if name == "mean_plus_std":
        k = DEFAULT_K if item.k is None else item.k
        return v.mean(axis=-1) + (1.0 if high else -1.0) * k * v.std(axis=-1, ddof=1)
    ordered = np.sort(v, axis=-1) if high else -np.sort(-v, axis=-1)  # the worst last
    if name == "worst":
        return ordered[..., -1]
    q = item.q if item.q is not None else math.nan  # robust_checks: quantile and cvar need q
    if name == "quantile":
        return np.quantile(v, q if high else 1.0 - q, axis=-1)
    tail = max(1, math.ceil((1.0 - q) * v.shape[-1] - 1e-9))
    return ordered[..., -tail:].mean(axis=-1)


def standard_error(values: np.ndarray, item: Item) -> float:
    """The standard error of statistic(values, item), as the module's docstring states it."""
    v = np.asarray(values, dtype=float)
    n, name = len(v), item.statistic or "mean"
    s = float(v.std(ddof=1))
    if name == "mean":
        return s / math.sqrt(n)
    if name == "std":
        return s / math.sqrt(2.0 * (n - 1))
    if name == "mean_plus_std":
        k = DEFAULT_K if item.k is None else item.k
        return s * math.sqrt(1.0 / n + k * k / (2.0 * (n - 1)))
    return float(np.std(_statistic(v[bootstrap_resamples(n)], item), ddof=1))


@functools.cache
def bootstrap_resamples(n: int) -> np.ndarray:
    """The bootstrap's resamples of n values (a row of indices each): drawn once per n, as
    every design and statistic draws them alike (default_rng(BOOTSTRAP_SEED))."""
    resamples = np.random.default_rng(BOOTSTRAP_SEED).integers(0, n, size=(BOOTSTRAP_RESAMPLES, n))
    resamples.flags.writeable = False
    return resamples


def outside(values: np.ndarray, constraint: Constraint) -> np.ndarray:
    """Which samples' values lie outside the constraint's [lower, upper]."""
    v = np.asarray(values, dtype=float)
    beyond = np.zeros(v.shape, dtype=bool)
    if constraint.upper is not None:
        beyond |= v > constraint.upper
    if constraint.lower is not None:
        beyond |= v < constraint.lower
    return beyond


def wilson_error(p: float, n: int) -> float:
    """The 95 % Wilson score interval's half-width for a share p of n, over 1.96."""
    z2 = Z95 * Z95
    return math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / (1.0 + z2 / n)


def _value(values: np.ndarray, item: Item) -> float:
    """The item's statistic, a chance constraint's the share of samples outside its bounds."""
    if isinstance(item, Constraint) and item.statistic == PROBABILITY:
        return float(outside(values, item).mean())
    return statistic(values, item)


def _value_and_error(values: np.ndarray, item: Item) -> tuple[float, float]:
    value = _value(values, item)
    if isinstance(item, Constraint) and item.statistic == PROBABILITY:
        return value, wilson_error(value, len(values))
    return value, standard_error(values, item)


def violation(constraint: Constraint, value: float) -> float:
    """The normalised violation of a constraint's statistic (<= 0 satisfied)."""
    if constraint.statistic == PROBABILITY:
        assert constraint.max_probability is not None  # robust_checks
        return (value - constraint.max_probability) / constraint.max_probability
    return constraint.violation(value)


def summarise(study: Study, x: np.ndarray, samples: Sequence[Evaluation]) -> Evaluation:
    """A design's Evaluation from its samples' (in sample order): each objective's and
    constraint's statistic with its standard error (f_se, c_se), each load case's values the
    items' statistics there; the first failed sample fails the design, with its reason."""
    n = len(samples)
    seconds = float(sum(e.seconds for e in samples))
    worker = samples[-1].worker if samples else ""
    for s, e in enumerate(samples):
        if not e.ok:
            return Evaluation.failure(x, len(study.objectives), len(study.constraints), e.status,
                                      f"sample {s + 1} of {n}: {e.error}", seconds, e.worker, e.fmi)
    F = np.array([e.f for e in samples], dtype=float).reshape(n, -1)
    C = np.array([e.c for e in samples], dtype=float).reshape(n, -1)
    f, f_se = zip(*[_value_and_error(F[:, j], o) for j, o in enumerate(study.objectives)]) \
        if study.objectives else ((), ())
    c, c_se = zip(*[_value_and_error(C[:, j], k) for j, k in enumerate(study.constraints)]) \
        if study.constraints else ((), ())
    g = [violation(k, value) for k, value in zip(study.constraints, c)]
    items: dict[str, Item] = {**{o.name: o for o in study.objectives}, **{k.name: k for k in study.constraints}}
    # a load case's values are the statistics alone: their errors (a bootstrap each) are not reported
    cases = {case: {name: _value(np.array([e.cases[case][name] for e in samples]), items[name])
                    for name in values if name in items}
             for case, values in samples[0].cases.items()}
    return Evaluation(np.array(x, dtype=float), np.array(f, dtype=float), "ok", None, seconds, worker,
                      np.array(g, dtype=float), np.array(c, dtype=float), cases,
                      f_se=np.array(f_se, dtype=float), c_se=np.array(c_se, dtype=float))


def described(item: Item) -> str:
    """An item's statistic, for a reader: 'mean', 'mean + 2 std', 'quantile 0.95', 'P(outside) <= 0.01'."""
    name = item.statistic or "mean"
    if name == "mean_plus_std":
        k = DEFAULT_K if item.k is None else item.k
        return f"mean {'+' if high_is_bad(item) else '-'} {k:g} std"
    if name in ("quantile", "cvar"):
        return f"{name} {item.q:g}"
    if isinstance(item, Constraint) and name == PROBABILITY:
        return f"P(outside its bounds) <= {item.max_probability:g}"
    return name


def response_band(samples: np.ndarray) -> np.ndarray:
    """The band of a design's responses: samples (N samples x outputs x times) -> (3 x outputs x
    times), the median, then the 5 % and the 95 % percentile of each output at each time (BAND)."""
    return np.quantile(np.asarray(samples, dtype=float), [q for _, q in BAND], axis=0)


def short(item: Item) -> str:
    """An item's statistic in a few characters, for an axis label: 'mean', 'std', 'mean+2std',
    'q95', 'worst', 'CVaR95', 'P'."""
    name = item.statistic or "mean"
    if name == "mean_plus_std":
        k = DEFAULT_K if item.k is None else item.k
        return f"mean{'+' if high_is_bad(item) else '-'}{k:g}std"
    if name in ("quantile", "cvar"):
        return f"{'q' if name == 'quantile' else 'CVaR'}{100 * (item.q or 0.0):g}"
    return "P" if name == PROBABILITY else name


def backing(study: Study) -> str:
    """What backs a robust study's numbers, in a sentence for its report."""
    assert study.robust is not None
    r = study.robust
    every: list[Item] = [*study.objectives, *study.constraints]
    items = ", ".join(f"{i.name} {described(i)}" for i in every)
    return (f"Each value is a statistic over the same {r.samples} samples ({r.method}, seed {r.seed}) of "
            f"every design: {items}; their standard errors are pareto.csv's <name>_se columns.")
