"""Evaluate designs of a study: design vector -> FMU parameters -> simulation -> objectives."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import roads
from .errors import StudyError
from .fmu import FmuRunner, Grid
from .metrics import METRICS
from .study import Study


@dataclass(frozen=True)
class Response:
    """Sampled outputs of one simulation: times (n,) and one column per output name."""

    times: np.ndarray
    outputs: dict[str, np.ndarray]


def grid_of(study: Study) -> Grid:
    sim = study.simulation
    every = sim.output_interval_s / sim.step_s
    if abs(every - round(every)) > 1e-9 or round(every) < 1:
        raise StudyError([f"simulation.output_interval_s = {sim.output_interval_s} must be a "
                          f"whole multiple of simulation.step_s = {sim.step_s}"])
    return Grid(sim.stop_time_s, sim.step_s, int(round(every)))


class Evaluator:
    """Opens the study's FMU once; `objectives(x)` simulates one design."""

    def __init__(self, study: Study, fmu_path: str | Path):
        self.study = study
        self.grid = grid_of(study)
        self.runner = FmuRunner(fmu_path)
        self.objective_outputs = list(dict.fromkeys(o.output for o in study.objectives))
        self._road_cache: dict[float, dict[str, np.ndarray]] = {}

    def close(self) -> None:
        self.runner.close()

    def __enter__(self) -> "Evaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def parameters(self, x: np.ndarray | None) -> dict[str, float]:
        """FMU parameter values of design x (None: the FMU's own start values of the design variables)."""
        params = dict(self.study.fixed_parameters)
        if x is not None:
            for dv, value in zip(self.study.design_variables, x):
                params[dv.parameter] = float(value)
        return params

    def _parameter_value(self, name: str, params: dict[str, float]) -> float:
        if name in params:
            return params[name]
        return float(self.runner.variables[name].start)

    def road_inputs(self, params: dict[str, float]) -> dict[str, np.ndarray]:
        """Values of the road inputs at every communication point."""
        road = self.study.road
        wheelbase = road.wheelbase_m
        if wheelbase is None:
            wheelbase = sum(self._parameter_value(n, params) for n in road.wheelbase_parameters)
        delay = wheelbase / road.speed_m_s
        cached = self._road_cache.get(delay)
        if cached is not None:
            return cached
        t = self.grid.times
        front = roads.double_bump(t, road.amplitude_m)
        rear = roads.double_bump(t - delay, road.amplitude_m)
        inputs = {road.front_input: front, road.rear_input: rear}
        if road.front_rate_input:
            inputs[road.front_rate_input] = roads.secant_rates(front, self.grid.step_s)
        if road.rear_rate_input:
            inputs[road.rear_rate_input] = roads.secant_rates(rear, self.grid.step_s)
        self._road_cache[delay] = inputs
        return inputs

    def response(self, x: np.ndarray | None, outputs: list[str] | None = None) -> Response:
        """Simulate design x and return the named outputs (default: the objectives')."""
        params = self.parameters(x)
        names = outputs or self.objective_outputs
        samples = self.runner.simulate(grid=self.grid, parameters=params,
                                       inputs=self.road_inputs(params), outputs=names)
        return Response(self.grid.output_times, {n: samples[:, i] for i, n in enumerate(names)})

    def objectives(self, x: np.ndarray | None) -> np.ndarray:
        """Objective values of design x, in the study's order."""
        r = self.response(x)
        return np.array([METRICS[o.metric](r.outputs[o.output]) for o in self.study.objectives])
