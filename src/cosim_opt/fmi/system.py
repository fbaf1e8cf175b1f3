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

Every FMU of a system is in it (fmi/system_files.py), and what the SSD declares of its
connectors (types, units) is checked against the FMUs (fmi/system_connectors.py). What the
SSD says that cannot be co-simulated is a SystemDescriptionError: bad input, as a study that
does not fit its FMU is (the CLI exits 2).
"""
from __future__ import annotations

import math
import shutil
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

from cosim_opt.errors import FmuError, SystemDescriptionError
from cosim_opt.files import sha256_of
from cosim_opt.fmi.model import ModelDescription, Variable, describe_fmu, read_variables
from cosim_opt.fmi.scratch import discard
from cosim_opt.fmi.system_files import SSD_NAME, component_source, ssd_archive, unpack_ssp
from cosim_opt.fmi.system_connectors import (IDENTITY, Connector, Declarations, connection_conversion,
                                             end_unit, read_declarations, unit_conversion)
from cosim_opt.fmi.units import Unit, fmu_units

SYSTEM_SUFFIXES = (".ssp", ".ssd")
MASTERS = ("gauss-seidel", "jacobi")  # how a system's components are stepped together: the first is the default
REAL_TYPES = ("Real", "Float64")  # what a connection of this master carries (FMI 2 Real = FMI 3 Float64)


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
    connectors: dict[str, Connector] = field(default_factory=dict)  # as the SSD declares them, by name

    @property
    def version(self) -> int:
        return int(self.model_description.fmiVersion.split(".")[0])

    @property
    def interpolates_inputs(self) -> bool:
        """FMI 2 canInterpolateInputs: it takes input derivatives across a step."""
        return self.version == 2 and bool(self.model_description.coSimulation.canInterpolateInputs)

    @cached_property
    def units(self) -> dict[str, Unit]:
        """The FMU's UnitDefinitions by name."""
        return fmu_units(self.model_description)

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
    suppress_unit_conversion: bool = False  # the SSD's word: its ends' values pass as they are


@dataclass
class System:
    """Components, connections and bindings of one SSD; `close()` deletes an unpacked archive."""

    path: Path
    name: str
    components: dict[str, Component]
    connections: tuple[Connection, ...]
    folder: Path | None = None  # where an .ssp was unpacked
    problems: list[str] = field(default_factory=list)  # found while reading (unknown bound names, ...)
    units: dict[str, Unit] = field(default_factory=dict)  # the SSD's own unit definitions (ssd:Units)
    skipped: frozenset[str] = frozenset()  # elements refused while reading (nested systems): not reported again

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

    def conversion(self, connection: Connection) -> tuple[float, float] | str:
        """(gain, offset) the connection's consumer gets its source's value through (its ends'
        units converted), or why they do not convert; both ends must exist."""
        ends = []
        for full in (connection.start, connection.end):
            component, variable = split_name(full)
            c = self.components[component]
            ends.append((full, end_unit(c.connectors.get(variable), c.variables[variable]), c.units))
        return connection_conversion(f"connection {connection.start} -> {connection.end}", (ends[0], ends[1]),
                                     self.units, connection.suppress_unit_conversion)

    def conversions(self) -> dict[str, tuple[float, float]]:
        """Each connected input whose source's value is converted (another unit) -> (gain, offset);
        for a system without problems (system_problems)."""
        out = {}
        for c in self.connections:
            converted = self.conversion(c)
            if isinstance(converted, tuple) and converted != IDENTITY:
                out[c.end] = converted
        return out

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


def read_system(path: str | Path, workdir: str | Path | None = None) -> System:
    """Read and unpack a system; its own problems (see system_problems) are not raised here."""
    from fmpy.ssp.ssd import read_ssd

    path = Path(path)
    if not path.is_file():
        raise FmuError(f"system file not found: {path}")
    if not is_system(path):
        raise FmuError(f"{path} is no system: give an .ssp archive or an .ssd file")
    folder = unpack_ssp(path, None if workdir is None else Path(workdir)) if path.suffix.lower() == ".ssp" else None
    try:
        try:
            ssd = read_ssd(ssd_archive(path), validate=True)
        except Exception as e:  # lxml's schema errors name the line and element
            raise SystemDescriptionError([f"{path}: its System Structure Description is not valid SSP 1.0: "
                                          f"{e}"]) from None
        root = folder if folder is not None else path.parent
        declared = read_declarations((root / SSD_NAME if folder is not None else path).read_bytes())
        problems: list[str] = []
        system_bindings = _bindings(ssd.system, problems, f"{path.name}: system {ssd.system.name}")
        components: dict[str, Component] = {}
        skipped: set[str] = set()
        for element in ssd.system.elements:
            refused = _element_problem(element, declared.implementations.get(element.name))
            if element.name in components or element.name in skipped:
                problems.append(f"{path.name}: two components named {element.name!r}: a component's name must be "
                                "unique in its system (connections and bindings address it by name); rename one")
            elif refused is not None:
                problems.append(f"{path.name}: {refused}")
                skipped.add(element.name)
            else:
                components[element.name] = _component(element, root, path, system_bindings, declared, problems)
        for name in system_bindings:
            if split_name(name)[0] not in components and split_name(name)[0] not in skipped:
                problems.append(f"{path.name}: the system binds {name}, but it has no component "
                                f"{split_name(name)[0]!r}")
        connections = []
        for c, declaration in zip(ssd.system.connections, declared.connections):
            label = f"connection {c.startElement or ''}.{c.startConnector} -> {c.endElement or ''}.{c.endConnector}"
            if c.startElement is None or c.endElement is None:
                problems.append(f"{label}: connectors of the system itself are not supported; "
                                "connect components to components and feed open inputs from the study")
                continue
            if declaration.transformation is not None:
                problems.append(f"{label}: its ssc:{declaration.transformation} is not supported (the master passes "
                                "values as they are, converting units only); compute the transformed value in an FMU")
            connections.append(Connection(f"{c.startElement}.{c.startConnector}", f"{c.endElement}.{c.endConnector}",
                                          declaration.suppress_unit_conversion))
        return System(path, ssd.system.name or path.stem, components, tuple(connections), folder, problems,
                      declared.units, frozenset(skipped))
    except BaseException:
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)
        raise


def component_sha256(path: str | Path) -> dict[str, str]:
    """Each component's name -> the sha256 of its FMU file, as a run records them (an .ssd's
    FMUs lie beside it, outside what the .ssd's own hash covers)."""
    system = read_system(path)
    try:
        return {c.name: sha256_of(c.fmu) for c in system.components.values()}
    finally:
        system.close()


Bound = tuple[float, str | None, str]  # a bound value, the unit it is given in, its ssv type (Real, ...)
NUMBER_TYPES = ("Real", "Integer", "Boolean")  # the ssv value types that bind a number


def _bindings(element: Any, problems: list[str], where: str) -> dict[str, Bound]:
    """The inline or referenced (.ssv) parameter values of an SSD element, by name; a value of
    a type that is no number, or a parameter given twice in one parameter set, is refused."""
    out: dict[str, Bound] = {}
    for binding in element.parameterBindings:
        if any(m.mappingEntries for m in binding.parameterMapping):
            problems.append(f"{where}: parameter mappings (.ssm) are not supported; bind the values directly")
        prefix = binding.prefix or ""
        for parameter_set in binding.parameterValues:
            given: set[str] = set()
            for p in parameter_set.parameters:
                if not p.name.startswith(prefix):
                    continue
                if p.name in given:
                    problems.append(f"{where}: parameter {p.name} is given twice in its parameter set "
                                    f"{parameter_set.name or '(unnamed)'!r}: give each parameter once")
                    continue
                given.add(p.name)
                if p.type not in NUMBER_TYPES:
                    instead = " (an enumeration's item by its value, as ssv:Integer)" if p.type == "Enumeration" else ""
                    problems.append(f"{where}: parameter {p.name} is bound as ssv:{p.type} ({p.value!r}), which "
                                    f"cosim-opt does not set: bind ssv:Real, ssv:Integer or ssv:Boolean{instead}")
                    continue
                try:
                    value = _number(p)
                except (TypeError, ValueError):
                    problems.append(f"{where}: parameter {p.name} = {p.value!r} ({p.type}) is not a number")
                    continue
                if not math.isfinite(value):
                    problems.append(f"{where}: parameter {p.name} = {p.value!r} is not a finite number; "
                                    "bind a finite value")
                    continue
                out[p.name[len(prefix):]] = value, getattr(p, "unit", None), p.type
    return out


SYSTEM_TYPES = ("application/x-ssp-definition", "application/x-ssp-package")  # SSP's MIME types of a system


def _element_problem(element: Any, implementation: str | None) -> str | None:
    """Why an element of the SSD cannot be a component of this master (None: it can)."""
    from fmpy.ssp.ssd import Component as SspComponent, System as SspSystem

    nested = "nested systems are not supported: flatten the SSD into one system of FMUs"
    if isinstance(element, SspSystem):
        return f"{element.name} is a system inside the system; {nested}"
    if not isinstance(element, SspComponent):
        return f"{element.name}: signal dictionaries are not supported; connect components to components"
    if is_system(element.source or "") or element.type in SYSTEM_TYPES:
        return f"component {element.name}'s source {element.source!r} is a system; {nested}"
    if implementation not in (None, "any", "CoSimulation"):
        return (f"component {element.name} asks for implementation=\"{implementation}\", but the system "
                "master co-simulates every component: give implementation=\"CoSimulation\" (or leave it out)")
    return None


def _component(element: Any, root: Path, path: Path, system_bindings: dict[str, Bound], declared: Declarations,
               problems: list[str]) -> Component:
    source = component_source(element, root, path)
    model_description = describe_fmu(source)
    variables = read_variables(model_description)
    given = _bindings(element, problems, f"{path.name}: component {element.name}")
    given.update({split_name(n)[1]: v for n, v in system_bindings.items() if split_name(n)[0] == element.name})
    bindings: dict[str, float] = {}
    for name, (value, unit, kind) in given.items():
        where = f"{path.name}: component {element.name} binds {name} = {value!r}"
        if name not in variables:
            problems.append(f"{path.name}: component {element.name} binds {name}, which {source.name} does not have")
        elif kind == "Boolean" and variables[name].type != "Boolean":  # a number binds a Boolean as 0 or 1
            problems.append(f"{path.name}: component {element.name} binds {name} as ssv:Boolean, a type "
                            f"{source.name}'s {variables[name].type} {name} lacks: bind it as ssv:Real or ssv:Integer")
        elif (why := _binding_problem(value, variables[name])) is not None:
            problems.append(f"{where}, but {source.name} {why}; remove the binding or bind a parameter")
        elif unit and unit != variables[name].unit:  # converted as a parameter set's value is (--parameters)
            target, units = variables[name].unit, fmu_units(model_description)
            if not target:
                problems.append(f"{where} in {unit!r}, but {source.name} declares no unit for {name}: bind it in "
                                "the FMU's own terms, without a unit")
                continue
            converted = unit_conversion(unit, target, declared.units, units, units)
            if isinstance(converted, str):
                problems.append(f"{where} in {unit!r}, but {converted}, so it cannot be converted to "
                                f"{source.name}'s {target!r}: bind it in {target!r}")
            else:
                bindings[name] = converted[0] * value + converted[1]
        else:
            bindings[name] = value
    return Component(element.name, source, model_description, variables, bindings,
                     declared.connectors.get(element.name, {}))


def _binding_problem(value: float, v: Variable) -> str | None:
    """Why a bound value cannot be set before initialisation (fmi2SetReal and its kin would
    refuse it at every design): a variable the FMU computes or fixes, a value its type lacks."""
    if v.variability == "constant":
        return f"declares {v.name} a constant"
    if v.causality not in ("parameter", "input") and v.initial != "exact":
        return (f"declares {v.name} a{'n' if v.causality[0] in 'aeiou' else ''} {v.causality} that the FMU computes "
                f"(initial {v.initial or 'calculated'!r}), not a parameter, so no value can be set for it")
    if v.type == "Boolean" and value not in (0.0, 1.0):
        return f"declares {v.name} Boolean, which takes 0 (false) or 1 (true)"
    if v.type in ("String", "Binary", "Clock"):
        return f"declares {v.name} {v.type}, which takes no number"
    if v.type not in (*REAL_TYPES, "Float32", "Boolean") and not value.is_integer():
        return f"declares {v.name} {v.type}, which takes whole numbers"
    return None
