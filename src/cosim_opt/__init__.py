"""cosim-opt: multi-objective design optimisation of vehicles through FMI co-simulation.

The public API, for scripts and notebooks (imported on first use, so that a worker
process that needs only the evaluator does not pay for the optimiser and the plots):

    from cosim_opt import load_study, Evaluator, start, resume, RunStore, Settings
    study = load_study("my_study.toml")
    with Evaluator(study, "my_car.fmu") as problem:   # the problem: objectives, constraints, load cases
        evaluation = problem.evaluate(problem.reference_design)   # an Evaluation: f, g, c, status, cases
    outcome = start(study, "my_car.fmu", Settings(pop_size=40, generations=10), "runs/mine")
    outcome = start(study, "my_car.fmu", Settings(algorithm="surrogate", max_evaluations=300))

The surrogate also serves any Python function through its ask/tell (Surrogate.ask, .tell).
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    "Study": "study", "LoadCase": "study", "Objective": "study", "Constraint": "study",
    "DesignVariable": "study", "load_study": "study", "paper_study": "study", "write_study": "study",
    "Evaluator": "evaluate", "Evaluation": "records", "FmiFailure": "records", "Generation": "records",
    "Response": "records", "Settings": "optimize", "start": "runs", "resume": "runs", "rebuild": "runs",
    "RunOutcome": "runs", "RunStore": "store", "CosimOptError": "errors", "StudyError": "errors",
    "FmuError": "errors", "SimulationError": "errors", "AllDesignsFailed": "errors",
    "Optimiser": "study", "Surrogate": "surrogate", "SurrogateSettings": "surrogate",
}
__all__ = ["__version__", *_EXPORTS]

if TYPE_CHECKING:
    from .errors import AllDesignsFailed, CosimOptError, FmuError, SimulationError, StudyError
    from .evaluate import Evaluator
    from .optimize import Settings
    from .records import Evaluation, FmiFailure, Generation, Response
    from .runs import RunOutcome, rebuild, resume, start
    from .store import RunStore
    from .study import (Constraint, DesignVariable, LoadCase, Objective, Optimiser, Study, load_study, paper_study,
                        write_study)
    from .surrogate import Surrogate, SurrogateSettings


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'cosim_opt' has no attribute {name!r}")
    return getattr(importlib.import_module(f".{module}", __name__), name)
