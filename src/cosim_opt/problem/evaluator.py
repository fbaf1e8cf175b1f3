"""Evaluate designs of a study: design vector -> FMU parameters -> one simulation per load
case -> objectives (aggregated over their load cases) and constraints."""
from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cosim_opt.problem import signals
from cosim_opt.errors import CosimOptError, SimulationError, StudyError
from cosim_opt.fmi.model import Grid
from cosim_opt.fmi.model_exchange import recorded_bytes_per_row
from cosim_opt.fmi.models import ModelRunner, open_runner
from cosim_opt.problem.metrics import AGGREGATES, metric_over
from cosim_opt.problem.objectives import Item, derived_values
from cosim_opt.problem.records import Evaluation, FmiFailure, Response
from cosim_opt.problem.checks import grid_problems
from cosim_opt.problem.fmu_checks import model_problems, series_problems
from cosim_opt.problem.study import LoadCase, Study
from cosim_opt.problem.uncertainty import sample_parameters, sample_signals, split_row, varied_inputs

__all__ = ["Evaluator", "combine", "grid_of"]


def grid_of(case: LoadCase | Study) -> Grid:
    sim = case.simulation
    return Grid(sim.stop_time_s, sim.step_s, int(round(sim.output_interval_s / sim.step_s)))


def measured(study: Study, case: str) -> list[tuple[str, str, str, tuple[float, float] | None]]:
    """(name, output, metric, window) of the objectives and constraints measured in a load case;
    the derived ones are computed from those in combine()."""
    return [(item.name, item.output, item.metric, item.window_s) for item in [*study.objectives, *study.constraints]
            if item.output is not None and item.metric is not None and (not item.load_cases or case in item.load_cases)]


def case_outputs(study: Study) -> dict[str, list[str]]:
    """Load case -> the FMU outputs its measured objectives and constraints read, each once, in
    the study's order (what a simulation of the case records, and the report's responses)."""
    return {case.name: list(dict.fromkeys(output for _, output, _, _ in measured(study, case.name)))
            for case in study.cases()}


def combine(study: Study, cases: dict[str, dict[str, float]], design: Mapping[str, float] | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(f, c, g) from the per-case values of the measured objectives and constraints: each
    measured objective's aggregate over its load cases, each measured constraint's worst value
    over them, each derived one computed from those and the design (parameter name -> value:
    design variables and fixed parameters), and each constraint's normalised violation.

    Raises SimulationError if any of them is not a finite number: a simulation whose outputs
    overflow a metric (1e200 squared is inf) is a failed design, not a design with an infinite
    objective that the front, its hypervolume and every index downstream would have to carry."""
    for case, metrics in cases.items():
        for name, value in metrics.items():
            if not math.isfinite(value):
                on = f" on load case {case}" if study.load_cases else ""
                raise SimulationError(f"{_kind(study, name)} {name} is {value}{on}: the simulation overflowed")
    values: dict[str, float] = {}
    items: list[Item] = [*study.objectives, *study.constraints]
    with np.errstate(over="ignore", invalid="ignore"):  # checked below
        for o in study.objectives:
            if not o.derived:
                values[o.name] = AGGREGATES[o.aggregate]([v[o.name] for v in cases.values() if o.name in v])
        for constraint in study.constraints:
            if not constraint.derived:  # the value of the case it is worst on (the first such)
                values[constraint.name] = max((v[constraint.name] for v in cases.values() if constraint.name in v),
                                              key=constraint.violation)
        if any(item.derived for item in items):
            values.update(derived_values(items, design or {}, values))
        f = [values[o.name] for o in study.objectives]
        c = [values[k.name] for k in study.constraints]
        g = [k.violation(value) for k, value in zip(study.constraints, c)]
    for name, value in [*zip([o.name for o in study.objectives], f), *zip([k.name for k in study.constraints], g)]:
        if not math.isfinite(value):
            kind = "objective" if _kind(study, name) == "objective" else "violation of constraint"
            raise SimulationError(f"{kind} {name} is {value} over its load cases: the simulation overflowed")
    return np.array(f, dtype=float), np.array(c, dtype=float), np.array(g, dtype=float)


def _kind(study: Study, name: str) -> str:
    """'objective', 'constraint' or 'metric': what the study calls `name`."""
    if any(o.name == name for o in study.objectives):
        return "objective"
    return "constraint" if any(c.name == name for c in study.constraints) else "metric"


def _number(start: str | None) -> float:
    """A model description's start value as a number: NaN if none, 0 or 1 for a boolean's."""
    booleans = {"true": 1.0, "false": 0.0}
    return np.nan if not start else booleans[start] if start in booleans else float(start)


class Evaluator:
    """Simulates designs of a study on an opened model runner (an FmuRunner or a SystemRunner;
    in tests, anything with their `variables` and `simulate`), which it owns: closing the
    evaluator (or leaving it as a context manager) closes the runner. `evaluate(x)` simulates
    one design over every load case. Evaluator.open opens the study's FMU or system and checks
    the study against it: the way to build one from a file."""

    def __init__(self, study: Study, runner: ModelRunner):
        if isinstance(runner, (str, Path)):  # the constructor took a path before Evaluator.open
            raise TypeError(f"Evaluator(study, runner) takes an opened model runner, not the path {str(runner)!r}: "
                            "open an FMU or a system with Evaluator.open(study, path)")
        self.runner = runner
        self.study = study

    @classmethod
    def open(cls, study: Study, fmu_path: str | Path | None = None, *,
             workdir: str | Path | None = None) -> "Evaluator":
        """Open the FMU or system at fmu_path (default: the study's) once and check the study
        against it; raises StudyError with every problem (and closes it again) if it does not fit."""
        path = fmu_path or study.fmu
        if path is None:
            raise StudyError(["no FMU given: pass --fmu (or --system) or set 'fmu' (or 'system') in the study file"])
        runner = open_runner(path, workdir=workdir, master=study.simulation.master)
        try:
            problems = model_problems(study, runner, Path(path).name)
            problems += [("" if not study.load_cases else f"load case {case.name!r}: ") + p
                         for case in study.cases() for p in cls._recording_problems(study, case, runner)]
            if problems:
                raise StudyError(problems)
        except BaseException:
            runner.close()
            raise
        return cls(study, runner)

    @staticmethod
    def _recording_problems(study: Study, case: LoadCase, runner: ModelRunner) -> list[str]:
        """The memory check of the grid (checks.grid_problems) with what a model-exchange FMU's
        simulation keeps besides: FMPy's record of every output row."""
        if not getattr(runner, "model_exchange", False) or grid_problems(case.simulation, study):
            return []  # co-simulation, or a grid the study's own check refuses already
        outputs = case_outputs(study)[case.name]
        return grid_problems(case.simulation, study, row_bytes=recorded_bytes_per_row(len(outputs)),
                             kept_by=" (with FMPy's record of the model-exchange FMU's outputs, "
                                     f"{recorded_bytes_per_row(len(outputs))} bytes per output row)")

    @property
    def study(self) -> Study:
        return self._study

    @study.setter
    def study(self, study: Study) -> None:
        self._study = study
        self.cases = study.cases()
        self._signals = {case.name: case.signals() for case in self.cases}  # built once, not per design
        self.grid = grid_of(self.cases[0])
        # by load case, the wheels' positions and the signals' seeds (a robust study's vary by sample)
        self._input_cache: dict[tuple[str, tuple[float, ...], tuple[int | None, ...]],
                                tuple[dict[str, Any], dict[str, Any]]] = {}
        self._needs = {case.name: measured(study, case.name) for case in self.cases}  # what each case delivers
        self._outputs = case_outputs(study)
        self._grids = {case.name: grid_of(case) for case in self.cases}
        self._derived = any(item.derived for item in [*study.objectives, *study.constraints])
        self._sample: int | None = None  # a robust study's world being simulated (problem.uncertainty)
        self._varied = {case.name: varied_inputs(study.robust, [s.input for s in signals.road_signals(case.road)])
                        for case in self.cases} if study.robust else {}

    def close(self) -> None:
        self.runner.close()

    def __enter__(self) -> "Evaluator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def reference_design(self) -> np.ndarray:
        """The FMU's own start values of the design variables (a boolean's: 0 or 1)."""
        return np.array([_number(self.runner.variables[d.parameter].start) for d in self.study.design_variables])

    def describe(self, names: list[str]) -> tuple[dict[str, str], dict[str, str]]:
        """Units and descriptions of FMU variables, as the model description gives them."""
        variables = self.runner.variables
        return ({n: variables[n].unit or "" for n in names}, {n: variables[n].description or "" for n in names})

    def case(self, name: str | None) -> LoadCase:
        return self.cases[0] if name is None else next(c for c in self.cases if c.name == name)

    def outputs_of(self, case: str | None = None) -> list[str]:
        """The FMU variables that the objectives and constraints read in a load case."""
        return list(self._outputs[self.case(case).name])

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
        signals.fmu_inputs gives them; cached by the wheels' positions (which parameters may set).
        Raises StudyError naming a signal that the FMU cannot be fed (fmu_checks.series_problems)."""
        load_case = self.case(case)
        fed = self._signals[load_case.name]
        if self._sample is not None and self.study.robust is not None:
            fed = sample_signals(self.study.robust, self._sample, fed, self._varied[load_case.name])

        def parameter(name: str) -> float:
            return params[name] if name in params else float(self.runner.variables[name].start or "nan")

        positions = tuple(signals.position(inp, parameter) for inp in fed)
        key = (load_case.name, positions, tuple(inp.seed for inp in fed))
        cached = self._input_cache.get(key)
        if cached is None:
            sim, t = load_case.simulation, self._grids[load_case.name].times
            with np.errstate(over="ignore", invalid="ignore"):  # checked: the signal is named, not the FMU
                cached = signals.fmu_inputs(fed, positions, sim.stop_time_s, sim.step_s, t)
            narrow = [n for n, v in self.runner.variables.items() if v.type == "Float32" and n in cached[0]]
            problems = series_problems(fed, *cached, t, narrow)
            if problems:
                where = "" if not self.study.load_cases else f"load case {load_case.name!r}: "
                raise StudyError([where + p for p in problems])
            if len(self._input_cache) > 4096:  # a robust study's worlds with their own wheelbases
                self._input_cache.clear()
            self._input_cache[key] = cached
        return cached

    def response(self, x: np.ndarray | None, outputs: list[str] | None = None, case: str | None = None,
                 fixed: dict[str, float] | None = None) -> Response:
        """Simulate design x in a load case (default: the first) and return the named variables
        (default: those its objectives and constraints read). A robust study's row [x..., s]: in sample s's world."""
        load_case = self.case(case)
        names = list(outputs or self.outputs_of(load_case.name))
        if x is not None:
            x, self._sample = split_row(self.study.robust, len(self.study.design_variables), x)
        try:
            samples = self._simulate(self.parameters(x, fixed), names, load_case)
        finally:
            self._sample = None
        return Response(self._grids[load_case.name].output_times, {n: samples[:, i] for i, n in enumerate(names)})

    def _simulate(self, params: dict[str, float], outputs: list[str], case: LoadCase) -> np.ndarray:
        """The outputs' samples (a column each) of one simulation of a load case."""
        params = {**params, **self._world(case.name, params)}
        inputs, rates = self.input_series(params, case.name)
        return self.runner.simulate(grid=self._grids[case.name], parameters=params, inputs=inputs, outputs=outputs,
                                    input_rates=rates)

    def case_values(self, x: np.ndarray | None, fixed: dict[str, float] | None = None,
                    keep: dict[str, np.ndarray] | None = None) -> dict[str, dict[str, float]]:
        """Load case -> {objective or constraint name: its metric in that case}; raises on failure.
        keep: filled with each case's samples, a row per output of case_outputs (the report's responses)."""
        params = self.parameters(x, fixed)
        values = {}
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow fails the design in combine()
            for case in self.cases:
                outputs = self._outputs[case.name]
                samples = self._simulate(params, outputs, case)
                if keep is not None:
                    keep[case.name] = np.array(samples.T, dtype=float)
                column = {output: i for i, output in enumerate(outputs)}
                dt = case.simulation.output_interval_s
                values[case.name] = {name: metric_over(metric, samples[:, column[output]], dt, window)
                                     for name, output, metric, window in self._needs[case.name]}
        return values

    def design_values(self, x: np.ndarray | None, fixed: dict[str, float] | None = None) -> dict[str, float]:
        """The design variables and fixed parameters by name, as derived objectives and
        constraints read them (x None: the design variables' FMU start values)."""
        values = self.parameters(x, fixed)
        if x is None:
            values.update({dv.parameter: float(start) for dv, start in
                           zip(self.study.design_variables, self.reference_design, strict=True)})
        return {**values, **self._world(None, values)}

    def sample_parameters(self, x: np.ndarray, sample: int, fixed: dict[str, float] | None = None,
                          case: str | None = None) -> dict[str, float]:
        """The uncertain parameters' values in sample `sample` of design x, in load case `case`
        (None: those that scatter in every load case)."""
        self._sample = sample
        try:
            return self._world(case, self.parameters(x, fixed))
        finally:
            self._sample = None

    def _world(self, case: str | None, params: dict[str, float]) -> dict[str, float]:
        """The uncertain parameters' values in the sample being simulated, in a load case (None:
        those of every case); none outside a robust study's sample."""
        robust = self.study.robust
        if self._sample is None or robust is None:
            return {}

        def nominal(name: str) -> float:
            return params[name] if name in params else _number(self.runner.variables[name].start)

        return sample_parameters(robust, self._sample, case, nominal)

    def evaluate(self, x: np.ndarray, worker: str = "", fixed: dict[str, float] | None = None, *,
                 keep_responses: bool = False) -> Evaluation:
        """Simulate one design in every load case (`fixed`: parameters set over the study's fixed
        ones); any failure becomes a failed Evaluation with its reason. keep_responses: with the
        outputs' samples too (Evaluation.responses), which the report would otherwise simulate again.
        A robust study's row [x..., s] is sample s of design x (problem.uncertainty), its Evaluation's x the row."""
        row = np.array(x, dtype=float)
        x, self._sample = split_row(self.study.robust, len(self.study.design_variables), row)
        try:
            return self._evaluate(x, worker, fixed, keep_responses, row)
        finally:
            self._sample = None

    def _evaluate(self, x: np.ndarray, worker: str, fixed: dict[str, float] | None, keep_responses: bool,
                  row: np.ndarray) -> Evaluation:
        """Design x's Evaluation, its x `row` (a copy of x, or a robust study's [x..., s]: made
        with it rather than replaced after, a sample's Evaluation being a robust design's unit of work)."""
        t0 = time.perf_counter()
        try:
            kept: dict[str, np.ndarray] | None = {} if keep_responses else None
            cases = self.case_values(x, fixed, kept)
            f, c, g = combine(self.study, cases, self.design_values(x, fixed) if self._derived else None)
            return Evaluation(row, f, "ok", None, time.perf_counter() - t0, worker, g, c, cases, responses=kept)
        except SimulationError as e:
            error, fmi = str(e), FmiFailure(e.function, e.status, e.time_s, tuple(e.log))
        except CosimOptError as e:
            error, fmi = str(e), None
        except Exception as e:  # an FMU's own crash must not end the run
            error, fmi = f"{type(e).__name__}: {e}", None
        return Evaluation.failure(row, len(self.study.objectives), len(self.study.constraints), "failed", error,
                                  time.perf_counter() - t0, worker, fmi)

    def objectives(self, x: np.ndarray | None) -> np.ndarray:
        """Objective values of design x, in the study's order; raises if a simulation fails."""
        return combine(self.study, self.case_values(x), self.design_values(x))[0]
