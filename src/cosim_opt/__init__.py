"""cosim-opt: multi-objective design optimisation of vehicles through FMI co-simulation.

The public API, for scripts and notebooks (imported on first use, so that a worker
process that needs only the evaluator does not pay for the optimiser and the plots);
docs/python-api.md describes every name, what it returns and what it raises:

    from cosim_opt import load_study, Evaluator, start, resume, front_rows, RunStore, Settings
    study = load_study("my_study.toml")
    with Evaluator.open(study, "my_car.fmu") as problem:   # the problem: objectives, constraints, load cases
        evaluation = problem.evaluate(problem.reference_design)   # an Evaluation: f, g, c, status, cases
    outcome = start(study, "my_car.fmu", Settings(pop_size=40, generations=10), "runs/mine")
    outcome = start(study, "my_car.fmu", Settings(algorithm="surrogate", max_evaluations=300))
    rows = front_rows(outcome.run_dir)   # its pareto.csv: a dict per front design

The surrogate also serves any Python function through its ask/tell (Surrogate.ask, .tell).
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    **dict.fromkeys(("Study", "Simulation", "LoadCase", "DesignVariable", "Optimiser", "Execution", "paper_study"),
                    "problem.study"),
    **dict.fromkeys(("load_study", "write_study"), "problem.study_file"),
    **dict.fromkeys(("Objective", "Constraint"), "problem.objectives"),
    **dict.fromkeys(("Road", "Input"), "problem.signals"),
    **dict.fromkeys(("Robustness", "Uncertain"), "problem.uncertainty"),
    **dict.fromkeys(("Evaluation", "FmiFailure", "Generation", "Response"), "problem.records"),
    "Evaluator": "problem.evaluator",
    **dict.fromkeys(("Settings", "SurrogateSettings"), "optimisers.settings"),
    "Surrogate": "optimisers.surrogate",
    **dict.fromkeys(("start", "resume", "rebuild", "front_rows", "RunOutcome"), "campaigns.optimisation"),
    "RunStore": "campaigns.store",
    **dict.fromkeys(("CosimOptError", "StudyError", "FmuError", "SimulationError", "AllDesignsFailed"), "errors"),
}
__all__ = ["__version__", *_EXPORTS]

if TYPE_CHECKING:
    from cosim_opt.errors import AllDesignsFailed, CosimOptError, FmuError, SimulationError, StudyError
    from cosim_opt.problem.evaluator import Evaluator
    from cosim_opt.optimisers.settings import Settings
    from cosim_opt.problem.records import Evaluation, FmiFailure, Generation, Response
    from cosim_opt.campaigns.optimisation import RunOutcome, front_rows, rebuild, resume, start
    from cosim_opt.campaigns.store import RunStore
    from cosim_opt.problem.objectives import Constraint, Objective
    from cosim_opt.problem.signals import Input, Road
    from cosim_opt.problem.study import DesignVariable, Execution, LoadCase, Optimiser, Simulation, Study, paper_study
    from cosim_opt.problem.study_file import load_study, write_study
    from cosim_opt.problem.uncertainty import Robustness, Uncertain
    from cosim_opt.optimisers.settings import SurrogateSettings
    from cosim_opt.optimisers.surrogate import Surrogate


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'cosim_opt' has no attribute {name!r}")
    return getattr(importlib.import_module(f".{module}", __name__), name)
