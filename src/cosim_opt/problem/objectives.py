"""A study's objectives and constraints, measured or derived (their checks: problem.objective_checks).

Measured: a metric of one FMU variable's samples in each of its load cases, over a time
window if given. Derived: an `expression` (problem.expressions) over the design variables,
the fixed parameters and the other objectives and constraints by name, or a Python
`function` ('package.module:function') called with the design and the measured values;
computed once per design from the others' values over their load cases (an objective's
aggregate, a constraint's worst value), so it has no output, metric, window or load cases.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import ClassVar

from cosim_opt.problem.expressions import function_value, parse

SENSES = ("min", "max")


class _Item:
    """What objectives and constraints share: where their value comes from."""

    DEFAULT_METRIC: ClassVar[str]
    KIND: ClassVar[str]
    name: str
    output: str | None
    metric: str | None
    load_cases: tuple[str, ...]
    window_s: tuple[float, float] | None
    expression: str | None
    function: str | None
    statistic: str | None
    k: float | None
    q: float | None

    def __post_init__(self) -> None:
        if self.output is not None and self.metric is None and not self.derived:
            object.__setattr__(self, "metric", self.DEFAULT_METRIC)
        if isinstance(self.window_s, list):
            object.__setattr__(self, "window_s", tuple(self.window_s))

    @property
    def derived(self) -> bool:
        return self.expression is not None or self.function is not None

    def describe(self) -> str:
        """Where the value comes from, for a reader: 'rms of acc_front over 1-2 s', '= 0.5*(bf + br)'."""
        if self.expression is not None:
            return f"= {self.expression}"
        if self.function is not None:
            return f"= {self.function}(design, metrics)"
        window = "" if self.window_s is None else f" over {self.window_s[0]:g}-{self.window_s[1]:g} s"
        return f"{self.metric} of {self.output}{window}"


@dataclass(frozen=True)
class Objective(_Item):
    """Minimised (sense "min") or maximised ("max"); its value is its own everywhere, the
    optimisers see Study.minimisation_view. Measured: the aggregate ("max", "mean" or "sum")
    over load cases (names; empty: all) of a metric of an FMU variable's samples."""

    DEFAULT_METRIC: ClassVar[str] = "two_norm"
    KIND: ClassVar[str] = "objective"
    name: str
    output: str | None = None
    metric: str | None = None  # given an output: "two_norm" unless said
    unit: str = ""
    load_cases: tuple[str, ...] = ()
    aggregate: str = "max"
    window_s: tuple[float, float] | None = None
    sense: str = "min"
    expression: str | None = None
    function: str | None = None
    # a robust study's (problem.statistics): which statistic over its samples, with k or q
    statistic: str | None = None
    k: float | None = None
    q: float | None = None


@dataclass(frozen=True)
class Constraint(_Item):
    """lower <= value <= upper; measured: metric(output) on each of its load cases (empty: all)."""

    DEFAULT_METRIC: ClassVar[str] = "peak"
    KIND: ClassVar[str] = "constraint"
    name: str
    output: str | None = None
    metric: str | None = None  # given an output: "peak" unless said
    upper: float | None = None
    lower: float | None = None
    load_cases: tuple[str, ...] = ()
    unit: str = ""
    window_s: tuple[float, float] | None = None
    expression: str | None = None
    function: str | None = None
    statistic: str | None = None  # a robust study's, as an objective's; or "probability"
    k: float | None = None
    q: float | None = None
    max_probability: float | None = None  # statistic "probability": P(value outside its bounds) <= this

    def violation(self, value: float) -> float:
        """Normalised by the limit's scale (|limit|, or 1 for a limit of 0); <= 0 satisfied."""
        out = -math.inf
        if self.upper is not None:
            out = max(out, (value - self.upper) / (abs(self.upper) or 1.0))
        if self.lower is not None:
            out = max(out, (self.lower - value) / (abs(self.lower) or 1.0))
        return out


Item = Objective | Constraint


def derived_values(items: Sequence[Item], design: Mapping[str, float], measured: Mapping[str, float]
                   ) -> dict[str, float]:
    """The value of every derived item, from the design (parameter name -> value) and the
    measured items' values: functions first (they see the measured values), then expressions,
    each after those it names. CosimOptError if one cannot be computed (the design fails)."""
    values = dict(measured)
    for item in items:
        if item.function is not None:
            values[item.name] = function_value(item.function, dict(design), dict(measured))
    pending = [i for i in items if i.expression is not None]
    while pending:
        waiting = {p.name for p in pending}
        ready = [i for i in pending if not (parse(i.expression or "").names - design.keys()) & waiting]
        if not ready:  # item_problems refuses cycles; not reached for a checked study
            raise ValueError(f"derived objectives or constraints need each other: {[i.name for i in pending]}")
        for item in ready:
            values[item.name] = parse(item.expression or "").value({**values, **design})
            pending.remove(item)
    return {i.name: values[i.name] for i in items if i.derived}
