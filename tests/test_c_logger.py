"""An FMU that logs every call whatever it is told costs no Python call per message (issue 32):
it logs into master.c's logger (fmi/c_log.py), read only when a design fails; the numbers and
the failure reasons are those of fmpy's Python logger."""
from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.errors import SimulationError
from cosim_opt.fmi.c_log import KEPT, WIDTH, CLog
from cosim_opt.fmi.compiled import compiled_loop
from cosim_opt.fmi.runner import FMU_LOGGING, FmuRunner
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study_file import load_study

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))
from native_fmus import NATIVE_XML, build_native_fmu  # noqa: E402

GOOD, FAILING = np.array([0.9, 1.2]), np.array([0.1, 1.0])  # native_fmi2.c: p < 0.2 fails at t = 0.05 s


@pytest.fixture(scope="module")
def always_logging_fmu(tmp_path_factory) -> Path:
    """tests/fmus/native_fmi2.c built to log every step whatever it is told (an OK message and a
    warning with printf arguments)."""
    folder = tmp_path_factory.mktemp("always_log")
    return build_native_fmu(TESTS / "fmus" / "native_fmi2.c", NATIVE_XML, "native", folder / "native.fmu",
                            ("ALWAYS_LOG",))


@pytest.fixture
def python_logger_calls(monkeypatch) -> list[int]:
    """How many times the FMU called the Python logger (FmuRunner._logger), counted."""
    calls = [0]
    logger = FmuRunner._logger

    def counted(self, *args):
        calls[0] += 1
        return logger(self, *args)
    monkeypatch.setattr(FmuRunner, "_logger", counted)
    return calls


@pytest.fixture
def library():
    library, why_not = compiled_loop()
    if library is None:
        pytest.skip(f"no compiled loop here: {why_not}")
    return library


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled loop", "Python loop"])
def test_an_fmu_logging_every_step_makes_no_python_call_and_keeps_its_reasons(always_logging_fmu, python_logger_calls,
                                                                              monkeypatch, compiled):
    study = load_study(TESTS / "fmus" / "native.toml")
    runs = {}
    for logging in ("0", "1"):
        monkeypatch.setenv(FMU_LOGGING, logging)
        python_logger_calls[0] = 0
        with Evaluator.open(study, always_logging_fmu) as evaluator:
            evaluator.runner.use_compiled_loop = compiled
            outputs = evaluator.response(GOOD, ["area", "u_mid", "y"]).outputs
            with pytest.raises(SimulationError) as failed:
                evaluator.objectives(FAILING)
            assert evaluator.runner.loop_info["loop"] == ("compiled" if compiled else "python")
        runs[logging] = outputs, failed.value, python_logger_calls[0]
    (quiet, quiet_failure, quiet_calls), (chatty, chatty_failure, chatty_calls) = runs["0"], runs["1"]
    assert quiet_calls == 0  # 100 steps of 2 messages and a failure: none through Python
    assert chatty_calls > 200  # --fmu-logging: fmpy's Python logger, every message
    for name in ("area", "u_mid", "y"):
        np.testing.assert_array_equal(quiet[name], chatty[name])
    assert quiet_failure.log[-1] == chatty_failure.log[-1] == "[ERROR] planted error: p < 0.2"
    assert "planted error: p < 0.2" in str(quiet_failure)
    warnings = [m for m in chatty_failure.log if not m.startswith("[OK]")]
    assert quiet_failure.log == warnings  # the warnings and the error, formatted in C as fmpy does
    assert quiet_failure.log[0] == "[WARNING] step 0 at t = 0 s, p = set"
    assert (quiet_failure.function, quiet_failure.status, quiet_failure.time_s) == \
        (chatty_failure.function, chatty_failure.status, chatty_failure.time_s)


def test_the_log_keeps_the_newest_warnings_and_errors_and_counts_every_message(library):
    log = CLog(library)
    try:
        fmi3_log = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
                                    ctypes.c_char_p)(log.fmi3_logger)
        for i in range(KEPT + 10):
            fmi3_log(log.address, 0, b"logAll", b"noise")  # OK: counted, not kept
            fmi3_log(log.address, 1 if i % 2 else 3, b"logAll", f"message {i}".encode())
        messages = list(log)
        assert len(log) == len(messages) == KEPT + 1
        assert messages[0] == "[...] 10 earlier warnings and errors not kept"
        assert messages[1] == "[ERROR] message 10" and messages[-1] == f"[WARNING] message {KEPT + 9}"
        assert log.counts() == {"OK": KEPT + 10, "WARNING": (KEPT + 10) // 2, "ERROR": (KEPT + 10) // 2}
        log.clear()
        assert list(log) == [] and log.counts() == {}
        fmi3_log(log.address, 4, b"logAll", b"x" * (2 * WIDTH))
        fmi3_log(log.address, 9, b"logAll", None)
        fmi3_log(None, 3, b"logAll", b"no environment: dropped")
        long, odd = log
        assert long == "[FATAL] " + "x" * (WIDTH - 4) + "..."
        assert odd == "[?] (null)" and log.counts() == {"FATAL": 1, "?": 1}
    finally:
        log.free()


def test_an_fmi2_message_is_formatted_with_its_arguments_in_c(library):
    log = CLog(library)
    try:
        fmi2_log = ctypes.cast(log.fmi2_logger, ctypes.c_void_p).value
        logger = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                                  ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p)(fmi2_log)
        logger(log.address, b"car", 3, b"logStatusError", b"%d springs of %s; 100%%", 3, b"steel")
        assert list(log) == ["[ERROR] 3 springs of steel; 100%"]
    finally:
        log.free()
