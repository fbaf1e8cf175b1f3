"""One FMU or a system of FMUs, told apart by the path (.ssp, .ssd: a system), so that the
layers above open, read and describe either the same way."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from cosim_opt.fmi.model import Variable, describe_fmu, read_variables
from cosim_opt.fmi.runner import FmuRunner, loop_info_of
from cosim_opt.fmi.system import is_system, read_system
from cosim_opt.fmi.system_runner import MASTERS, SystemRunner, system_loop_info

ModelRunner = FmuRunner | SystemRunner


def open_runner(path: str | Path, *, workdir: str | Path | None = None, master: str | None = None) -> ModelRunner:
    """An FmuRunner, or a SystemRunner for an .ssp or .ssd (master: its stepping, None the default)."""
    if is_system(path):
        return SystemRunner(path, workdir=workdir, master=master or MASTERS[0])
    return FmuRunner(path, workdir=workdir)


def variables_of(path: str | Path) -> tuple[dict[str, Variable], set[str]]:
    """(the variables of an FMU, or of a system as component.variable with its bound values as
    start; the inputs a system's connections feed)."""
    if not is_system(path):
        return read_variables(describe_fmu(path)), set()
    system = read_system(path)
    try:
        return system.variables, set(system.sources())
    finally:
        system.close()


def loop_info_for(path: str | Path, master: str | None = None) -> dict[str, Any]:
    """Which loop simulates this FMU or system in this process (fmi.runner.loop_info_of), without
    instantiating it; for a system, the components in stepping order too."""
    if not is_system(path):
        return loop_info_of(describe_fmu(path))
    system = read_system(path)
    try:
        return system_loop_info(system, master)
    finally:
        system.close()
