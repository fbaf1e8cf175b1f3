"""The paper's half car split into C FMUs (body, two corners; semi-active corners and their
controllers), their model descriptions, the gcc build and the two SSP 1.0 systems built from them.

The variables of each component are declared once, here: the model description is written from
them and their start values are compiled into the binary (-DSTART_VALUES), so the two agree.
Value references follow component.h: parameters, then inputs, then outputs, numbered from 0.
"""
from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

HERE = Path(__file__).resolve().parent
GENERATION_TOOL = "cosim-opt fmu_src/split/build.py"


class BuildError(RuntimeError):
    """An FMU or a system cannot be built or did not validate."""


# -- the paper's values (SPEC sections 1 and 8) -----------------------------------------------
TABLE1 = {"M": 580.0, "I": 910.0, "mf": 40.0, "mr": 30.0, "a": 1.25, "b": 1.45}
REFERENCE = {"kf1": 10000.0, "kr1": 10000.0, "bf": 1000.0, "br": 1000.0, "kf2": 100000.0, "kr2": 100000.0}
G = 9.80665


def static_loads(p: dict[str, float]) -> tuple[float, float]:
    """The static front and rear wheel loads (N): g (M b/(a+b) + mf), g (M a/(a+b) + mr)."""
    wheelbase = p["a"] + p["b"]
    return G * (p["M"] * p["b"] / wheelbase + p["mf"]), G * (p["M"] * p["a"] / wheelbase + p["mr"])


FRONT_LOAD, REAR_LOAD = static_loads(TABLE1)
BODY = {"M": TABLE1["M"], "I": TABLE1["I"], "a": TABLE1["a"], "b": TABLE1["b"]}
FRONT = {"k_spring": REFERENCE["kf1"], "damping": REFERENCE["bf"], "k_tyre": REFERENCE["kf2"],
         "m_unsprung": TABLE1["mf"], "static_load": FRONT_LOAD}
REAR = {"k_spring": REFERENCE["kr1"], "damping": REFERENCE["br"], "k_tyre": REFERENCE["kr2"],
        "m_unsprung": TABLE1["mr"], "static_load": REAR_LOAD}
# The semi-active damper's range: 300 N s/m soft (a continuously variable damper's open valve, below the
# paper's softest passive damper, 500) to 4000 N s/m hard (twice its hardest, 2000; about critical
# damping of the body's bounce per corner, 2 sqrt(k m) ~ 3400 N s/m at the reference springs).
C_MIN, C_MAX = 300.0, 4000.0
# Reference gains: c_sky 2000 N s/m damps the body's bounce (0.86 Hz) at about 0.6 of critical,
# c_ground 1000 N s/m the wheel hop (8 Hz, critical ~ 4200 N s/m) at about 0.25.
C_SKY, C_GROUND = 2000.0, 1000.0


def semi_active(corner: dict[str, float]) -> dict[str, float]:
    """A passive corner's parameters with its damper made controllable over [C_MIN, C_MAX]."""
    return {"k_spring": corner["k_spring"], "c_min": C_MIN, "c_max": C_MAX, "k_tyre": corner["k_tyre"],
            "m_unsprung": corner["m_unsprung"], "static_load": corner["static_load"]}


CONTROLLER = {"c_sky": C_SKY, "c_ground": C_GROUND, "c_min": C_MIN, "c_max": C_MAX}


# -- the components ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Variable:
    """One variable of a component; depends_on (outputs only): the inputs it feeds through."""

    name: str
    unit: str
    description: str
    depends_on: tuple[str, ...] = ()


@dataclass(frozen=True)
class Component:
    """A C FMU: its source in this folder, its variables in value-reference order, their start values."""

    model_identifier: str
    source: str
    description: str
    parameters: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...]
    start: dict[str, float]  # every parameter; inputs start at 0 unless given
    defines: tuple[str, ...] = ()

    @property
    def variables(self) -> tuple[Variable, ...]:
        """All variables; the value reference of each is its position."""
        return self.parameters + self.inputs + self.outputs

    def start_values(self) -> list[float]:
        """Start values of the parameters then the inputs, as the C code takes them."""
        return [self.start.get(v.name, 0.0) for v in self.parameters + self.inputs]


def _v(name: str, unit: str, description: str, *depends_on: str) -> Variable:
    return Variable(name, unit, description, depends_on)


BODY_FMU = Component(
    "body", "body.c", "the half car's sprung mass: heave and pitch (nonlinear)",
    parameters=(_v("M", "kg", "sprung mass"), _v("I", "kg.m2", "pitch inertia"),
                _v("a", "m", "centre of gravity to front axle"), _v("b", "m", "centre of gravity to rear axle")),
    inputs=(_v("F_front", "N", "front suspension force on the body, upwards positive"),
            _v("F_rear", "N", "rear suspension force on the body, upwards positive")),
    outputs=(_v("z_front", "m", "front attachment height zc + a sin th"),
             _v("z_rear", "m", "rear attachment height zc - b sin th"),
             _v("v_front", "m/s", "front attachment velocity zc' + a th' cos th"),
             _v("v_rear", "m/s", "rear attachment velocity zc' - b th' cos th"),
             _v("acc_front", "m/s2", "front body acceleration zc'' + a th''", "F_front", "F_rear"),
             _v("acc_rear", "m/s2", "rear body acceleration zc'' - b th''", "F_front", "F_rear"),
             _v("zc", "m", "heave at the centre of gravity"), _v("theta", "rad", "pitch, front up")),
    start=BODY)

_CORNER_PARAMETERS = {
    "k_spring": _v("k_spring", "N/m", "suspension stiffness"),
    "damping": _v("damping", "N.s/m", "suspension damping"),
    "c_min": _v("c_min", "N.s/m", "softest damping the damper delivers"),
    "c_max": _v("c_max", "N.s/m", "hardest damping the damper delivers"),
    "k_tyre": _v("k_tyre", "N/m", "tyre stiffness"),
    "m_unsprung": _v("m_unsprung", "kg", "unsprung mass"),
    "static_load": _v("static_load", "N", "static wheel load (the states are measured from it)")}
_CORNER_INPUTS = (_v("z_body", "m", "height of the body's attachment point"),
                  _v("v_body", "m/s", "velocity of the body's attachment point"),
                  _v("z_road", "m", "road height under the tyre"))


def _corner_outputs(*force_inputs: str) -> tuple[Variable, ...]:
    return (_v("force", "N", "suspension force on the body, upwards positive", *force_inputs),
            _v("deflection", "m", "suspension deflection z - z_body", "z_body"),
            _v("tyre_deflection", "m", "tyre deflection z - z_road", "z_road"),
            _v("tyre_load", "N", "tyre load static_load + k_tyre (z_road - z)", "z_road"),
            _v("z", "m", "unsprung mass height"), _v("z_dot", "m/s", "unsprung mass velocity"))


CORNER_FMU = Component(
    "corner", "corner.c", "one corner of the half car: unsprung mass, suspension, tyre",
    parameters=tuple(_CORNER_PARAMETERS[n] for n in ("k_spring", "damping", "k_tyre", "m_unsprung", "static_load")),
    inputs=_CORNER_INPUTS, outputs=_corner_outputs("z_body", "v_body"), start=FRONT)
CORNER_SA_FMU = Component(
    "corner_sa", "corner.c", "one corner of the half car with a controllable damper",
    parameters=tuple(_CORNER_PARAMETERS[n]
                     for n in ("k_spring", "c_min", "c_max", "k_tyre", "m_unsprung", "static_load")),
    inputs=_CORNER_INPUTS + (_v("c_command", "N.s/m", "damping asked for, clipped to [c_min, c_max]"),),
    outputs=_corner_outputs("z_body", "v_body", "c_command")
    + (_v("damping", "N.s/m", "damping delivered", "c_command"),),
    start=semi_active(FRONT), defines=("SEMI_ACTIVE",))
CONTROLLER_FMU = Component(
    "controller", "controller.c", "skyhook + groundhook damping command for one corner",
    parameters=(_v("c_sky", "N.s/m", "skyhook gain"), _v("c_ground", "N.s/m", "groundhook gain"),
                _v("c_min", "N.s/m", "softest damping commanded"), _v("c_max", "N.s/m", "hardest damping commanded")),
    inputs=(_v("v_body", "m/s", "velocity of the body's attachment point"),
            _v("v_wheel", "m/s", "velocity of the unsprung mass")),
    outputs=(_v("c_command", "N.s/m", "damping command", "v_body", "v_wheel"),),
    start=CONTROLLER)


def model_description(component: Component, guid: str) -> str:
    """The FMI 2.0 co-simulation modelDescription.xml of the component."""
    index = {v.name: i + 1 for i, v in enumerate(component.variables)}
    kinds = [('causality="parameter" variability="fixed"', component.parameters),
             ('causality="input" variability="continuous"', component.inputs),
             ('causality="output" variability="continuous" initial="calculated"', component.outputs)]
    rows = []
    for kind, variables in kinds:
        for v in variables:
            start = "" if variables is component.outputs else f' start="{component.start.get(v.name, 0.0)!r}"'
            rows.append(f'    <ScalarVariable name="{v.name}" valueReference="{index[v.name] - 1}" {kind} '
                        f'description={quoteattr(v.description)}><Real unit="{v.unit}"{start}/></ScalarVariable>')
    feed_through = {v.name: " ".join(str(index[d]) for d in v.depends_on) for v in component.outputs}
    outputs = [f'      <Unknown index="{index[n]}" dependencies="{d}"/>' for n, d in feed_through.items()]
    initial = [f'      <Unknown index="{index[v.name]}"/>' for v in component.outputs]
    units = sorted({v.unit for v in component.variables})
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName="{component.model_identifier}" guid="{guid}"',
        f'    description={quoteattr(component.description)} generationTool="{GENERATION_TOOL}"',
        '    variableNamingConvention="flat" numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{component.model_identifier}" canHandleVariableCommunicationStepSize="true"',
        '      canInterpolateInputs="true" maxOutputDerivativeOrder="0"/>',
        "  <UnitDefinitions>", *(f'    <Unit name="{u}"/>' for u in units), "  </UnitDefinitions>",
        '  <DefaultExperiment startTime="0" stopTime="4.5" stepSize="0.001"/>',
        "  <ModelVariables>", *rows, "  </ModelVariables>",
        "  <ModelStructure>", "    <Outputs>", *outputs, "    </Outputs>",
        "    <InitialUnknowns>", *initial, "    </InitialUnknowns>", "  </ModelStructure>",
        "</fmiModelDescription>", ""])


def _guid(component: Component) -> str:
    """Changes with the sources and the declarations, so a rebuilt FMU that differs says so."""
    digest = hashlib.sha256(repr(component).encode())
    for name in (component.source, "component.h"):
        digest.update((HERE / name).read_bytes())
    h = digest.hexdigest()
    return f"{{{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}}}"


def build_component(component: Component, dest: Path) -> Path:
    """Compile the component with gcc against fmpy's FMI headers into the FMU dest; validate it."""
    if not sys.platform.startswith("linux"):
        raise BuildError(f"the split half car's C components build on Linux only (this is {sys.platform})")
    gcc = shutil.which("gcc")
    if gcc is None:
        raise BuildError("gcc is not on PATH: the split half car's C components need it (apt-get install gcc)")
    import fmpy
    from fmpy.validation import validate_fmu
    headers = Path(fmpy.__file__).parent / "c-code"
    start = ",".join(repr(float(x)) for x in component.start_values())
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as work:
        library = Path(work) / f"{component.model_identifier}.so"
        done = subprocess.run([gcc, "-shared", "-fPIC", "-O2", "-Wall", f"-DSTART_VALUES={start}",
                               f"-DDECLARED_NP={len(component.parameters)}", f"-DDECLARED_NU={len(component.inputs)}",
                               f"-DDECLARED_NY={len(component.outputs)}",
                               *(f"-D{d}" for d in component.defines), f"-I{headers}", f"-I{HERE}",
                               str(HERE / component.source), "-o", str(library), "-lm"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise BuildError(f"gcc failed on {component.source}: {done.stderr.strip()}")
        partial = dest.with_name(dest.name + ".partial")
        try:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("modelDescription.xml", model_description(component, _guid(component)))
                z.write(library, f"binaries/linux64/{component.model_identifier}.so")
            problems = validate_fmu(str(partial))
            if problems:
                raise BuildError(f"{dest.name} failed fmpy's validation: " + "; ".join(problems))
            partial.replace(dest)
        finally:
            partial.unlink(missing_ok=True)
    return dest


# -- the systems -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Element:
    """A component instance of a system and the parameter values bound to it."""

    name: str
    component: Component
    parameters: dict[str, float]


SSD_NAMESPACES = ('xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
                  'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
                  'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"')


def _connectors(component: Component) -> list[str]:
    kinds = [("parameter", component.parameters), ("input", component.inputs), ("output", component.outputs)]
    return [f'          <ssd:Connector name="{v.name}" kind="{kind}"><ssc:Real/></ssd:Connector>'
            for kind, variables in kinds for v in variables]


def _binding(element: Element) -> list[str]:
    values = [f'                <ssv:Parameter name="{n}"><ssv:Real value="{x!r}"/></ssv:Parameter>'
              for n, x in element.parameters.items()]
    return ["        <ssd:ParameterBindings>", "          <ssd:ParameterBinding>", "            <ssd:ParameterValues>",
            f'              <ssv:ParameterSet version="1.0" name="{element.name}">',
            "                <ssv:Parameters>", *values, "                </ssv:Parameters>",
            "              </ssv:ParameterSet>", "            </ssd:ParameterValues>",
            "          </ssd:ParameterBinding>", "        </ssd:ParameterBindings>"]


def wiring_problems(elements: Sequence[Element], connections: Sequence[tuple[str, str]]) -> list[str]:
    """Connections that do not run from an element's output to another's input, each input fed once."""
    kinds = {f"{e.name}.{v.name}": kind for e in elements
             for kind, variables in (("output", e.component.outputs), ("input", e.component.inputs))
             for v in variables}
    problems = [f"{start} -> {end}: {start} is not an output"
                for start, end in connections if kinds.get(start) != "output"]
    problems += [f"{start} -> {end}: {end} is not an input" for start, end in connections if kinds.get(end) != "input"]
    ends = [end for _, end in connections]
    problems += [f"{end} is fed twice" for end in sorted(set(ends)) if ends.count(end) > 1]
    unknown = [f"{e.name}.{n} is not a parameter of {e.component.model_identifier}" for e in elements
               for n in e.parameters if n not in {v.name for v in e.component.parameters}]
    return problems + unknown


def system_structure(name: str, elements: Sequence[Element], connections: Sequence[tuple[str, str]]) -> str:
    """SystemStructure.ssd (SSP 1.0) of the elements, each FMU under resources/."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription {SSD_NAMESPACES} version="1.0" name="{name}"',
             f'    generationTool="{GENERATION_TOOL}">',
             f'  <ssd:System name="{name}">', "    <ssd:Elements>"]
    for e in elements:
        lines += [f'      <ssd:Component name="{e.name}" type="application/x-fmu-sharedlibrary" '
                  f'source="resources/{e.component.model_identifier}.fmu" implementation="CoSimulation">',
                  "        <ssd:Connectors>", *_connectors(e.component), "        </ssd:Connectors>",
                  *_binding(e), "      </ssd:Component>"]
    lines += ["    </ssd:Elements>", "    <ssd:Connections>"]
    for start, end in connections:
        (a, x), (b, y) = start.split(".", 1), end.split(".", 1)
        lines.append(f'      <ssd:Connection startElement="{a}" startConnector="{x}" '
                     f'endElement="{b}" endConnector="{y}"/>')
    lines += ["    </ssd:Connections>", "  </ssd:System>",
              '  <ssd:DefaultExperiment startTime="0" stopTime="4.5"/>', "</ssd:SystemStructureDescription>", ""]
    return "\n".join(lines)


def write_ssp(dest: Path, name: str, elements: Sequence[Element], connections: Sequence[tuple[str, str]],
              fmus: dict[str, Path]) -> Path:
    """Zip the system's SSD and its FMUs (fmus: model identifier -> built FMU) into dest; validate it."""
    problems = wiring_problems(elements, connections)
    if problems:
        raise BuildError(f"{dest.name}: " + "; ".join(problems))
    from fmpy.ssp.ssd import read_ssd
    partial = dest.with_name(dest.name + ".partial")
    try:
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", system_structure(name, elements, connections))
            for identifier in sorted({e.component.model_identifier for e in elements}):
                z.write(fmus[identifier], f"resources/{identifier}.fmu")
        try:
            read_ssd(str(partial), validate=True)
        except Exception as e:  # fmpy raises a bare Exception with the schema's complaints
            raise BuildError(f"{dest.name} failed SSP 1.0 validation: {e}") from None
        partial.replace(dest)
    finally:
        partial.unlink(missing_ok=True)
    return dest


HALFCAR_SPLIT = (
    [Element("body", BODY_FMU, BODY), Element("front", CORNER_FMU, FRONT), Element("rear", CORNER_FMU, REAR)],
    [("body.z_front", "front.z_body"), ("body.v_front", "front.v_body"), ("front.force", "body.F_front"),
     ("body.z_rear", "rear.z_body"), ("body.v_rear", "rear.v_body"), ("rear.force", "body.F_rear")])
SEMI_ACTIVE = (
    [Element("body", BODY_FMU, BODY), Element("front", CORNER_SA_FMU, semi_active(FRONT)),
     Element("rear", CORNER_SA_FMU, semi_active(REAR)), Element("front_controller", CONTROLLER_FMU, CONTROLLER),
     Element("rear_controller", CONTROLLER_FMU, CONTROLLER)],
    HALFCAR_SPLIT[1] + [
        ("body.v_front", "front_controller.v_body"), ("front.z_dot", "front_controller.v_wheel"),
        ("front_controller.c_command", "front.c_command"),
        ("body.v_rear", "rear_controller.v_body"), ("rear.z_dot", "rear_controller.v_wheel"),
        ("rear_controller.c_command", "rear.c_command")])
COMPONENTS = (BODY_FMU, CORNER_FMU, CORNER_SA_FMU, CONTROLLER_FMU)


def build_systems(dest_dir: Path) -> list[Path]:
    """Build the four C FMUs and write halfcar_split.ssp and semi_active.ssp into dest_dir."""
    dest_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as work:
        fmus = {c.model_identifier: build_component(c, Path(work) / f"{c.model_identifier}.fmu") for c in COMPONENTS}
        return [write_ssp(dest_dir / f"{name}.ssp", name, elements, connections, fmus)
                for name, (elements, connections) in (("halfcar_split", HALFCAR_SPLIT), ("semi_active", SEMI_ACTIVE))]
