"""A study: which FMU, how to simulate it, the road, the design variables, the objectives.

Frozen dataclasses; the paper's study (SPEC sections 1-4) is `paper_study()`.
Every FMU variable name lives here as data, never in code: another vehicle FMU
needs another study, not another program.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Simulation:
    """Time grid: from 0 to stop_time_s in steps of step_s; outputs every output_interval_s."""

    stop_time_s: float = 4.5
    step_s: float = 0.01
    output_interval_s: float = 0.01


@dataclass(frozen=True)
class Road:
    """The road scenario and which FMU inputs receive it.

    The rear wheel sees the front profile delayed by wheelbase / speed; the wheelbase is
    wheelbase_m if given, else the sum of the FMU parameters named in wheelbase_parameters.
    Rate inputs (optional) receive the road's slope over each communication step.
    """

    kind: str = "double_bump"
    amplitude_m: float = 0.08
    speed_m_s: float = 30.0
    wheelbase_m: float | None = None
    wheelbase_parameters: tuple[str, ...] = ("a", "b")
    front_input: str = "z01"
    rear_input: str = "z02"
    front_rate_input: str | None = "dz01"
    rear_rate_input: str | None = "dz02"


@dataclass(frozen=True)
class DesignVariable:
    """One FMU parameter that the optimiser varies within [low, high]."""

    parameter: str
    low: float
    high: float
    unit: str = ""
    label: str = ""


@dataclass(frozen=True)
class Objective:
    """A minimised objective: metric of an FMU output's samples."""

    name: str
    output: str
    metric: str = "two_norm"
    unit: str = ""


@dataclass(frozen=True)
class Study:
    name: str
    simulation: Simulation = field(default_factory=Simulation)
    road: Road = field(default_factory=Road)
    design_variables: tuple[DesignVariable, ...] = ()
    fixed_parameters: dict[str, float] = field(default_factory=dict)
    objectives: tuple[Objective, ...] = ()


def paper_study() -> Study:
    """The published study: 6 design variables, J1..J4 over the double bump."""
    return Study(
        name="paper",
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
