"""A system of FMUs checked before it runs (`system_problems`: each component's interface,
connectors and bindings, every connection's two ends, algebraic loops, what a master cannot
step), and what `inspect --system` prints of it (`summary_lines`)."""
from __future__ import annotations

import difflib

from cosim_opt.fmi.model import is_model_exchange
from cosim_opt.fmi.system import REAL_TYPES, System, split_name
from cosim_opt.fmi.system_connectors import connector_problems


def summary_lines(system: System) -> list[str]:
    """What `cosim-opt inspect --system` prints before the variables: the components, the
    connections, the stepping order, the open inputs and the system's problems."""
    lines = [f"{system.path}: system {system.name}, {len(system.components)} components, "
             f"{len(system.connections)} connections"]
    for c in system.components.values():
        md = c.model_description
        lines.append(f"  component {c.name}: {c.fmu.name}, FMI {md.fmiVersion}, {md.generationTool or 'unknown tool'}"
                     + (", interpolates inputs" if c.interpolates_inputs else "") + f", {len(c.bindings)} bound values")
    lines += [f"  {c.start} -> {c.end}" for c in system.connections]
    problems = system_problems(system)
    if not problems:
        lines.append(f"stepping order (Gauss-Seidel): {', '.join(system.order())}")
    fed = set(system.sources())
    open_inputs = [n for n, v in system.variables.items() if v.causality == "input" and n not in fed]
    lines.append(f"open inputs (a study's signals feed them, or they keep their start values): "
                 f"{', '.join(open_inputs) or 'none'}")
    lines += [f"  problem: {p}" for p in problems]
    return lines


def system_problems(system: System) -> list[str]:
    """Why the system cannot be co-simulated as it is: each connection's ends exist with fitting
    causalities, types and units, no input fed twice, every connector's type its variable's,
    every component a co-simulation FMU of FMI 1, 2 or 3, at most one PythonFMU component, and no
    algebraic loop."""
    problems = list(system.problems) + ([] if system.components or system.skipped else
                                        ["the system has no components"])
    for c in system.components.values():
        problems += connector_problems(c.name, c.connectors, c.variables, c.fmu.name)
        if is_model_exchange(c.model_description):
            problems.append(f"component {c.name} ({c.fmu.name}) has no co-simulation interface; the system master "
                            "co-simulates: export it for co-simulation")
        if c.version not in (1, 2, 3):
            problems.append(f"component {c.name} ({c.fmu.name}) is FMI {c.model_description.fmiVersion}: "
                            "systems take FMI 1.0, 2.0 and 3.0 components")
    pythonfmu = [c.name for c in system.components.values() if c.is_pythonfmu]
    if len(pythonfmu) > 1:
        problems.append(f"components {', '.join(pythonfmu)} are PythonFMU FMUs: one process cannot load more than "
                        "one PythonFMU library (it crashes), so a system takes at most one; build the others in C")
    fed: dict[str, str] = {}
    for connection in system.connections:
        label = f"connection {connection.start} -> {connection.end}"
        ends = [_end_problem(system, connection.start, "output", label),
                _end_problem(system, connection.end, "input", label)]
        if any(ends) or any(split_name(n)[0] in system.skipped for n in (connection.start, connection.end)):
            problems += [p for p in ends if p]
            continue
        if connection.end in fed:
            problems.append(f"{connection.end} is fed twice, by {fed[connection.end]} and by {connection.start}; "
                            "an input takes one connection")
        fed[connection.end] = connection.start
        types = [system.variables[n].type for n in (connection.start, connection.end)]
        if not all(t in REAL_TYPES for t in types):
            problems.append(f"{label}: it connects {types[0]} to {types[1]}; connections carry real signals "
                            f"({' or '.join(REAL_TYPES)}) only")
        elif isinstance(converted := system.conversion(connection), str):
            problems.append(converted)
    if not problems:
        loop = system.algebraic_loop()
        if loop is not None:
            problems.append("algebraic loop (a cycle of direct feed-through, which a fixed-step master cannot "
                            f"solve): {' -> '.join(loop)}; break it, e.g. with an output that is a state")
    return problems


def _end_problem(system: System, full: str, causality: str, label: str) -> str | None:
    component, variable = split_name(full)
    if component in system.skipped:  # refused, with its reason, while reading
        return None
    if component not in system.components:
        return (f"{label}: no component {component!r} (the system has "
                f"{', '.join(system.components) or 'none'})")
    variables = system.components[component].variables
    if variable not in variables:
        close = difflib.get_close_matches(variable, [n for n, v in variables.items() if v.causality == causality], 3)
        hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
        return f"{label}: {system.components[component].fmu.name} has no variable {variable!r}{hint}"
    if variables[variable].causality != causality:
        return f"{label}: {full} is a{'n' if variables[variable].causality[0] in 'aeiou' else ''} " \
               f"{variables[variable].causality}, and a connection goes from an output to an input"
    return None
