"""One FMU or a system of FMUs, told apart by the path (.ssp, .ssd: a system), so that the
layers above open, read and describe either the same way."""
from __future__ import annotations

from pathlib import Path

from cosim_opt.fmi.loop_info import loop_info_for
from cosim_opt.fmi.model import Variable, describe_fmu, read_variables
from cosim_opt.fmi.runner import FmuRunner
from cosim_opt.fmi.system import MASTERS, is_system, read_system
from cosim_opt.fmi.system_runner import SystemRunner

__all__ = ["ModelRunner", "open_runner", "variables_of", "loop_info_for"]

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
