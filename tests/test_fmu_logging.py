"""FMUs run with debug logging off unless asked (issue 25): no number changes, a failed design
keeps its reason, and with logging on its whole log is there."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim_opt.errors import SimulationError
from cosim_opt.fmi.runner import FMU_LOGGING, FmuRunner
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study_file import load_study

FMUS = Path(__file__).resolve().parent / "fmus"


@pytest.mark.slow
def test_logging_off_changes_no_number_and_keeps_the_failure_reason(native_fmu, monkeypatch):
    study = load_study(FMUS / "native.toml")
    runs = {}
    for logging in (False, True):
        monkeypatch.setenv(FMU_LOGGING, "1" if logging else "0")
        with Evaluator.open(study, native_fmu) as evaluator:
            assert evaluator.runner.debug_logging is logging
            assert evaluator.runner.loop_info["fmu_logging"] is logging
            outputs = evaluator.response(np.array([0.9, 1.2]), ["area", "u_mid", "y"]).outputs
            with pytest.raises(SimulationError) as failed:
                evaluator.objectives(np.array([0.1, 1.0]))
        runs[logging] = outputs, failed.value
    for name in ("area", "u_mid", "y"):
        np.testing.assert_array_equal(runs[False][0][name], runs[True][0][name])  # bit for bit
        assert np.abs(runs[False][0][name]).max() > 0
    quiet, chatty = runs[False][1], runs[True][1]
    assert quiet.log == ["[ERROR] planted error: p < 0.2"]  # the FMU's error, though logging is off
    assert (quiet.function, quiet.status, quiet.time_s) == (chatty.function, chatty.status, chatty.time_s)
    assert chatty.log[-1] == "[ERROR] planted error: p < 0.2"
    assert chatty.log.count("[OK] fmi2DoStep: a step begins") == 6  # steps at t = 0, 0.01, .., 0.05


@pytest.mark.slow
def test_the_default_is_logging_off(native_fmu, monkeypatch):
    monkeypatch.delenv(FMU_LOGGING, raising=False)
    with FmuRunner(native_fmu) as runner:
        assert runner.debug_logging is False
    with FmuRunner(native_fmu, debug_logging=True) as runner:
        assert runner.debug_logging is True


@pytest.mark.slow
def test_a_pythonfmu_fmu_keeps_its_error_messages_with_logging_off(halfcar_fmu, monkeypatch):
    # PythonFMU drops every message, errors included, with logging off: its error categories are turned on
    import dataclasses
    from cosim_opt.problem.study import paper_study
    refused = dataclasses.replace(paper_study(), fixed_parameters={"M": 0.0})
    values = {}
    for logging in ("0", "1"):
        monkeypatch.setenv(FMU_LOGGING, logging)
        with Evaluator.open(paper_study(), halfcar_fmu) as evaluator:
            values[logging] = evaluator.objectives(evaluator.reference_design)
        with Evaluator.open(refused, halfcar_fmu) as evaluator, pytest.raises(SimulationError) as failed:
            evaluator.objectives(evaluator.reference_design)
        assert any("parameter M = 0.0" in m and m.startswith("[ERROR]") for m in failed.value.log), failed.value.log
    np.testing.assert_array_equal(values["0"], values["1"])
