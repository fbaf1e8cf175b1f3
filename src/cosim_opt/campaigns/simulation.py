"""One design simulated beside the FMU's reference design (`cosim-opt simulate`): its
objectives, constraints and time responses, the time series written as CSV and the responses
drawn against the reference design's, one of each per load case."""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim_opt.campaigns.rundir import default_run_dir
from cosim_opt.errors import CosimOptError, StudyError
from cosim_opt.execution.robust import sampled
from cosim_opt.fmi.units import fmu_units
from cosim_opt.problem.fmu_checks import override_problems
from cosim_opt.problem.evaluator import Evaluator, grid_of
from cosim_opt.problem.parameter_sets import ParameterSet, in_fmu_units
from cosim_opt.problem.records import Evaluation, Response
from cosim_opt.problem.statistics import violation
from cosim_opt.problem.study import Study


class DesignFailed(CosimOptError):
    """The design does not simulate; `reason` is its evaluation's error."""

    def __init__(self, study: Study, reason: str) -> None:
        self.study, self.reason = study, reason
        super().__init__(f"the design does not simulate: {reason}")

    def as_json(self) -> dict[str, Any]:
        """What `simulate --json` prints of it: every value null, and why."""
        return {**{o.name: None for o in self.study.objectives}, "feasible": False,
                "constraints": {c.name: None for c in self.study.constraints}, "error": self.reason}


@dataclass(frozen=True)
class Simulated:
    """A design's values (objectives and each constraint's worst value by name, each load case's
    measured values), its responses by load case (the outputs its objectives and constraints
    read) and the files written: a time series per load case, a figure per load case with outputs."""

    label: str  # the values set, 'name=value, ...', or 'reference design'
    objectives: dict[str, float]
    constraints: dict[str, float]
    feasible: bool
    load_cases: dict[str, dict[str, float]]
    responses: dict[str, Response]
    out: Path
    written: list[Path]
    # a robust study's: each objective's and constraint's standard error, over `samples` samples
    errors: dict[str, float] = dataclasses.field(default_factory=dict)
    samples: int = 0
    violations: dict[str, float] = dataclasses.field(default_factory=dict)  # each constraint's (<= 0 met)
    chances: dict[str, float] = dataclasses.field(default_factory=dict)  # a chance constraint's max_probability

    def spread(self, name: str) -> str:
        """What backs a robust study's value: ' (of 32 samples, standard error 0.0123)'; else ''."""
        if name in self.chances:
            return (f" (the share of the {self.samples} samples beyond it, at most {self.chances[name]:g}; "
                    f"standard error {self.errors[name]:.3g})")
        return f" (of {self.samples} samples, standard error {self.errors[name]:.3g})" if self.samples else ""

    @property
    def figures(self) -> list[Path]:
        return [path for path in self.written if path.suffix == ".png"]

    def as_json(self) -> dict[str, Any]:
        """What `simulate --json` prints: each objective by name, then constraints, feasible, load_cases."""
        robust = {"standard_errors": self.errors, "samples": self.samples} if self.samples else {}
        return {**self.objectives, "constraints": self.constraints, "feasible": self.feasible,
                "load_cases": self.load_cases, **robust}


def simulate(study: Study, fmu: str, *, parameter_sets: Sequence[ParameterSet] = (),
             assignments: Mapping[str, float] | None = None, out: str | Path | None = None) -> Simulated:
    """Simulate the FMU's reference design with the parameter sets applied in order (in the FMU's
    units), then `assignments` over them, each checked as [fixed_parameters] are (StudyError,
    before anything runs); write its time series and figures into `out` (default
    runs/<timestamp>-simulate). A design that does not simulate raises DesignFailed."""
    assignments = dict(assignments or {})
    with Evaluator.open(study, fmu) as evaluator:
        variables = evaluator.runner.variables
        definitions = fmu_units(getattr(evaluator.runner, "model_description", None))
        overrides: dict[str, float] = {}
        for parameter_set in parameter_sets:
            overrides.update(in_fmu_units(parameter_set, variables, definitions))
        overrides.update(assignments)
        problems = override_problems(overrides, assignments, variables, Path(fmu).name)
        scattered = {e.parameter for e in study.robust.uncertain if not e.relative} if study.robust else set()
        problems += [f"{'--set' if name in assignments else '--parameters'} {name}: it scatters with an absolute "
                     "distribution in [[robust.uncertain]], which gives it its value in every sample; make its "
                     "scatter relative (to this value) or set it there" for name in overrides if name in scattered]
        if problems:
            raise StudyError(problems)
        names = [d.parameter for d in study.design_variables]
        reference = evaluator.reference_design
        x = reference.copy()
        for name, value in overrides.items():
            if name in names:
                x[names.index(name)] = value
        fixed = {name: value for name, value in overrides.items() if name not in names}
        evaluation = evaluator.evaluate(x, fixed=fixed, keep_responses=True)  # the nominal world's, for its responses
        samples: list[Evaluation] = []
        if study.robust is not None and evaluation.ok:
            robust, samples = sampled(evaluator, x, fixed)
            evaluation = dataclasses.replace(robust, responses=evaluation.responses)
            worlds = [_world(evaluator, study, x, s, fixed) for s in range(len(samples))]
        if not evaluation.ok:
            raise DesignFailed(study, str(evaluation.error))
        kept = evaluation.responses or {}
        responses = {case.name: Response(grid_of(case).output_times,
                                         dict(zip(evaluator.outputs_of(case.name), kept[case.name])))
                     for case in evaluator.cases}
        fed = {case.name: {name: values[::grid_of(case).output_every] for name, values in  # at the output times
                           evaluator.input_series(evaluator.parameters(x, fixed), case.name)[0].items()}
               for case in evaluator.cases}
        references = {case: evaluator.response(reference, case=case)  # nothing to draw: not simulated
                      for case, response in responses.items() if response.outputs}
        units, descriptions = evaluator.describe(list(dict.fromkeys(
            name for response in responses.values() for name in response.outputs)))
    label = ", ".join(f"{k}={v:g}" for k, v in overrides.items()) or "reference design"
    folder = Path(out or default_run_dir("simulate"))
    written = _write(study, folder, label, responses, fed, references, units, descriptions)
    if samples:
        written.append(_write_samples(folder / "samples.csv", study, samples, worlds))
    names = [*(o.name for o in study.objectives), *(c.name for c in study.constraints)]
    return Simulated(label, {o.name: float(v) for o, v in zip(study.objectives, evaluation.f)},
                     {c.name: float(v) for c, v in zip(study.constraints, evaluation.c)},
                     evaluation.feasible, evaluation.cases, responses, folder, written,
                     dict(zip(names, [*evaluation.f_se.tolist(), *evaluation.c_se.tolist()])), len(samples),
                     {c.name: violation(c, v) for c, v in zip(study.constraints, evaluation.c)},
                     {c.name: c.max_probability for c in study.constraints if c.max_probability is not None})


def _world(evaluator: Evaluator, study: Study, x: np.ndarray, sample: int, fixed: dict[str, float]
           ) -> dict[str, float]:
    """A sample's uncertain parameters: those of every load case by name, a load case's own as
    'name (case)'."""
    every = evaluator.sample_parameters(x, sample, fixed)
    own = {f"{name} ({case.name})": value for case in study.load_cases
           for name, value in evaluator.sample_parameters(x, sample, fixed, case.name).items() if name not in every}
    return {**every, **own}


def _write_samples(path: Path, study: Study, samples: list[Evaluation], worlds: list[dict[str, float]]) -> Path:
    """samples.csv: a row per sample (numbered from 1): its uncertain parameters' values (a load
    case's own as 'name (case)'), each objective's and constraint's value, and with load cases
    their values in each, 'name (case)'."""
    parameters = list(dict.fromkeys(name for world in worlds for name in world))
    items = [*(o.name for o in study.objectives), *(c.name for c in study.constraints)]
    per_case = [(case.name, name) for case in study.load_cases for name in items]
    header = ["sample", *parameters, *items, *(f"{name} ({case})" for case, name in per_case)]
    rows = [[s + 1, *(world[p] for p in parameters), *e.f.tolist(), *e.c.tolist(),
             *(e.cases.get(case, {}).get(name, np.nan) for case, name in per_case)]
            for s, (e, world) in enumerate(zip(samples, worlds))]
    np.savetxt(path, np.array(rows, dtype=float).reshape(len(rows), len(header)), delimiter=",",
               header=",".join(header), comments="", fmt="%.10g")
    return path


def _write(study: Study, out: Path, label: str, responses: dict[str, Response], fed: dict[str, dict[str, np.ndarray]],
           references: dict[str, Response], units: dict[str, str], descriptions: dict[str, str]) -> list[Path]:
    """Each load case's time series, and its responses against the reference design's where it has any."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CosimOptError(f"cannot create the output directory {out}: {e.strerror}; choose another --out") from None
    written = []
    for case, response in responses.items():
        suffix = f"_{case}" if study.load_cases else ""
        written.append(out / f"timeseries{suffix}.csv")
        _write_series(written[-1], response, fed[case])
        if case not in references:  # the objectives and constraints are all derived: no response to draw
            continue
        from cosim_opt.outputs import figures as plots  # matplotlib, only when there is something to draw
        where = f", load case {case}" if study.load_cases else ""
        fig = plots.time_responses(response.times, {f"design ({label})": response.outputs,
                                                    "reference design": references[case].outputs},
                                   units, f"{study.name}: design against the reference design{where}", descriptions)
        written.append(out / f"responses{suffix}.png")
        plots.save(fig, written[-1])
    return written


def _write_series(path: Path, response: Response, inputs: dict[str, np.ndarray]) -> None:
    columns = {"time_s": response.times, **inputs}
    columns.update(response.outputs)
    data = np.column_stack(list(columns.values()))
    np.savetxt(path, data, delimiter=",", header=",".join(columns), comments="", fmt="%.10g")
