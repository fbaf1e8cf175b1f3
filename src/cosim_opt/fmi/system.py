"""A system of FMUs, read without running it: an SSP 1.0 System Structure Description (an
`.ssp` archive, or an `.ssd` file beside its FMUs) with its components, their connections
and their parameter bindings, read with `fmpy.ssp.ssd` (validated against the SSP schema it
ships) and checked as a whole.

A system's variables are addressed `component.variable`. The parameter bindings are the
reference design: they become the start values of the flattened variables. The stepping
order (Gauss-Seidel) comes from the connection graph: a connection whose source output
depends directly on its component's inputs (direct feed-through, from the model structure)
is followed, so that its consumer gets the value of the current step, interpolated; a
state output is extrapolated from its past values, which a smooth signal allows. A cycle
of direct feed-through is an algebraic loop, which a fixed-step master cannot solve: it is
refused with its path.
"""
from __future__ import annotations

import difflib
import io
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

from cosim_opt.errors import FmuError
from cosim_opt.fmi.model import (ModelDescription, Variable, describe_fmu, is_model_exchange, read_variables,
                                 unsafe_members)
from cosim_opt.fmi.scratch import discard, process_folder

SYSTEM_SUFFIXES = (".ssp", ".ssd")
REAL_TYPES = ("Real", "Float64")  # what a connection of this master carries (FMI 2 Real = FMI 3 Float64)
SSD_NAME = "SystemStructure.ssd"


def is_system(path: str | Path) -> bool:
    """Whether a path names a system (.ssp or .ssd) rather than one FMU."""
    return Path(path).suffix.lower() in SYSTEM_SUFFIXES


@dataclass(frozen=True)
class Component:
    """One FMU of a system, under its component name."""

    name: str
    fmu: Path
    model_description: ModelDescription
    variables: dict[str, Variable]
    bindings: dict[str, float]  # the SSD's parameter values for this component, by variable name

    @property
    def version(self) -> int:
        return int(self.model_description.fmiVersion.split(".")[0])

    @property
    def interpolates_inputs(self) -> bool:
        """FMI 2 canInterpolateInputs: it takes input derivatives across a step."""
        return self.version == 2 and bool(self.model_description.coSimulation.canInterpolateInputs)

    @property
    def is_pythonfmu(self) -> bool:
        return "pythonfmu" in (self.model_description.generationTool or "").lower()

    @cached_property
    def feedthrough(self) -> dict[str, set[str]]:
        """Output name -> the inputs it depends on directly (a model structure that lists no
        dependencies means, as FMI says, all of them); read once per component."""
        inputs = {n for n, v in self.variables.items() if v.causality == "input"}
        out: dict[str, set[str]] = {}
        for unknown in self.model_description.outputs:
            deps = unknown.dependencies
            out[unknown.variable.name] = set(inputs) if deps is None else {d.name for d in deps if d.name in inputs}
        for name, v in self.variables.items():  # outputs the model structure forgot: assume the worst
            if v.causality == "output" and name not in out:
                out[name] = set(inputs)
        return out


@dataclass(frozen=True)
class Connection:
    start: str  # component.variable of an output
    end: str  # component.variable of an input


@dataclass
class System:
    """Components, connections and bindings of one SSD; `close()` deletes an unpacked archive."""

    path: Path
    name: str
    components: dict[str, Component]
    connections: tuple[Connection, ...]
    folder: Path | None = None  # where an .ssp was unpacked
    problems: list[str] = field(default_factory=list)  # found while reading (unknown bound names, ...)

    def close(self) -> None:
        if self.folder is not None:
            discard(self.folder)
            self.folder = None

    @property
    def variables(self) -> dict[str, Variable]:
        """Every component's variables as `component.variable`, with the SSD's bound values as start."""
        out = {}
        for c in self.components.values():
            for name, v in c.variables.items():
                full = f"{c.name}.{name}"
                start = _text(c.bindings[name]) if name in c.bindings else v.start
                out[full] = replace(v, name=full, start=start)
        return out

    def sources(self) -> dict[str, str]:
        """Each connected input -> the output that feeds it."""
        return {c.end: c.start for c in self.connections}

    def order(self) -> list[str]:
        """The Gauss-Seidel order: a component after those whose direct-feed-through outputs
        feed it (Kahn's topological sort; ties, and the rest of a cycle that is no algebraic
        loop, in the SSD's order)."""
        names = list(self.components)
        after: dict[str, set[str]] = {n: set() for n in names}  # component -> those it must follow
        for start, end in ((c.start, c.end) for c in self.connections):
            producer, output = split_name(start)
            consumer = split_name(end)[0]
            if producer != consumer and self.components[producer].feedthrough.get(output):
                after[consumer].add(producer)
        order: list[str] = []
        while len(order) < len(names):
            ready = [n for n in names if n not in order and after[n] <= set(order)]
            order.append(ready[0] if ready else next(n for n in names if n not in order))
        return order

    def algebraic_loop(self) -> list[str] | None:
        """A cycle of direct feed-through through connections, as its ports in order; or None."""
        edges: dict[str, list[str]] = {}
        for c in self.connections:
            edges.setdefault(c.start, []).append(c.end)
        for comp in self.components.values():
            for output, inputs in comp.feedthrough.items():
                for i in sorted(inputs):
                    edges.setdefault(f"{comp.name}.{i}", []).append(f"{comp.name}.{output}")
        state: dict[str, int] = {}  # 1 on the current path, 2 done
        path: list[str] = []

        def visit(node: str) -> list[str] | None:
            state[node] = 1
            path.append(node)
            for nxt in edges.get(node, []):
                if state.get(nxt) == 1:
                    return path[path.index(nxt):] + [nxt]
                if nxt not in state and (cycle := visit(nxt)) is not None:
                    return cycle
            path.pop()
            state[node] = 2
            return None

        for node in list(edges):
            if node not in state and (cycle := visit(node)) is not None:
                return cycle
        return None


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


def split_name(full: str) -> tuple[str, str]:
    """'front.k_spring' -> ('front', 'k_spring'); the variable may itself contain dots."""
    component, _, variable = full.partition(".")
    return component, variable


def _text(value: float) -> str:
    return repr(float(value))


def _number(parameter: Any) -> float:
    value = str(parameter.value)
    if parameter.type == "Boolean":
        return 1.0 if value.lower() in ("true", "1") else 0.0
    return float(value)


def _ssd_archive(path: Path) -> Any:
    """What fmpy's read_ssd opens: the .ssp itself, or an in-memory archive of a bare .ssd
    with the parameter files beside it (bindings name them relative to the SSD)."""
    if path.suffix.lower() == ".ssp":
        return str(path)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        z.write(path, SSD_NAME)
        for extra in path.parent.rglob("*"):
            if extra.suffix.lower() in (".ssv", ".ssm") and extra.is_file():
                z.write(extra, extra.relative_to(path.parent).as_posix())
    buffer.seek(0)
    return buffer


def _unpack_ssp(path: Path, workdir: Path | None) -> Path:
    """Extract an .ssp archive (refusing members that would land outside its folder)."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            unsafe = unsafe_members(names)
            if unsafe:
                raise FmuError(f"{path} holds paths that escape its folder, refused: {', '.join(unsafe[:5])}")
            if SSD_NAME not in names:
                raise FmuError(f"{path} is no SSP archive: it has no {SSD_NAME} at its root")
            folder = Path(tempfile.mkdtemp(prefix=f"{path.stem}-", dir=workdir or process_folder()))
            archive.extractall(folder)
    except (zipfile.BadZipFile, OSError) as e:
        raise FmuError(f"{path} is not a readable SSP archive (a zip file): {e}") from None
    return folder


def read_system(path: str | Path, workdir: str | Path | None = None) -> System:
    """Read and unpack a system; its own problems (see system_problems) are not raised here."""
    from fmpy.ssp.ssd import Component as SspComponent, read_ssd

    path = Path(path)
    if not path.is_file():
        raise FmuError(f"system file not found: {path}")
    if not is_system(path):
        raise FmuError(f"{path} is no system: give an .ssp archive or an .ssd file")
    folder = _unpack_ssp(path, None if workdir is None else Path(workdir)) if path.suffix.lower() == ".ssp" else None
    try:
        try:
            ssd = read_ssd(_ssd_archive(path), validate=True)
        except Exception as e:  # lxml's schema errors name the line and element
            raise FmuError(f"{path}: its System Structure Description is not valid SSP 1.0: {e}") from None
        root = folder if folder is not None else path.parent
        problems: list[str] = []
        system_bindings = _bindings(ssd.system, problems, f"{path.name}: system {ssd.system.name}")
        components: dict[str, Component] = {}
        for element in ssd.system.elements:
            if not isinstance(element, SspComponent):
                problems.append(f"{element.name}: nested systems are not supported; flatten the SSD into one system")
                continue
            components[element.name] = _component(element, root, path, system_bindings, problems)
        for name in system_bindings:
            if split_name(name)[0] not in components:
                problems.append(f"{path.name}: the system binds {name}, but it has no component "
                                f"{split_name(name)[0]!r}")
        connections = []
        for c in ssd.system.connections:
            if c.startElement is None or c.endElement is None:
                problems.append(f"connection {c.startElement or ''}.{c.startConnector} -> {c.endElement or ''}."
                                f"{c.endConnector}: connectors of the system itself are not supported; "
                                "connect components to components and feed open inputs from the study")
                continue
            connections.append(Connection(f"{c.startElement}.{c.startConnector}", f"{c.endElement}.{c.endConnector}"))
        return System(path, ssd.system.name or path.stem, components, tuple(connections), folder, problems)
    except BaseException:
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)
        raise


def _bindings(element: Any, problems: list[str], where: str) -> dict[str, float]:
    """The inline or referenced (.ssv) parameter values of an SSD element, by name."""
    out: dict[str, float] = {}
    for binding in element.parameterBindings:
        if any(m.mappingEntries for m in binding.parameterMapping):
            problems.append(f"{where}: parameter mappings (.ssm) are not supported; bind the values directly")
        prefix = binding.prefix or ""
        for parameter_set in binding.parameterValues:
            for p in parameter_set.parameters:
                if not p.name.startswith(prefix):
                    continue
                try:
                    out[p.name[len(prefix):]] = _number(p)
                except (TypeError, ValueError):
                    problems.append(f"{where}: parameter {p.name} = {p.value!r} ({p.type}) is not a number")
    return out


def _component(element: Any, root: Path, path: Path, system_bindings: dict[str, float],
               problems: list[str]) -> Component:
    source = root / (element.source or "")
    if not element.source or not source.is_file():
        raise FmuError(f"{path.name}: component {element.name}'s FMU {element.source!r} is not in the "
                       f"{'archive' if path.suffix.lower() == '.ssp' else 'folder of the SSD'}")
    model_description = describe_fmu(source)
    variables = read_variables(model_description)
    bindings = _bindings(element, problems, f"{path.name}: component {element.name}")
    bindings.update({split_name(n)[1]: v for n, v in system_bindings.items() if split_name(n)[0] == element.name})
    for name in bindings:
        if name not in variables:
            problems.append(f"{path.name}: component {element.name} binds {name}, which {source.name} does not have")
    return Component(element.name, source, model_description, variables, bindings)


def system_problems(system: System) -> list[str]:
    """Why the system cannot be co-simulated as it is: each connection's ends exist with fitting
    causalities and types, no input fed twice, every component a co-simulation FMU of FMI 2 or
    3, at most one PythonFMU component, and no algebraic loop."""
    problems = list(system.problems) + ([] if system.components else ["the system has no components"])
    for c in system.components.values():
        if is_model_exchange(c.model_description):
            problems.append(f"component {c.name} ({c.fmu.name}) has no co-simulation interface; the system master "
                            "co-simulates: export it for co-simulation")
        if c.version not in (2, 3):
            problems.append(f"component {c.name} ({c.fmu.name}) is FMI {c.model_description.fmiVersion}: "
                            "systems take FMI 2.0 and 3.0 components")
    pythonfmu = [c.name for c in system.components.values() if c.is_pythonfmu]
    if len(pythonfmu) > 1:
        problems.append(f"components {', '.join(pythonfmu)} are PythonFMU FMUs: one process cannot load more than "
                        "one PythonFMU library (it crashes), so a system takes at most one; build the others in C")
    fed: dict[str, str] = {}
    for connection in system.connections:
        label = f"connection {connection.start} -> {connection.end}"
        ends = [_end_problem(system, connection.start, "output", label),
                _end_problem(system, connection.end, "input", label)]
        if any(ends):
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
    if not problems:
        loop = system.algebraic_loop()
        if loop is not None:
            problems.append("algebraic loop (a cycle of direct feed-through, which a fixed-step master cannot "
                            f"solve): {' -> '.join(loop)}; break it, e.g. with an output that is a state")
    return problems


def _end_problem(system: System, full: str, causality: str, label: str) -> str | None:
    component, variable = split_name(full)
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
