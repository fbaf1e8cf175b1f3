"""Figures drawn to PNG files: each only when what it shows changed since it was last drawn in
that folder (a key per file in the folder's .figures.json), the others on two processes.

This module does not import matplotlib (outputs.figures does, in whichever process draws), so a
report whose figures are all current never pays for it."""
from __future__ import annotations

import hashlib
import json
import multiprocessing
import multiprocessing.forkserver
import os
import pickle
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from importlib import metadata, util
from pathlib import Path
from typing import Any

from cosim_opt.execution.local import unguarded_main_script
from cosim_opt.execution.termination import deferred
from cosim_opt.files import write_atomic

KEYS = ".figures.json"  # {file: {"key": what it shows, "sha256": the file drawn}}
WORKERS = 2


@dataclass(frozen=True)
class Plot:
    """A figure to draw: the file, the builder of outputs.figures that makes it and its arguments
    (picklable: they go to another process)."""

    file: str
    builder: str
    args: tuple[Any, ...]


def draw_all(folder: Path, plots: list[Plot], workers: int = WORKERS) -> list[str]:
    """Every plot as folder/plot.file, drawing only those whose key or file changed (on up to
    `workers` processes; 1: in this one); returns the file names in order."""
    code = _code_version()
    keys = {plot.file: hashlib.sha256(code + pickle.dumps((plot.builder, plot.args), protocol=5)).hexdigest()
            for plot in plots}
    drawn = _read_keys(folder)
    stale = [plot for plot in plots if drawn.get(plot.file) != {"key": keys[plot.file],
                                                                  "sha256": _file_sha256(folder / plot.file)}]
    # a script without `if __name__ == "__main__":` would run again, whole, in each drawing process
    if min(workers, len(stale)) < 2 or unguarded_main_script() is not None or \
            not _in_processes(folder, stale, workers):
        for plot in stale:
            draw(folder, plot)
    if stale:
        entries = {plot.file: {"key": keys[plot.file], "sha256": _file_sha256(folder / plot.file)} for plot in plots}
        write_atomic(folder / KEYS, json.dumps(entries, indent=1) + "\n")
    return [plot.file for plot in plots]


def draw(folder: Path, plot: Plot) -> None:
    """One plot drawn and saved, in this process."""
    from cosim_opt.outputs import figures
    figures.save(getattr(figures, plot.builder)(*plot.args), folder / plot.file)


def _in_processes(folder: Path, plots: list[Plot], workers: int) -> bool:
    """The plots drawn on `workers` processes, or False if processes cannot be had here or one
    died (the caller then draws them). A figure's own error (a file that cannot be written) is
    raised as if it were drawn here."""
    # a signal waits for the figures (a few seconds): cut short, the pool's processes die with tracebacks
    with deferred(), ProcessPoolExecutor(min(workers, len(plots)), mp_context=_context(),
                                         initializer=_exit_with, initargs=(os.getpid(),)) as pool:
        try:
            futures = [pool.submit(draw, folder, plot) for plot in plots]  # each submit may start a process
        except OSError:  # a process limit, no memory
            return False
        try:
            for future in futures:
                future.result()
        except BrokenProcessPool:
            return False
    return True


def _exit_with(parent: int) -> None:
    """A drawing process ends when the process it draws for is gone (killed): nothing else
    would end it, and while it lives the server it was forked from lives on too."""
    def watch() -> None:
        while True:
            time.sleep(1.0)
            try:
                os.kill(parent, 0)
            except OSError:  # gone (or its number another user's process now)
                os._exit(0)

    threading.Thread(target=watch, daemon=True).start()


def start() -> None:
    """Start the server the drawing processes are forked from, if not yet: it imports matplotlib
    while this process gets the figures' data ready (none for a script that draw_all draws here)."""
    if unguarded_main_script() is not None:
        return
    _context()
    try:
        multiprocessing.forkserver.ensure_running()
    except OSError:
        pass  # no process to be had: the figures are drawn here


def _context() -> multiprocessing.context.BaseContext:
    """Processes forked from a fresh server, never from this process (it may hold a loaded
    PythonFMU); the server imports matplotlib and this program's main script once (the
    `cosim-opt` command's), which every process would otherwise import again."""
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["__main__", "cosim_opt.outputs.figures"])
    return context


def _code_version() -> bytes:
    """What else decides a figure's pixels: the source of outputs.figures and matplotlib's version."""
    spec = util.find_spec("cosim_opt.outputs.figures")
    assert spec is not None and spec.origin is not None
    return Path(spec.origin).read_bytes() + metadata.version("matplotlib").encode()


def _read_keys(folder: Path) -> dict[str, Any]:
    try:
        keys = json.loads((folder / KEYS).read_text())
    except (OSError, ValueError):
        return {}  # none yet, or unreadable: every figure is drawn again
    return keys if isinstance(keys, dict) else {}


def _file_sha256(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None
