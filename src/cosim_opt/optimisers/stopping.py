"""When a run stops: small rules, combined, each asked one question of the history so far.

The question: how many designs may the next generation evaluate? 0 stops the run; inf has
no limit. An algorithm whose next generation would pass the limit asks for none (a
generation is not split), which stops the run too.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.records import Generation


class Rule(Protocol):
    def allowance(self, history: list[Generation]) -> float:
        """Designs the next generation may evaluate: 0 stops, math.inf is no limit."""
        ...


@dataclass(frozen=True)
class MaxGenerations:
    limit: int

    def allowance(self, history: list[Generation]) -> float:
        return math.inf if len(history) < self.limit else 0


@dataclass(frozen=True)
class MaxEvaluations:
    limit: int

    def allowance(self, history: list[Generation]) -> float:
        return max(0, self.limit - (history[-1].evaluations if history else 0))


@dataclass(frozen=True)
class HypervolumeStalled:
    """The best hypervolume seen improved by less than `tolerance` (relative) over `window` generations.

    The best so far, not the current value: once the whole population is non-dominated,
    crowding truncation makes the current hypervolume jitter, which would stop a run early.
    """

    window: int
    tolerance: float

    def allowance(self, history: list[Generation]) -> float:
        return 0 if self.stalled(history) else math.inf

    def stalled(self, history: list[Generation]) -> bool:
        if len(history) <= self.window:
            return False
        best = np.maximum.accumulate([g.hypervolume for g in history])
        return bool(best[-1] > 0 and (best[-1] - best[-1 - self.window]) / best[-1] < self.tolerance)


@dataclass(frozen=True)
class AnyOf:
    """Stops when any of its rules does; allows the least any of them allows."""

    rules: tuple[Rule, ...]

    def allowance(self, history: list[Generation]) -> float:
        return min((r.allowance(history) for r in self.rules), default=math.inf)

    def converged(self, history: list[Generation]) -> bool:
        """Did a convergence rule (not a limit) stop it?"""
        return any(isinstance(r, HypervolumeStalled) and r.stalled(history) for r in self.rules)


def rule_for(settings: Settings) -> AnyOf:
    """The settings' rule: exactly `generations`, or until stalled at most `max_generations`;
    within `max_evaluations`."""
    rules: list[Rule] = [MaxGenerations(settings.generations or settings.max_generations)]
    if settings.generations is None:
        rules.append(HypervolumeStalled(settings.hv_window, settings.hv_tolerance))
    if settings.max_evaluations is not None:
        rules.append(MaxEvaluations(settings.max_evaluations))
    return AnyOf(tuple(rules))
