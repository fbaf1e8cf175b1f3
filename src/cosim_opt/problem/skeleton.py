"""What `cosim-opt inspect --skeleton` writes: a study for any FMU it can describe that runs
as it is, to prune and edit.

Every Real/Float input is fed a constant at its start value (hints for the other signals
follow as comments), every tunable or fixed Real/Float parameter with a range to vary is a
design variable (+-50 % of a non-zero start value, else its declared min..max), and every
Real/Float output is an objective (its RMS). The study's name is the model's name made a
file name; the FMU is named by the absolute path it was given.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from cosim_opt.errors import CosimOptError
from cosim_opt.fmi.runner import Variable
from cosim_opt.problem.fmu_checks import SIGNAL_TYPES
from cosim_opt.problem.metrics import METRICS
from cosim_opt.problem.names import as_file_name

DEFAULT_STOP_S = 10.0  # when the FMU's default experiment gives no stop time
DEFAULT_STEP_S = 0.01  # ... nor a step size

# one example of each signal but the constant, as a load case's inline table writes it
SIGNAL_HINTS: dict[str, dict[str, object]] = {
    "step": {"before": 0.0, "after": 1.0, "time_s": 1.0},
    "sine": {"amplitude": 1.0, "frequency_hz": 1.0},
    "chirp": {"amplitude": 1.0, "f0_hz": 0.5, "f1_hz": 20.0},
    "csv": {"csv_path": "input.csv", "column": "u"},
    "road": {"profile": "double_bump", "amplitude": 0.08, "speed_m_s": 30.0, "position_m": 0.0},
    "iso8608": {"iso_class": "C", "speed_m_s": 20.0, "seed": 1, "track": "left", "position_m": 0.0},
}


def study_skeleton(fmu: str, model_description: Any, variables: Mapping[str, Variable]) -> str:
    """The skeleton's TOML text for the FMU at path `fmu`, whose model description (fmpy's, from
    fmi.runner.describe_fmu) and variables (fmi.runner.read_variables) are given.

    Raises CosimOptError for an FMU that no study can optimise: no parameter to vary, or no
    Real/Float output or local to measure."""
    design = [_design_variable(v) for v in variables.values() if _settable_real(v)]
    if not any(lines for lines, _ in design):
        raise CosimOptError(f"{fmu} has no tunable or fixed Real parameter with a range to vary (a non-zero "
                            "start value, or a declared min and max): a study needs at least one design variable")
    measured = [v for v in variables.values() if v.causality == "output" and v.type in SIGNAL_TYPES] or \
               [v for v in variables.values() if v.causality == "local" and v.type in SIGNAL_TYPES]
    if not measured:
        raise CosimOptError(f"{fmu} has no Real/Float output or local variable: a study needs one to take "
                            "an objective from")
    name = model_description.modelName
    lines = [f"# Study skeleton for {_one_line(fmu)} ({_one_line(name)}, FMI {model_description.fmiVersion}).",
             "# It runs as it is; check every line and delete what you do not want. Every key: docs/studies.md",
             f"name = {_string(as_file_name(name))}", f"fmu = {_string(fmu)}", ""]
    lines += _simulation(model_description)
    lines += _inputs(variables)
    lines += ["", "# Design variables: the FMU's parameters that can be set before it starts."]
    for block, skipped in design:
        lines += block or [skipped]
    lines += _objectives(measured, variables)
    lines += _commented_constraint_and_load_case(measured[0].name, variables)
    return "\n".join(lines) + "\n"


def _simulation(md: Any) -> list[str]:
    ex = md.defaultExperiment
    stop = float(ex.stopTime) if ex is not None and ex.stopTime else DEFAULT_STOP_S
    step = float(ex.stepSize) if ex is not None and ex.stepSize else DEFAULT_STEP_S
    fixed = getattr(md.coSimulation, "fixedInternalStepSize", None)
    if fixed and not _whole_multiple(step, float(fixed)):  # FMI 3: the communication step must fit the FMU's own
        step = float(fixed)
    stop = max(1, math.ceil(stop / step - 1e-9)) * step  # a whole number of steps
    given = "the FMU's default experiment" if ex is not None and (ex.stopTime or ex.stepSize) else "assumed"
    return ["[simulation]", f"stop_time_s = {_number(stop, 12)}    # {given}",
            f"step_s = {_number(step, 12)}", f"output_interval_s = {_number(step, 12)}    # a whole multiple of step_s"]


def _whole_multiple(step: float, of: float) -> bool:
    n = step / of
    return round(n) >= 1 and abs(n - round(n)) <= 1e-9 * n


def _inputs(variables: Mapping[str, Variable]) -> list[str]:
    inputs = [v for v in variables.values() if v.causality == "input"]
    if not inputs:
        return ["", "# This FMU has no inputs: the study needs no [[inputs]]."]
    lines = ["", "# Inputs: each held at its start value (a constant signal). Other signals, each with its settings",
             "# (one key a line in [[inputs]], or as written here in a [[load_cases]]'s inputs = [...]):"]
    example = inputs[0].name
    for signal, settings in SIGNAL_HINTS.items():
        lines.append(f"#   {_inline({'input': example, 'signal': signal, **settings})}")
    lines.append('# Any signal also takes rate_input = "..." and curvature_input = "...": FMU inputs that receive '
                 "its slope and curvature.")
    for v in inputs:
        if v.type not in SIGNAL_TYPES:
            lines.append(f"# {_one_line(v.name)} ({v.type}) keeps its start value: signals feed "
                         f"{', '.join(SIGNAL_TYPES)} inputs only")
            continue
        lines += ["", "[[inputs]]", f"input = {_string(v.name)}" + _comment(v), 'signal = "constant"',
                  f"value = {_number(_finite(v.start) or 0.0, 17)}"]
    return lines


def _settable_real(v: Variable) -> bool:
    return v.causality == "parameter" and v.variability in ("tunable", "fixed") and v.type in SIGNAL_TYPES


def _design_variable(v: Variable) -> tuple[list[str], str]:
    """(the [[design_variables]] lines, or [] and a comment saying why it is not one)."""
    start = _finite(v.start)
    low_limit = _finite(v.min)
    high_limit = _finite(v.max)
    if start is not None and start != 0.0:
        low, high = sorted((_round(0.5 * start), _round(1.5 * start)))
    elif low_limit is not None and high_limit is not None:
        low, high = low_limit, high_limit
    else:
        return [], (f"# {_one_line(v.name)}: start value {v.start or 'none'} and no declared min and max, "
                    "so no range to vary it in: add it with bounds of your own")
    low = max(low, low_limit) if low_limit is not None else low
    high = min(high, high_limit) if high_limit is not None else high
    if not low < high:
        return [], f"# {_one_line(v.name)}: its declared min and max leave no range around its start value {v.start}"
    return (["", "[[design_variables]]", f"parameter = {_string(v.name)}", f"low = {_number(low, 17)}",
             f"high = {_number(high, 17)}", f"unit = {_string(v.unit or '')}",
             f"label = {_string(_one_line(v.description or v.name))}"], "")


def _objectives(measured: list[Variable], variables: Mapping[str, Variable]) -> list[str]:
    kind = "output" if measured[0].causality == "output" else "local variable (the FMU has no Real output)"
    lines = ["", f"# Objectives, each minimised: the RMS of every Real/Float {kind}. Other metrics:",
             f"# {', '.join(METRICS)};", "# window_s = [t0, t1] takes the metric over that span only."]
    other = [f"{_one_line(v.name)} ({v.type})" for v in variables.values()
             if v.causality == "output" and v.type not in SIGNAL_TYPES]
    if other:
        lines.append(f"# Not objectives (not Real/Float): {', '.join(other)}")
    for v in measured:
        lines += ["", "[[objectives]]", f"name = {_string(v.name)}", f"output = {_string(v.name)}",
                  'metric = "rms"', f"unit = {_string(v.unit or '')}"]
    return lines


def _commented_constraint_and_load_case(output: str, variables: Mapping[str, Variable]) -> list[str]:
    inputs = [v.name for v in variables.values() if v.causality == "input" and v.type in SIGNAL_TYPES]
    case_inputs = f"inputs = [{_inline({'input': inputs[0], 'signal': 'constant', 'value': 1.0})}]" if inputs else \
        "simulation = { stop_time_s = 5.0 }"
    return ["", "# A constraint every design must meet in every load case:", "# [[constraints]]",
            f"# name = {_string(_one_line(output) + '_limit')}", f"# output = {_string(_one_line(output))}",
            '# metric = "peak"', "# upper = 1.0      # and/or lower = ...",
            "", "# Load cases: without any, the study above is one. Each replaces the keys it names:",
            "# [[load_cases]]", '# name = "nominal"', "# [[load_cases]]", '# name = "other"', f"# {case_inputs}"]


def _finite(text: str | None) -> float | None:
    """A declared number, or None for none, an infinite one or one that is no number (an array's)."""
    try:
        value = float(text) if text is not None else None
    except ValueError:
        return None
    return value if value is not None and math.isfinite(value) else None


def _round(x: float) -> float:
    return float(f"{x:.6g}")


def _number(x: float, digits: int) -> str:
    """A TOML float: repr keeps '.0' and exponents; `digits` significant digits drop float noise."""
    return repr(float(f"{x:.{digits}g}"))


def _string(text: str) -> str:
    """A TOML basic string: JSON's escapes are TOML's."""
    return json.dumps(text)


def _inline(table: dict[str, object]) -> str:
    values = {k: _string(v) if isinstance(v, str) else repr(v) for k, v in table.items()}
    return "{ " + ", ".join(f"{k} = {v}" for k, v in values.items()) + " }"


def _one_line(text: str) -> str:
    """Text for a comment: any line break would end the comment and break the file."""
    return " ".join(text.split())


def _comment(v: Variable) -> str:
    words = " ".join(filter(None, (f"[{v.unit}]" if v.unit else "", v.description or "")))
    return f"    # {_one_line(words)}" if words.strip() else ""
