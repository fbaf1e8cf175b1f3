"""A study: which FMU, how to simulate it, its input signals, the design variables, the objectives.

Frozen dataclasses; the study file reads and writes them (problem.study_file), problem.checks
and problem.fmu_checks check their values, on their own and against an FMU. Every FMU
variable name lives here as data, never in code: another vehicle FMU needs another study
file, not another program. The paper's study (SPEC sections 1-4) is `paper_study()`, shipped
as examples/paper.toml.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cosim_opt.problem.objectives import Constraint, Objective
from cosim_opt.problem.signals import Input, Road, road_signals
from cosim_opt.problem.uncertainty import Robustness


@dataclass(frozen=True)
class Simulation:
    """Time grid: from 0 to stop_time_s in steps of step_s; outputs every output_interval_s."""

    stop_time_s: float = 4.5
    step_s: float = 0.01
    output_interval_s: float = 0.01
    master: str | None = None  # a system's: "gauss-seidel" (None: the default) or "jacobi"


DESIGN_TYPES = ("real", "integer", "boolean", "enumeration")  # as the FMU declares the variable


@dataclass(frozen=True)
class DesignVariable:
    """One FMU variable that the optimiser varies within [low, high]: a parameter, or the start
    value of a state (initial="exact"). type: as the FMU declares it; an integer, boolean (0 or 1)
    or enumeration (the items' values) variable takes whole numbers only, still held as floats
    in a design vector (the store keys designs by their float64 bytes)."""

    parameter: str
    low: float
    high: float
    unit: str = ""
    label: str = ""
    type: str = "real"

    @property
    def discrete(self) -> bool:
        return self.type != "real"

    def text(self, value: float) -> str:
        """A value of it as a CSV cell: a whole number for a discrete one (a boolean's 0 or 1),
        else the float's repr (read back exactly)."""
        return str(int(value)) if self.discrete else repr(float(value))



@dataclass(frozen=True)
class LoadCase:
    """A named scenario: the study's road, inputs and simulation with some keys replaced (resolved)."""

    name: str
    road: "Road | None"
    simulation: "Simulation"
    inputs: tuple[Input, ...] = ()

    def signals(self) -> tuple[Input, ...]:
        """Every signal this case feeds the FMU: its [road]'s, then its [[inputs]]."""
        return road_signals(self.road) + self.inputs


@dataclass(frozen=True)
class Execution:
    """Where designs are simulated (not part of the problem: a run may resume elsewhere).

    workers: local worker processes (None: one per CPU; 0: in the main process, which
    gives up the per-design timeout); dask: a scheduler address, e.g. "tcp://host:8786";
    timeout_s: a design that takes longer is stopped and stored as a timeout.
    """

    workers: int | None = None
    dask: str | None = None
    timeout_s: float = 60.0


@dataclass(frozen=True)
class Optimiser:
    """Which optimiser, and its budget (the command line's --algorithm, --max-evaluations win).

    algorithm: a name of cosim_opt.optimisers.algorithms.ALGORITHMS (nsga2, the paper's, by
    default; checked when a run starts);
    max_evaluations: the most designs a run evaluates (default: until converged).
    """

    algorithm: str = "nsga2"
    max_evaluations: int | None = None


@dataclass(frozen=True)
class Study:
    name: str
    simulation: Simulation
    road: Road | None = None
    inputs: tuple[Input, ...] = ()
    design_variables: tuple[DesignVariable, ...] = ()
    fixed_parameters: dict[str, float] = field(default_factory=dict)
    objectives: tuple[Objective, ...] = ()
    fmu: str | None = None
    execution: Execution = field(default_factory=Execution)
    load_cases: tuple[LoadCase, ...] = ()
    constraints: tuple[Constraint, ...] = ()
    optimiser: Optimiser = field(default_factory=Optimiser)
    robust: Robustness | None = None  # [robust]: every design simulated in its sampled worlds

    def cases(self) -> tuple[LoadCase, ...]:
        """The load cases; a study without [[load_cases]] is one, named "default"."""
        return self.load_cases or (LoadCase("default", self.road, self.simulation, self.inputs),)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The design box: the design variables' lower and upper bounds, in their order."""
        return (np.array([d.low for d in self.design_variables], dtype=float),
                np.array([d.high for d in self.design_variables], dtype=float))

    def discrete_columns(self) -> np.ndarray:
        """Which design variables take whole numbers only (a boolean per variable, in order)."""
        return np.array([d.discrete for d in self.design_variables], dtype=bool)

    def sampling_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The box samplers draw from before on_grid: a discrete variable's widened by half a step
        each side, so that rounding gives each of its whole values an equal share."""
        low, high = self.bounds()
        widen = np.where(self.discrete_columns(), 0.5, 0.0)
        return low - widen, high + widen

    def on_grid(self, X: np.ndarray) -> np.ndarray:
        """Designs (rows) with every discrete variable rounded to its nearest whole value within
        its bounds; X itself when the study has none (an all-Real study's designs are untouched)."""
        mask = self.discrete_columns()
        if not mask.any():
            return X
        low, high = self.bounds()
        X = np.array(X, dtype=float)
        X[..., mask] = np.clip(np.rint(X[..., mask]), low[mask], high[mask])
        return X

    def minimisation_view(self, F: np.ndarray) -> np.ndarray:
        """Objective values (last axis: the objectives, in order) as the optimisers minimise
        them: those with sense = "max" negated. Its own inverse: it turns minimised values back."""
        signs = np.array([-1.0 if o.sense == "max" else 1.0 for o in self.objectives])
        return np.asarray(np.asarray(F, dtype=float) * signs)

    def problem(self) -> "Study":
        """The study without what does not change the problem (FMU path, execution, optimiser)."""
        return dataclasses.replace(self, fmu=None, execution=Execution(), optimiser=Optimiser())

    def to_dict(self) -> dict[str, Any]:
        """Plain data (TOML-writable: no None values)."""
        plain: dict[str, Any] = _drop_none(dataclasses.asdict(self))
        return plain


def paper_study() -> Study:
    """The published study: 6 design variables, J1..J4 over the double bump."""
    return Study(
        name="paper",
        simulation=Simulation(stop_time_s=4.5, step_s=0.01, output_interval_s=0.01),
        road=Road(kind="double_bump", amplitude_m=0.08, speed_m_s=30.0, wheelbase_parameters=("a", "b"),
                  front_input="z01", rear_input="z02", front_rate_input="dz01", rear_rate_input="dz02",
                  front_curvature_input="ddz01", rear_curvature_input="ddz02"),
        design_variables=(
            DesignVariable("kf1", 5000.0, 15000.0, "N/m", "front suspension stiffness"),
            DesignVariable("kr1", 5000.0, 15000.0, "N/m", "rear suspension stiffness"),
            DesignVariable("bf", 500.0, 2000.0, "N s/m", "front damping"),
            DesignVariable("br", 500.0, 2000.0, "N s/m", "rear damping"),
            DesignVariable("kf2", 50000.0, 150000.0, "N/m", "front tyre stiffness"),
            DesignVariable("kr2", 50000.0, 150000.0, "N/m", "rear tyre stiffness"),
        ),
        objectives=(
            Objective("J1", "acc_front", "two_norm", "m/s2"),
            Objective("J2", "acc_rear", "two_norm", "m/s2"),
            Objective("J3", "defl_front", "two_norm", "m"),
            Objective("J4", "defl_rear", "two_norm", "m"),
        ),
    )


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_drop_none(v) for v in value]
    return value
