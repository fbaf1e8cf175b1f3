"""A design of experiments: the study's design box sampled (Latin hypercube, scrambled Sobol',
full factorial), every design simulated, and doe.csv with their values. The campaign's
lifecycle (start, resume, report) is the analyses' one, in campaigns.sensitivity."""
from __future__ import annotations

import csv
import io
import warnings

import numpy as np

from cosim_opt.campaigns.meta import Plan
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import Study

METHODS = ("lhs", "sobol", "factorial")


def factorial_levels(samples: int, variables: int) -> int:
    """The most levels per variable with levels^variables <= samples (at least 2)."""
    levels = max(2, int(np.floor(samples ** (1.0 / variables) + 1e-9)))
    while levels > 2 and levels ** variables > samples:  # the float root may round up
        levels -= 1
    return levels


def simulations(plan: Plan, variables: int) -> int:
    """How many designs the plan samples, computed without sampling them (at most, for a
    factorial over a discrete variable with fewer whole values than levels)."""
    return factorial_levels(plan.samples, variables) ** variables if plan.method == "factorial" else plan.samples


def sample(study: Study, plan: Plan) -> np.ndarray:
    """The plan's designs, one a row (deterministic given the seed: a resume draws the same).
    A discrete variable is drawn over its box widened by half a step, then rounded (each of its
    values equally likely); a factorial gives it at most its whole values as levels."""
    low, high = study.sampling_box()
    d = len(low)
    if plan.method == "lhs":
        from SALib.sample import latin
        problem = {"num_vars": d, "names": [v.parameter for v in study.design_variables],
                   "bounds": [[lo, hi] for lo, hi in zip(low, high)]}
        return study.on_grid(latin.sample(problem, plan.samples, seed=plan.seed))
    if plan.method == "sobol":
        from scipy.stats import qmc
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # balance: a non-power-of-2 size is the user's choice
            unit = qmc.Sobol(d, scramble=True, seed=plan.seed).random(plan.samples)
        return study.on_grid(low + unit * (high - low))
    levels = factorial_levels(plan.samples, d)  # full factorial: levels^d <= samples
    low, high = study.bounds()
    axes = [np.unique(np.rint(np.linspace(lo, hi, levels))) if discrete else np.linspace(lo, hi, levels)
            for lo, hi, discrete in zip(low, high, study.discrete_columns())]
    return np.array(np.meshgrid(*axes, indexing="ij")).reshape(d, -1).T


def csv_text(study: Study, names: list[str], X: np.ndarray, evaluations: list[Evaluation]) -> str:
    """doe.csv: every design's variables, its outputs `names`, status and error."""
    f = io.StringIO(newline="")
    w = csv.writer(f)
    w.writerow([*(d.parameter for d in study.design_variables), *names, "status", "error"])
    for x, e in zip(X, evaluations):
        w.writerow([*(d.text(v) for d, v in zip(study.design_variables, x)),
                    *(repr(float(v)) for v in np.concatenate([e.f, e.c])),
                    e.status, (e.error or "")[:200]])
    return f.getvalue()
