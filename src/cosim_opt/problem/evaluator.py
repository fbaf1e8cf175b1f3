"""Evaluate designs of a study: design vector -> FMU parameters -> one simulation per load
case -> objectives (aggregated over their load cases) and constraints."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from cosim_opt.problem import signals
from cosim_opt.errors import CosimOptError, SimulationError, StudyError
from cosim_opt.fmi.runner import FmuRunner, Grid
from cosim_opt.problem.metrics import AGGREGATES, METRICS
from cosim_opt.problem.records import Evaluation, FmiFailure, Response
from cosim_opt.problem.checks import consistency_problems, fmu_problems
from cosim_opt.problem.study import Constraint, LoadCase, Objective, Study

__all__ = ["Evaluator", "Response", "combine", "grid_of"]


def grid_of(case: LoadCase | Study) -> Grid:
    sim = case.simulation
    return Grid(sim.stop_time_s, sim.step_s, int(round(sim.output_interval_s / sim.step_s)))


def combine(study: Study, cases: dict[str, dict[str, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(f, c, g) from the per-case values: each objective's aggregate over its load cases,
    each constraint's worst value and its normalised violation over its load cases.

    Raises SimulationError if any of them is not a finite number: a simulation whose outputs
    overflow a metric (1e200 squared is inf) is a failed design, not a design with an infinite
    objective that the front, its hypervolume and every index downstream would have to carry."""
    kinds = {**{o.name: "objective" for o in study.objectives}, **{c.name: "constraint" for c in study.constraints}}
    for case, metrics in cases.items():
        for name, value in metrics.items():
            if not np.isfinite(value):
                on = f" on load case {case}" if study.load_cases else ""
                raise SimulationError(f"{kinds.get(name, 'metric')} {name} is {value}{on}: the simulation overflowed")
    with np.errstate(over="ignore", invalid="ignore"):  # checked below
        f = np.array([AGGREGATES[o.aggregate]([v[o.name] for v in cases.values() if o.name in v])
                      for o in study.objectives])
        c, g = [], []
        for constraint in study.constraints:
            values = [v[constraint.name] for v in cases.values() if constraint.name in v]
            violations = [constraint.violation(value) for value in values]
            worst = int(np.argmax(violations))
            c.append(values[worst])
            g.append(violations[worst])
    for name, value in [*zip([o.name for o in study.objectives], f), *zip([k.name for k in study.constraints], g)]:
        if not np.isfinite(value):
            kind = "objective" if kinds[name] == "objective" else "violation of constraint"
            raise SimulationError(f"{kind} {name} is {value} over its load cases: the simulation overflowed")
    return f, np.array(c), np.array(g)


class Evaluator:
    """Opens the study's FMU once and checks the study against it; `evaluate(x)` simulates
    one design over every load case. Close it (or use it as a context manager) to free the FMU."""

    def __init__(self, study: Study, fmu_path: str | Path | None = None, *, workdir: str | Path | None = None):
        path = fmu_path or study.fmu
        if path is None:
            raise StudyError(["no FMU given: pass --fmu or set 'fmu' in the study file"])
        self.runner = FmuRunner(path, workdir=workdir)
        try:
            problems = consistency_problems(study) + fmu_problems(study, self.runner.variables,
                                                                  fmu_name=Path(path).name)
            for case in study.cases():
                where = "" if not study.load_cases else f"load case {case.name!r}: "
                problems += [where + p for inp in case.signals()
                             for p in signals.file_problems(inp, case.simulation.stop_time_s)]
            if problems:
                raise StudyError(list(dict.fromkeys(problems)))
        except BaseException:
            self.runner.close()
            raise
        self.study = study

    @property
    def study(self) -> Study:
        return self._study

    @study.setter
    def study(self, study: Study) -> None:
        self._study = study
        self.cases = study.cases()
        self.grid = grid_of(self.cases[0])
        self._input_cache: dict[tuple[str, tuple[float, ...]], tuple[dict, dict]] = {}
        # what each load case must deliver: (name, output, metric) of the objectives and constraints
        items: list[Objective | Constraint] = [*study.objectives, *study.constraints]
        self._needs = {case.name: [(item.name, item.output, item.metric) for item in items
                                   if not item.load_cases or case.name in item.load_cases]
                       for case in self.cases}
        self.objective_outputs = list(dict.fromkeys(o.output for o in study.objectives))

    def close(self) -> None:
        self.runner.close()

    def __enter__(self) -> "Evaluator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def reference_design(self) -> np.ndarray:
        """The FMU's own start values of the design variables."""
        return np.array([float(self.runner.variables[d.parameter].start or "nan")
                         for d in self.study.design_variables])

    def describe(self, names: list[str]) -> tuple[dict[str, str], dict[str, str]]:
        """Units and descriptions of FMU variables, as the model description gives them."""
        variables = self.runner.variables
        return ({n: variables[n].unit or "" for n in names}, {n: variables[n].description or "" for n in names})

    def case(self, name: str | None) -> LoadCase:
        return self.cases[0] if name is None else next(c for c in self.cases if c.name == name)

    def outputs_of(self, case: str | None = None) -> list[str]:
        """The FMU variables that the objectives and constraints read in a load case."""
        return list(dict.fromkeys(output for _, output, _ in self._needs[self.case(case).name]))

    def parameters(self, x: np.ndarray | None, fixed: dict[str, float] | None = None) -> dict[str, float]:
        """FMU parameter values of design x (None: leave the design variables at their start values),
        with `fixed` over the study's fixed parameters."""
        params = {**self.study.fixed_parameters, **(fixed or {})}
        if x is not None:
            for dv, value in zip(self.study.design_variables, x, strict=True):
                params[dv.parameter] = float(value)
        return params

    def input_series(self, params: dict[str, float], case: str | None = None
                     ) -> tuple[dict[str, np.ndarray], dict[str, tuple[np.ndarray, ...]]]:
        """(inputs, input derivatives) of a load case at every communication point, as
        signals.fmu_inputs gives them; cached by the wheels' positions (which parameters may set)."""
        load_case = self.case(case)
        fed = load_case.signals()

        def parameter(name: str) -> float:
            return params[name] if name in params else float(self.runner.variables[name].start or "nan")

        positions = tuple(signals.position(inp, parameter) for inp in fed)
        cached = self._input_cache.get((load_case.name, positions))
        if cached is None:
            sim = load_case.simulation
            cached = signals.fmu_inputs(fed, positions, sim.stop_time_s, sim.step_s, grid_of(load_case).times)
            self._input_cache[(load_case.name, positions)] = cached
        return cached

    def response(self, x: np.ndarray | None, outputs: list[str] | None = None, case: str | None = None,
                 fixed: dict[str, float] | None = None) -> Response:
        """Simulate design x in a load case (default: the first) and return the named variables
        (default: those its objectives and constraints read)."""
        load_case = self.case(case)
        names = list(outputs or self.outputs_of(load_case.name))
        params = self.parameters(x, fixed)
        inputs, rates = self.input_series(params, load_case.name)
        grid = grid_of(load_case)
        samples = self.runner.simulate(grid=grid, parameters=params, inputs=inputs, outputs=names,
                                       input_rates=rates)
        return Response(grid.output_times, {n: samples[:, i] for i, n in enumerate(names)})

    def case_values(self, x: np.ndarray | None, fixed: dict[str, float] | None = None) -> dict[str, dict[str, float]]:
        """Load case -> {objective or constraint name: its metric in that case}; raises on failure."""
        values = {}
        for case in self.cases:
            response = self.response(x, case=case.name, fixed=fixed)
            dt = case.simulation.output_interval_s
            with np.errstate(over="ignore", invalid="ignore"):  # an overflow fails the design in combine()
                values[case.name] = {name: METRICS[metric](response.outputs[output], dt)
                                     for name, output, metric in self._needs[case.name]}
        return values

    def evaluate(self, x: np.ndarray, worker: str = "", fixed: dict[str, float] | None = None) -> Evaluation:
        """Simulate one design in every load case (`fixed`: parameters set over the study's fixed
        ones); any failure becomes a failed Evaluation with its reason."""
        t0 = time.perf_counter()
        try:
            cases = self.case_values(x, fixed)
            f, c, g = combine(self.study, cases)
            return Evaluation(np.array(x, dtype=float), f, "ok", None, time.perf_counter() - t0, worker, g, c, cases)
        except SimulationError as e:
            error, fmi = str(e), FmiFailure(e.function, e.status, e.time_s, tuple(e.log))
        except CosimOptError as e:
            error, fmi = str(e), None
        except Exception as e:  # an FMU's own crash must not end the run
            error, fmi = f"{type(e).__name__}: {e}", None
        return Evaluation.failure(x, len(self.study.objectives), len(self.study.constraints), "failed", error,
                                  time.perf_counter() - t0, worker, fmi)

    def objectives(self, x: np.ndarray | None) -> np.ndarray:
        """Objective values of design x, in the study's order; raises if a simulation fails."""
        return combine(self.study, self.case_values(x))[0]
