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
from cosim_opt.fmi.model import ModelDescription

# The child imports ctypes alone (fmpy would cost it a second): it loads the library as fmpy
# does (from its own folder) and calls fmi2Instantiate / fmi3InstantiateCoSimulation once.
_CHILD = """
import ctypes, os, sys
version, library, identifier, token, resources = sys.argv[1:]
os.chdir(os.path.dirname(library))
try:
    dll = ctypes.CDLL(library)
except OSError:
    os._exit(3)  # an error, not a crash: the parent meets it again and reports it
c = ctypes
if version == "2":
    logger = c.CFUNCTYPE(None, c.c_void_p, c.c_char_p, c.c_int, c.c_char_p, c.c_char_p)(lambda *a: None)
    libc = c.CDLL(None)
    class Callbacks(c.Structure):
        _fields_ = [("logger", type(logger)), ("allocate", c.c_void_p), ("free", c.c_void_p),
                    ("stepFinished", c.c_void_p), ("environment", c.c_void_p)]
    callbacks = Callbacks(logger, c.cast(libc.calloc, c.c_void_p), c.cast(libc.free, c.c_void_p), None, None)
    f = dll.fmi2Instantiate
    f.restype, f.argtypes = c.c_void_p, [c.c_char_p, c.c_int, c.c_char_p, c.c_char_p, c.c_void_p, c.c_int, c.c_int]
    instance = f(identifier.encode(), 1, token.encode(), resources.encode(), c.byref(callbacks), 0, 0)
else:
    logger = c.CFUNCTYPE(None, c.c_void_p, c.c_int, c.c_char_p, c.c_char_p)(lambda *a: None)
    f = dll.fmi3InstantiateCoSimulation
    f.restype = c.c_void_p
    f.argtypes = [c.c_char_p, c.c_char_p, c.c_char_p, c.c_bool, c.c_bool, c.c_bool, c.c_bool, c.c_void_p,
                  c.c_size_t, c.c_void_p, type(logger), c.c_void_p]
    instance = f(identifier.encode(), token.encode(), resources.encode(), False, False, False, False, None, 0,
                 None, logger, None)
os._exit(0 if instance else 3)  # instantiated; nothing else of the FMU runs here
"""
TIMEOUT_S = 120.0
_checked: set[tuple[str, int, int]] = set()  # (file, size, mtime) loaded safely by this process
_contained = False


def contained_process() -> None:
    """This process is a worker whose crash its parent survives: load FMUs without a pre-flight."""
    global _contained
    _contained = True


def check_first_load(path: Path, unzipdir: Path, model_description: ModelDescription) -> None:
    """Instantiate the FMU unpacked in `unzipdir` once in a child process (once per FMU file
    and process); FmuError if the child is killed by a signal or hangs."""
    from fmpy import platform, platform_tuple, sharedLibraryExtension
    stat = path.stat()
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if _contained or key in _checked or not sys.executable:
        return
    fmi3 = model_description.fmiVersion.startswith("3.")
    identifier = model_description.coSimulation.modelIdentifier
    library = unzipdir / "binaries" / (platform_tuple if fmi3 else platform) / (identifier + sharedLibraryExtension)
    resources = str(unzipdir / "resources") + os.sep if fmi3 else (unzipdir / "resources").as_uri()
    argv = ["3" if fmi3 else "2", str(library.absolute()), identifier, model_description.guid, resources]
    try:
        done = subprocess.run([sys.executable, "-c", _CHILD, *argv], stdin=subprocess.DEVNULL,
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
