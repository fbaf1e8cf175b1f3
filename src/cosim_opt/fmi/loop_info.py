"""The loop information: which co-simulation loop simulates an FMU or a system in this process
and how (for provenance.json and a run's first line), as a dictionary (`loop_info_for`, also
what a runner's `loop_info` gives) and in words (`loop_info_line`)."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cosim_opt.fmi.compiled import FMI1_REASON, compiled_loop
from cosim_opt.fmi.model import ModelDescription, describe_fmu, is_model_exchange
from cosim_opt.fmi.model_exchange import SOLVER
from cosim_opt.fmi.system import MASTERS, System, is_system, read_system

MODEL_EXCHANGE_REASON = "model exchange only"
FMU_LOGGING = "COSIM_OPT_FMU_LOGGING"  # set (not "0"): instantiate FMUs with debug logging on


def fmu_logging_requested() -> bool:
    """Whether this process (and the workers it starts, which inherit it) should log FMUs fully."""
    import os
    return os.environ.get(FMU_LOGGING, "") not in ("", "0")


def loop_info_for(subject: str | Path | ModelDescription | System, master: str | None = None, *,
                  compiled: bool = True, second_order: bool | Mapping[str, bool] = True,
                  fmu_logging: bool | None = None) -> dict[str, Any]:
    """Which loop simulates this FMU (a path or its model description) or system (a path or a
    System) in this process, without instantiating it: loop 'compiled' | 'python'; reason (why
    Python, else None); fmi_version (a system's versions joined); input_derivatives (the order an
    FMU that interpolates inputs is sent: 0 none, 1 ramps, 2 quadratics; a system's lowest);
    fmu_logging (debug logging on); for a system, master and components (in stepping order) too.
    second_order: False where an FMU refused second derivatives (a system's: per component)."""
    if isinstance(subject, (str, Path)):
        if not is_system(subject):
            return loop_info_for(describe_fmu(subject), compiled=compiled, second_order=second_order,
                                 fmu_logging=fmu_logging)
        system = read_system(subject)
        try:
            return loop_info_for(system, master, compiled=compiled, second_order=second_order,
                                 fmu_logging=fmu_logging)
        finally:
            system.close()
    if isinstance(subject, System):
        descriptions = {c.name: c.model_description for c in subject.components.values()}
    else:
        descriptions = {"": subject}
    library, why_not = compiled_loop() if compiled else (None, "asked for")
    if any(is_model_exchange(d) for d in descriptions.values()):
        library, why_not = None, f"{MODEL_EXCHANGE_REASON}: FMPy's {SOLVER} solver integrates it"
    elif any(d.fmiVersion == "1.0" for d in descriptions.values()):
        library, why_not = None, FMI1_REASON
    orders = [2 if (second_order if isinstance(second_order, bool) else second_order.get(name, True)) else 1
              for name, d in descriptions.items() if _interpolates(d)]
    info: dict[str, Any] = {
        "loop": "compiled" if library is not None else "python", "reason": None if library is not None else why_not,
        "fmi_version": " and ".join(sorted({d.fmiVersion for d in descriptions.values()})),
        "input_derivatives": min(orders) if orders else 0,
        "fmu_logging": fmu_logging_requested() if fmu_logging is None else fmu_logging}
    if isinstance(subject, System):
        info.update(master=master or MASTERS[0], components=subject.order())
    return info


def _interpolates(d: ModelDescription) -> bool:
    return d.fmiVersion == "2.0" and not is_model_exchange(d) and bool(d.coSimulation.canInterpolateInputs)


def loop_info_line(info: dict[str, Any], feeds: Mapping[str, Sequence[str]] | None = None) -> str:
    """The loop information in words, e.g. 'compiled loop, FMI 2.0, inputs as quadratics (derivatives 1, 2)'.

    feeds: each FMU input a study feeds -> the FMU inputs that take its slope (and curvature),
    none where the FMU gets the input alone; the line then says what each input gets (None: the
    inputs, unnamed, as the FMU takes them)."""
    loop = {"compiled": "compiled loop", "python": f"Python loop ({info['reason']})"}.get(info["loop"], info["loop"])
    order = info["input_derivatives"]
    alone = {0: "held across each step", 1: "as ramps (derivative 1)", 2: "as quadratics (derivatives 1, 2)"}[order]
    if (info.get("reason") or "").startswith(MODEL_EXCHANGE_REASON):
        alone = "interpolated by FMPy"
    inputs = f"inputs {alone}" if feeds is None else _fed_inputs(feeds, alone)
    logging = ", FMU debug logging on" if info["fmu_logging"] else ""
    system = f"system of {', '.join(info['components'])} ({info['master']}), " if info.get("components") else ""
    return f"{system}{loop}, FMI {info['fmi_version']}, {inputs}{logging}"


def _fed_inputs(feeds: Mapping[str, Sequence[str]], alone: str) -> str:
    """What each fed input gets, grouped: through its slope and curvature inputs, through its
    slope input, or by itself (`alone`: held, or as the loop sends its derivatives)."""
    groups = [(2, "as quadratics across each step through {} slope and curvature input"),
              (1, "as ramps across each step through {} slope input"), (0, alone)]
    parts = []
    for count, how in groups:
        names = [name for name, carriers in feeds.items() if len(carriers) == count]
        carriers = [c for name in names for c in feeds[name]]
        if names:
            whose = "their" if len(names) > 1 else "its"
            which = f"{'s' if len(carriers) > 1 else ''} {', '.join(carriers)}" if carriers else ""
            parts.append(f"{', '.join(names)} {how.format(whose)}{which}")
    return "; ".join(parts) or "no inputs"
