"""SIGTERM ends a run wherever it lands, also inside a finalizer, where Python swallows exceptions."""
from __future__ import annotations

import os
import signal
import sys
import threading
import weakref

import numpy as np
import pytest

from cosim_opt.execution import termination
from cosim_opt.execution.local import SerialRunner
from cosim_opt.execution.termination import Terminated, deferred, handle_signals


@pytest.fixture
def sigterm_handled(monkeypatch):
    monkeypatch.setattr(termination._State, "terminated", threading.Event())
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)
    previous = signal.getsignal(signal.SIGTERM)
    handle_signals()
    yield
    signal.signal(signal.SIGTERM, previous)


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
            for _ in range(1000):  # the handler has run by now (it runs between bytecodes)
                pass
            finished.append(True)
    assert finished == [True]


@pytest.mark.usefixtures("sigterm_handled")
def test_the_next_command_in_the_same_process_starts_without_the_earlier_sigterm():
    sigterm_inside_a_finalizer()
    handle_signals()  # what every command does as it starts
    termination.raise_if_terminated()  # nothing pending
