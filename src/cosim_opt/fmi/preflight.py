"""The first load of an FMU's library, in a child process: a damaged binary (a truncated .so,
a PythonFMU without its slave script) crashes that child with a signal, and the run says so,
instead of dying with a bus error and nothing printed. Worker processes, whose crash costs
only themselves, skip it (`contained_process()`)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from cosim_opt.errors import FmuError

_CHILD = """
import os, sys
from fmpy import read_model_description
from fmpy.simulation import instantiate_fmu
unzipdir = sys.argv[1]
try:
    instantiate_fmu(unzipdir, read_model_description(unzipdir), fmi_type="CoSimulation")
except Exception:
    os._exit(3)  # an error, not a crash: the parent meets it again and reports it
os._exit(0)  # loaded and instantiated; nothing else of the FMU's runs here
"""
TIMEOUT_S = 120.0
_checked: set[tuple[str, int, int]] = set()  # (file, size, mtime) loaded safely by this process
_contained = False


def contained_process() -> None:
    """This process is a worker whose crash its parent survives: load FMUs without a pre-flight."""
    global _contained
    _contained = True


def check_first_load(path: Path, unzipdir: Path) -> None:
    """Instantiate the FMU unpacked in `unzipdir` once in a child process (once per FMU file
    and process); FmuError if the child is killed by a signal or hangs."""
    stat = path.stat()
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if _contained or key in _checked or not sys.executable:
        return
    try:
        done = subprocess.run([sys.executable, "-c", _CHILD, str(unzipdir)], stdin=subprocess.DEVNULL,
                              capture_output=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise FmuError(f"{path.name}: the FMU's library did not finish loading in {TIMEOUT_S:g} s "
                       "(tried in a child process); the FMU hangs while it is instantiated") from None
    except OSError:
        return  # no interpreter to start: the load happens in this process, unguarded, as before
    if done.returncode < 0:
        number = -done.returncode
        try:
            name = f", {signal.Signals(number).name}"
        except ValueError:
            name = ""
        said = done.stderr.decode("utf-8", "replace").strip().splitlines()
        hint = f" (its last words: {said[-1][:200]})" if said else ""
        raise FmuError(f"{path.name}: the FMU's library crashed while loading (signal {number}{name}){hint}; "
                       "the FMU is damaged (a truncated binary, a missing file) or needs what this machine "
                       "lacks: rebuild or re-export it")
    if done.returncode == 0:
        _checked.add(key)
