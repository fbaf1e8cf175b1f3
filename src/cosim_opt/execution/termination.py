"""How a run's main process ends on Ctrl-C (SIGINT) or SIGTERM: what was stored is kept, the run
is marked interrupted and can be resumed (the message says how: `resumable`), and no design is
stored as failed for it.

The handlers raise where the signal lands, and also remember it: where Python swallows the
exception (a finalizer, a weakref callback) or an FMU's Python code turns it into a failed
step (PythonFMU reports any exception as fmi2Fatal), the runners ask again between designs
(`raise_if_interrupted`) and drop the design that the signal cut short.
"""
from __future__ import annotations

import shlex
import signal
import sys
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

from cosim_opt.errors import CosimOptError


class Terminated(KeyboardInterrupt):
    """SIGTERM in the main process: the run ends as on Ctrl-C."""


class _State:
    pending: int | None = None  # the signal that came, for as long as the process lives
    deferring = 0  # inside how many `deferred()` blocks the main thread is


def _interruption(signum: int) -> KeyboardInterrupt:
    return Terminated("terminated (SIGTERM)") if signum == signal.SIGTERM else KeyboardInterrupt()


def _interrupt(signum: int, frame: object) -> None:
    _State.pending = signum
    if not _State.deferring:
        raise _interruption(signum)


def raise_if_interrupted() -> None:
    """Raise what a SIGINT or SIGTERM that came raised where it landed (KeyboardInterrupt,
    Terminated), in case that was swallowed."""
    if _State.pending is not None:
        raise _interruption(_State.pending)


@contextmanager
def deferred() -> Iterator[None]:
    """A block that a signal does not cut in two (e.g. starting a worker process, whose start-up
    data a cut would leave half-written): the signal takes effect at its end."""
    _State.deferring += 1
    try:
        yield
    finally:
        _State.deferring -= 1
    if not _State.deferring:
        raise_if_interrupted()


@contextmanager
def resumable(run_dir: Path) -> Iterator[None]:
    """A block that, cut short by Ctrl-C or SIGTERM, leaves the run in run_dir for `cosim-opt
    resume`: the interrupt carries that command as a note (an FMU's or a file's failure that the
    signal caused becomes the interrupt, as in raise_if_interrupted)."""
    note = f"the run can go on: cosim-opt resume {shlex.quote(str(run_dir))}"
    try:
        yield
    except KeyboardInterrupt as interrupt:
        if note not in getattr(interrupt, "__notes__", ()):
            interrupt.add_note(note)
        raise
    except (CosimOptError, OSError):
        if _State.pending is None:
            raise
        cause = _interruption(_State.pending)
        cause.add_note(note)
        raise cause from None


@dataclass(frozen=True)
class _QuietAboutInterrupts:
    """sys.unraisablehook: a swallowed interrupt is no error to print (raise_if_interrupted
    raises it again); anything else goes to the hook that was there before."""

    previous: Callable[[Any], object]

    def __call__(self, unraisable: Any) -> None:
        if not isinstance(unraisable.exc_value, KeyboardInterrupt):
            self.previous(unraisable)


def handle_signals() -> None:
    """For a run's main process: SIGINT and SIGTERM raise (and are remembered); SIGXFSZ (a
    file-size limit) is ignored, so that a write fails with an OSError to report instead of a
    silent death."""
    if threading.current_thread() is threading.main_thread():  # Python sets handlers only there
        _State.pending = None  # a command run in the same process after an earlier one was interrupted
        if hasattr(signal, "SIGXFSZ"):
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, _interrupt)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not where it is ignored
            signal.signal(signal.SIGINT, _interrupt)
        if not isinstance(sys.unraisablehook, _QuietAboutInterrupts):
            sys.unraisablehook = _QuietAboutInterrupts(sys.unraisablehook)
