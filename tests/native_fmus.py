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
