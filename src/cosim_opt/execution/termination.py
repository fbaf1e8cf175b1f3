"""How a run's main process ends on SIGTERM: as on Ctrl-C (what was stored is kept, the run
is marked interrupted and can be resumed)."""
from __future__ import annotations

import signal
import sys
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Callable, Iterator


class Terminated(KeyboardInterrupt):
    """SIGTERM in the main process, raised where it is: the run ends as on Ctrl-C (what was
    stored is kept, the run is marked interrupted and can be resumed)."""


class _State:
    terminated = threading.Event()  # set by SIGTERM, for as long as the process lives
    deferring = 0  # inside how many `deferred()` blocks the main thread is


def _terminate(signum: int, frame: object) -> None:
    _State.terminated.set()
    if not _State.deferring:
        raise Terminated("terminated (SIGTERM)")


@contextmanager
def deferred() -> Iterator[None]:
    """A block that SIGTERM does not cut in two (e.g. starting a worker process, whose start-up
    data a cut would leave half-written): the signal takes effect at its end."""
    _State.deferring += 1
    try:
        yield
    finally:
        _State.deferring -= 1
    if not _State.deferring:
        raise_if_terminated()


def raise_if_terminated() -> None:
    """Raise Terminated if SIGTERM came. The handler raises where the signal lands; when that is
    a finalizer or a weakref callback, Python swallows the exception, so the runners' loops
    ask again here, and the run still ends."""
    if _State.terminated.is_set():
        raise Terminated("terminated (SIGTERM)")


@dataclass(frozen=True)
class _QuietAboutTermination:
    """sys.unraisablehook: a swallowed Terminated is no error to print (raise_if_terminated
    raises it again); anything else goes to the hook that was there before."""

    previous: Callable[[Any], object]

    def __call__(self, unraisable: Any) -> None:
        if not isinstance(unraisable.exc_value, Terminated):
            self.previous(unraisable)


def handle_signals() -> None:
    """For a run's main process: SIGTERM raises Terminated; SIGXFSZ (a file-size limit) is
    ignored, so that a write fails with an OSError to report instead of a silent death."""
    if threading.current_thread() is threading.main_thread():  # Python sets handlers only there
        _State.terminated.clear()  # a command run in the same process after an earlier one ended on SIGTERM
        if hasattr(signal, "SIGXFSZ"):
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, _terminate)
        if not isinstance(sys.unraisablehook, _QuietAboutTermination):
            sys.unraisablehook = _QuietAboutTermination(sys.unraisablehook)
