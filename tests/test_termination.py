"""SIGTERM ends a run wherever it lands, also inside a finalizer, where Python swallows exceptions."""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
import weakref

import numpy as np
import pytest

from cosim_opt.execution import termination
from cosim_opt.execution.local import SerialRunner
from cosim_opt.execution.termination import Terminated, deferred, handle_signals


FOUND: list[str] = []  # what the last sigterm_handled found before it set the handlers: said on a failure


@pytest.fixture
def sigterm_handled(monkeypatch):
    """The run's handlers, as a command sets them, whatever an earlier test in this process left:
    handle_signals keeps SIGINT as it finds it unless it is Python's default (a shell's ignore),
    so the handler is set here too, and neither signal blocked."""
    monkeypatch.setattr(termination._State, "pending", None)
    monkeypatch.setattr(termination._State, "deferring", 0)
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)
    previous = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    blocked = signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    FOUND[:] = [f"found SIGINT's handler {previous[1]!r}, blocked {sorted(blocked)}"]
    handle_signals()
    signal.signal(signal.SIGINT, termination._interrupt)
    yield
    signal.signal(signal.SIGTERM, previous[0])
    signal.signal(signal.SIGINT, previous[1])
    signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


class Thing:
    pass


def sigterm_inside_a_finalizer() -> None:
    thing = Thing()
    weakref.finalize(thing, os.kill, os.getpid(), signal.SIGTERM)
    del thing  # the handler runs inside the finalizer, whose exception Python swallows


class CountingEvaluator:
    def __init__(self) -> None:
        self.evaluated = 0

    def evaluate(self, x: np.ndarray, worker: str) -> None:
        self.evaluated += 1


@pytest.mark.usefixtures("sigterm_handled")
def test_a_sigterm_swallowed_by_a_finalizer_still_ends_the_run_before_the_next_design(capfd):
    sigterm_inside_a_finalizer()
    evaluator = CountingEvaluator()
    runner = SerialRunner(study=None, fmu="unused", evaluator=evaluator)  # type: ignore[arg-type]
    with pytest.raises(Terminated, match="SIGTERM"):
        runner.evaluate(np.zeros((3, 2)), lambda i, e: None)
    assert evaluator.evaluated == 0
    assert "Traceback" not in capfd.readouterr().err  # the swallowed one is no error to print


@pytest.mark.usefixtures("sigterm_handled")
def test_other_unraisable_exceptions_still_reach_the_previous_hook():
    seen = []
    sys.unraisablehook = seen.append
    handle_signals()
    thing = Thing()
    weakref.finalize(thing, lambda: 1 / 0)
    del thing
    assert [type(u.exc_value) for u in seen] == [ZeroDivisionError]


@pytest.mark.usefixtures("sigterm_handled")
def test_a_deferred_block_runs_to_its_end_and_then_ends_the_run():
    finished = []
    with pytest.raises(Terminated):
        with deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            deadline = time.monotonic() + 5.0
            while termination._State.pending is None and time.monotonic() < deadline:
                time.sleep(0.001)  # the handler runs between bytecodes once the signal has come
            finished.append(True)
    assert finished == [True]


@pytest.mark.usefixtures("sigterm_handled")
def test_the_next_command_in_the_same_process_starts_without_the_earlier_sigterm():
    sigterm_inside_a_finalizer()
    handle_signals()  # what every command does as it starts
    termination.raise_if_interrupted()  # nothing pending


class EvaluatorCutShort:
    """An FMU whose Python code takes the signal in its step: the step fails (PythonFMU makes
    fmi2Fatal of the exception), and the design comes back as failed."""

    def __init__(self, signum: int) -> None:
        self.signum = signum

    def evaluate(self, x: np.ndarray, worker: str) -> str:
        try:
            os.kill(os.getpid(), self.signum)
            # the handler runs here, between bytecodes, once the signal has reached the process: at
            # once as a rule, later when another thread takes it (a loop of a fixed length was not
            # always long enough in a full suite on a busy machine)
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:
                time.sleep(0.001)
        except KeyboardInterrupt:
            pass  # what PythonFMU's C layer does with it
        return "failed: fmi2DoStep returned fmi2Fatal"


@pytest.mark.usefixtures("sigterm_handled")
@pytest.mark.parametrize("signum, raised", [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, Terminated)])
def test_a_design_cut_short_by_a_signal_is_not_stored_as_failed_and_the_run_ends(signum, raised):
    stored = []
    runner = SerialRunner(study=None, fmu="unused", evaluator=EvaluatorCutShort(signum))  # type: ignore[arg-type]
    with pytest.raises(raised):
        runner.evaluate(np.zeros((3, 2)), lambda i, e: stored.append(e))
        pytest.fail(f"no {raised.__name__}; the fixture {FOUND[0]}")
    assert stored == []


@pytest.mark.usefixtures("sigterm_handled")
def test_an_fmu_failure_that_a_sigterm_caused_ends_the_command_as_terminated(monkeypatch, capsys):
    from cosim_opt import cli
    from cosim_opt.errors import CosimOptError

    def instantiate_cut_short(args: object) -> int:
        EvaluatorCutShort(signal.SIGTERM).evaluate(np.zeros(2), "main")  # the signal lands in the FMU's code
        raise CosimOptError("cannot instantiate car.fmu: Failed to instantiate model")

    monkeypatch.setattr(cli, "_runs", instantiate_cut_short)
    assert cli.main(["runs"]) == 143
    assert capsys.readouterr().err == "cosim-opt: terminated (SIGTERM)\n"
