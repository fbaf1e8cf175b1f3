"""Evaluate designs of a study: design vector -> FMU parameters -> simulation -> objectives."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import roads
from .errors import StudyError
from .fmu import FmuRunner, Grid
from .metrics import METRICS
from .study import Study, consistency_problems, fmu_problems


@dataclass(frozen=True)
class Response:
    """Sampled outputs of one simulation: times (n,) and one array per variable name."""

    times: np.ndarray
    outputs: dict[str, np.ndarray]


def grid_of(study: Study) -> Grid:
    sim = study.simulation
    return Grid(sim.stop_time_s, sim.step_s, int(round(sim.output_interval_s / sim.step_s)))


class Evaluator:
    """Opens the study's FMU once and checks the study against it; `objectives(x)` simulates
    one design. Close it (or use it as a context manager) to free the FMU."""

    def __init__(self, study: Study, fmu_path: str | Path | None = None, *, workdir: str | Path | None = None):
        path = fmu_path or study.fmu
        if path is None:
            raise StudyError(["no FMU given: pass --fmu or set 'fmu' in the study file"])
        self.study = study
        self.runner = FmuRunner(path, workdir=workdir)
        try:
            problems = (consistency_problems(study) + fmu_problems(study, self.runner.variables, fmu_name=Path(path).name)
                        + roads.problems(study.road, study.simulation.stop_time_s))
            if problems:
                raise StudyError(problems)
        except BaseException:
            self.runner.close()
            raise
        self.grid = grid_of(study)
        self.objective_outputs = list(dict.fromkeys(o.output for o in study.objectives))
        self._metrics = [METRICS[o.metric] for o in study.objectives]
        self._columns = [self.objective_outputs.index(o.output) for o in study.objectives]
        self._road_cache: dict[float, tuple[dict, dict]] = {}

    def close(self) -> None:
        self.runner.close()

    def __enter__(self) -> "Evaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def reference_design(self) -> np.ndarray:
        """The FMU's own start values of the design variables."""
        return np.array([float(self.runner.variables[d.parameter].start) for d in self.study.design_variables])

    def describe(self, names: list[str]) -> tuple[dict[str, str], dict[str, str]]:
        """Units and descriptions of FMU variables, as the model description gives them."""
        variables = self.runner.variables
        return ({n: variables[n].unit or "" for n in names}, {n: variables[n].description or "" for n in names})

    def parameters(self, x: np.ndarray | None) -> dict[str, float]:
        """FMU parameter values of design x (None: leave the design variables at their start values)."""
        params = dict(self.study.fixed_parameters)
        if x is not None:
            for dv, value in zip(self.study.design_variables, x, strict=True):
                params[dv.parameter] = float(value)
        return params

    def wheelbase_m(self, params: dict[str, float]) -> float:
        road = self.study.road
        if road.wheelbase_m is not None:
            return road.wheelbase_m
        if road.rear_input is None and not road.wheelbase_parameters:
            return 0.0
        return sum(params[n] if n in params else float(self.runner.variables[n].start)
                   for n in road.wheelbase_parameters)

    def road_inputs(self, params: dict[str, float]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """(inputs, input rates) at every communication point; cached by wheelbase."""
        wheelbase = self.wheelbase_m(params)
        cached = self._road_cache.get(wheelbase)
        if cached is not None:
            return cached
        road, sim = self.study.road, self.study.simulation
        profile = roads.front_profile(road, sim.stop_time_s, sim.step_s, wheelbase)
        t = self.grid.times
        front = profile(t)
        rear = profile(t - wheelbase / road.speed_m_s)
        front_rate = roads.secant_rates(front, sim.step_s)
        rear_rate = roads.secant_rates(rear, sim.step_s)
        inputs = {road.front_input: front}
        # FMI input derivatives: used only where the FMU can interpolate and no rate input is mapped
        rates = {}
        for name, rate_name, height, rate in ((road.front_input, road.front_rate_input, front, front_rate),
                                              (road.rear_input, road.rear_rate_input, rear, rear_rate)):
            if name is None:
                continue
            inputs[name] = height
            if rate_name:
                inputs[rate_name] = rate
            else:
                rates[name] = rate
        self._road_cache[wheelbase] = (inputs, rates)
        return inputs, rates

    def _simulate(self, x: np.ndarray | None, outputs: list[str]) -> np.ndarray:
        params = self.parameters(x)
        inputs, rates = self.road_inputs(params)
        return self.runner.simulate(grid=self.grid, parameters=params, inputs=inputs,
                                    outputs=outputs, input_rates=rates)

    def response(self, x: np.ndarray | None, outputs: list[str] | None = None) -> Response:
        """Simulate design x and return the named variables (default: the objectives')."""
        names = list(outputs or self.objective_outputs)
        samples = self._simulate(x, names)
        return Response(self.grid.output_times, {n: samples[:, i] for i, n in enumerate(names)})

    def objectives(self, x: np.ndarray | None) -> np.ndarray:
        """Objective values of design x, in the study's order."""
        samples = self._simulate(x, self.objective_outputs)
        return np.array([metric(samples[:, j]) for metric, j in zip(self._metrics, self._columns)])
