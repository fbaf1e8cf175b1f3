"""Native test FMUs written in C: their model descriptions, and a build with the machine's gcc
against the FMI headers that fmpy ships (used by the tests and by benchmarks/bench_native.py)."""
from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

NAMES = ["M", "I", "mf", "mr", "a", "b", "kf1", "kr1", "bf", "br", "kf2", "kr2"]
START = [580, 910, 40, 30, 1.25, 1.45, 10000, 10000, 1000, 1000, 100000, 100000]
OUTPUTS = ["acc_front", "acc_rear", "defl_front", "defl_rear"]

NATIVE_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="native" guid="{{7d1c5e2a-native-test}}"
    generationTool="gcc (cosim-opt tests)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="native" canHandleVariableCommunicationStepSize="true"
      canInterpolateInputs="true" maxOutputDerivativeOrder="0"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <ScalarVariable name="p" valueReference="0" causality="parameter" variability="tunable"><Real start="0.9"/></ScalarVariable>
    <ScalarVariable name="q" valueReference="1" causality="parameter" variability="tunable"><Real start="1.0"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="2" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="3" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="area" valueReference="4" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="last_du" valueReference="5" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="u_mid" valueReference="6" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="4"/><Unknown index="5"/><Unknown index="6"/><Unknown index="7"/></Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


def build_native_fmu(source: Path, xml: str, model_identifier: str, dest: Path, defines: tuple[str, ...] = ()) -> Path:
    """Compile a C FMU with the machine's gcc against the FMI headers that fmpy ships."""
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    library = dest.parent / f"{model_identifier}.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", *(f"-D{d}" for d in defines), f"-I{headers}", str(source),
                    "-o", str(library), "-lm"],
                   check=True, capture_output=True, text=True)
    with zipfile.ZipFile(dest, "w") as z:
        z.writestr("modelDescription.xml", xml)
        platform = "x86_64-linux" if 'fmiVersion="3.0"' in xml else "linux64"
        z.write(library, f"binaries/{platform}/{model_identifier}.so")
    return dest



def halfcar_native_xml() -> str:
    """The model description of tests/fmus/halfcar_native.c."""
    rows = [f'<ScalarVariable name="{n}" valueReference="{i}" causality="parameter" variability="tunable">'
            f'<Real start="{s}"/></ScalarVariable>' for i, (n, s) in enumerate(zip(NAMES, START))]
    rows += [f'<ScalarVariable name="{n}" valueReference="{12 + i}" causality="input" variability="continuous">'
             '<Real start="0"/></ScalarVariable>' for i, n in enumerate(("z01", "z02"))]
    rows += [f'<ScalarVariable name="{n}" valueReference="{14 + i}" causality="output" variability="continuous" '
             'initial="exact"><Real start="0"/></ScalarVariable>' for i, n in enumerate(OUTPUTS)]
    outputs = "".join(f'<Unknown index="{15 + i}"/>' for i in range(4))
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" modelName="halfcar_native" '
            'guid="{halfcar-native}" generationTool="gcc" numberOfEventIndicators="0">'
            '<CoSimulation modelIdentifier="halfcar_native" canHandleVariableCommunicationStepSize="true" '
            'canInterpolateInputs="true"/><ModelVariables>' + "".join(rows) +
            f"</ModelVariables><ModelStructure><Outputs>{outputs}</Outputs></ModelStructure></fmiModelDescription>")


NATIVE3_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="native3" instantiationToken="{native3-test}"
    generationTool="gcc (cosim-opt tests)">
  <CoSimulation modelIdentifier="native3" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="p" valueReference="1" causality="parameter" variability="tunable" start="0.9"/>
    <Float64 name="u" valueReference="2" causality="input" variability="continuous" start="0"/>
    <Float64 name="y" valueReference="3" causality="output" variability="continuous"/>
    <Float64 name="area" valueReference="4" causality="output" variability="continuous"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3"/><Output valueReference="4"/>
  </ModelStructure>
</fmiModelDescription>
"""


def stop2_xml(*, variable_step: bool = True, step_s: float = 0.01) -> str:
    """tests/fmus/stop_fmi2.c: asks to stop at t_stop (fmi2Discard + fmi2Terminated)."""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="stop2" guid="{{stop2-test}}" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="stop2" canHandleVariableCommunicationStepSize="{str(variable_step).lower()}"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="{step_s}"/>
  <ModelVariables>
    <ScalarVariable name="t_stop" valueReference="0" causality="parameter" variability="tunable"><Real start="0.5"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="1" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="2" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="area" valueReference="3" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="count" valueReference="4" causality="output" variability="discrete" initial="exact"><Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="3"/><Unknown index="4"/><Unknown index="5"/></Outputs></ModelStructure>
</fmiModelDescription>
"""


def stop3_xml(*, fixed_step_s: float | None = None) -> str:
    """tests/fmus/stop_fmi3.c: asks to stop at t_stop (terminateSimulation); a Float32 input."""
    fixed = f' fixedInternalStepSize="{fixed_step_s}"' if fixed_step_s else ""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="stop3" instantiationToken="{{stop3-test}}">
  <CoSimulation modelIdentifier="stop3" canHandleVariableCommunicationStepSize="true"{fixed}/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="t_stop" valueReference="1" causality="parameter" variability="tunable" start="0.5"/>
    <Float32 name="u" valueReference="2" causality="input" variability="continuous" start="0"/>
    <Float64 name="y" valueReference="3" causality="output" variability="continuous"/>
    <Float32 name="u_seen" valueReference="4" causality="output" variability="continuous"/>
    <Int32 name="n" valueReference="5" causality="output" variability="discrete"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3"/><Output valueReference="4"/><Output valueReference="5"/>
  </ModelStructure>
</fmiModelDescription>
"""


FMI1_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="1.0" modelName="fmi1cs" modelIdentifier="fmi1cs" guid="{fmi1cs-test}"
    numberOfContinuousStates="0" numberOfEventIndicators="0">
  <ModelVariables>
    <ScalarVariable name="k" valueReference="0" variability="parameter"><Real start="2"/></ScalarVariable>
    <ScalarVariable name="y0" valueReference="1" variability="parameter"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="2" causality="input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="3" causality="output"><Real start="1"/></ScalarVariable>
  </ModelVariables>
  <Implementation><CoSimulation_StandAlone>
    <Capabilities canHandleVariableCommunicationStepSize="true" canHandleEvents="true"/>
  </CoSimulation_StandAlone></Implementation>
</fmiModelDescription>
"""


def oscillator_xml(*, co_simulation: bool) -> str:
    """tests/fmus/oscillator_me.c: model exchange, and with co_simulation both interfaces."""
    cs = '<CoSimulation modelIdentifier="oscillator" canHandleVariableCommunicationStepSize="true"/>' \
        if co_simulation else ""
    rows = [("x", "output", "continuous", 'initial="calculated"', ""),
            ("v", "local", "continuous", 'initial="calculated"', ""),
            ("der_x", "local", "continuous", 'initial="calculated"', ' derivative="1"'),
            ("der_v", "local", "continuous", 'initial="calculated"', ' derivative="2"'),
            ("k", "parameter", "tunable", "", ' start="40"'),
            ("c", "parameter", "tunable", "", ' start="1"'),
            ("m", "parameter", "tunable", "", ' start="1"'),
            ("u", "input", "continuous", "", ' start="0"'),
            ("crossings", "output", "discrete", 'initial="calculated"', ""),
            ("x0", "parameter", "tunable", "", ' start="0.1"'),
            ("stop_after", "parameter", "tunable", "", ' start="0"')]
    variables = "".join(
        f'<ScalarVariable name="{n}" valueReference="{i}" causality="{c}" variability="{v}" {init}>'
        f'<Real{extra}/></ScalarVariable>\n' for i, (n, c, v, init, extra) in enumerate(rows))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="oscillator" guid="{{oscillator-test}}"
    numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="oscillator"/>{cs}
  <ModelVariables>
{variables}  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1"/><Unknown index="9"/></Outputs>
    <Derivatives><Unknown index="3"/><Unknown index="4"/></Derivatives>
    <InitialUnknowns><Unknown index="1"/><Unknown index="2"/><Unknown index="3"/><Unknown index="4"/>
      <Unknown index="9"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


SSD_NAMESPACES = ('xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
                  'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
                  'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"')


def write_ssp(dest: Path, components: dict[str, Path], connections: list[tuple[str, str]],
              bindings: dict[str, dict[str, float]] | None = None, *, ssd_only: bool = False) -> Path:
    """A test system: components (name -> FMU file, stored as resources/<file name>), connections
    ('A.y', 'B.u'), inline parameter bindings per component. ssd_only: write dest (an .ssd) and
    copy the FMUs beside it instead of an .ssp archive."""
    import shutil
    elements = []
    for name, fmu in components.items():
        values = "".join(f'<ssv:Parameter name="{p}"><ssv:Real value="{v!r}"/></ssv:Parameter>'
                         for p, v in (bindings or {}).get(name, {}).items())
        binding = (f'<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
                   f'<ssv:ParameterSet version="1.0" name="{name}"><ssv:Parameters>{values}</ssv:Parameters>'
                   f'</ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>'
                   if values else "")
        elements.append(f'<ssd:Component name="{name}" type="application/x-fmu-sharedlibrary" '
                        f'source="resources/{fmu.name}">{binding}</ssd:Component>')
    links = "".join(f'<ssd:Connection startElement="{a.split(".")[0]}" startConnector="{a.split(".", 1)[1]}" '
                    f'endElement="{b.split(".")[0]}" endConnector="{b.split(".", 1)[1]}"/>' for a, b in connections)
    ssd = (f'<?xml version="1.0" encoding="UTF-8"?>\n<ssd:SystemStructureDescription {SSD_NAMESPACES} '
           f'version="1.0" name="{dest.stem}"><ssd:System name="{dest.stem}"><ssd:Elements>{"".join(elements)}'
           f'</ssd:Elements>' + (f'<ssd:Connections>{links}</ssd:Connections>' if links else "") +
           '</ssd:System></ssd:SystemStructureDescription>\n')
    if ssd_only:
        dest.write_text(ssd)
        (dest.parent / "resources").mkdir(exist_ok=True)
        for fmu in components.values():
            shutil.copy(fmu, dest.parent / "resources" / fmu.name)
        return dest
    with zipfile.ZipFile(dest, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        for fmu in dict.fromkeys(components.values()):
            z.write(fmu, f"resources/{fmu.name}")
    return dest


def sleepy_xml(median_s: float, step_s: float = 0.1) -> str:
    """tests/fmus/sleepy_fmi2.c: sleeps a lognormal duration per design, drawn from its parameters."""
    rows = [("p", "parameter", "tunable", "0.5"), ("q", "parameter", "tunable", "0.5"),
            ("median_s", "parameter", "tunable", repr(median_s)), ("sigma", "parameter", "tunable", "0.6931471805599453"),
            ("f1", "output", "continuous", "0"), ("f2", "output", "continuous", "0"),
            ("duration_s", "output", "continuous", "0")]
    variables = "".join(
        f'<ScalarVariable name="{n}" valueReference="{i}" causality="{c}" variability="{v}"'
        + (' initial="exact"' if c == "output" else "") + ">"
        + f'<Real start="{s}"/></ScalarVariable>\n'
        for i, (n, c, v, s) in enumerate(rows))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="sleepy" guid="{{sleepy-test}}" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="sleepy" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="{step_s}"/>
  <ModelVariables>
{variables}  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="5"/><Unknown index="6"/><Unknown index="7"/></Outputs></ModelStructure>
</fmiModelDescription>
"""


SLEEPY_STUDY = """# tests/fmus/sleepy_fmi2.c: ZDT1 in two variables, each design sleeping its own lognormal time
name = "sleepy"

[simulation]
stop_time_s = 1.0
step_s = {step_s}
output_interval_s = {step_s}

[[design_variables]]
parameter = "p"
low = 0.0
high = 1.0

[[design_variables]]
parameter = "q"
low = 0.0
high = 1.0

[[objectives]]
name = "f1"
output = "f1"
metric = "final"

[[objectives]]
name = "f2"
output = "f2"
metric = "final"
"""


def build_sleepy_fmu(dest: Path, median_s: float = 0.05) -> Path:
    """tests/fmus/sleepy_fmi2.c built with its median duration per design (0: it costs nothing),
    with a study beside it (dest with .toml): `sleepy.toml`, 10 steps a simulation."""
    source = Path(__file__).resolve().parent / "fmus" / "sleepy_fmi2.c"
    dest.with_suffix(".toml").write_text(SLEEPY_STUDY.format(step_s=0.1))
    return build_native_fmu(source, sleepy_xml(median_s), "sleepy", dest, (f"MEDIAN_S={median_s!r}",))
