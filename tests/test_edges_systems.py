"""The hard edges of SSP systems (issue 29): where a component's FMU may come from and how a run
vouches for it, what the SSD says wrongly (two components of one name, a binding that cannot be
set, a system inside the system), the exit code of bad system input, and what a connector
declares (its type against its FMU variable's, its unit converted across a connection or
refused). Fast: FMUs that are only a model description. Slow: native FMUs built with gcc."""
from __future__ import annotations

import re
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.errors import StudyError
from cosim_opt.fmi.model import Grid
from cosim_opt.fmi.system import read_system
from cosim_opt.fmi.system_checks import system_problems

sys.path.insert(0, str(Path(__file__).parent))
from native_fmus import SSD_NAMESPACES, write_ssp  # noqa: E402

UNITS = """<ssd:Units>
  <ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit>
  <ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>
  <ssc:Unit name="s"><ssc:BaseUnit s="1"/></ssc:Unit>
  <ssc:Unit name="degC"><ssc:BaseUnit K="1" offset="273.15"/></ssc:Unit>
  <ssc:Unit name="K"><ssc:BaseUnit K="1"/></ssc:Unit>
</ssd:Units>"""
FMU_UNITS = {"mm": 'm="1" factor="0.001"', "cm": 'm="1" factor="0.01"'}  # cm: the FMU's own, not in UNITS


def described(dest: Path, *, outputs: dict[str, str] | None = None, units: dict[str, str] | None = None) -> Path:
    """An FMI 2 FMU that is only a model description: parameter k, input u, output y (a state:
    no feed-through, initial exact) and `outputs` (name -> initial); units: variable -> a unit of
    FMU_UNITS, which its UnitDefinitions define."""
    outputs = {"y": "exact", **(outputs or {})}
    rows = ['<ScalarVariable name="k" valueReference="0" causality="parameter" variability="fixed"><Real start="1"/>'
            '</ScalarVariable>',
            f'<ScalarVariable name="u" valueReference="1" causality="input" variability="continuous">'
            f'<Real start="0"{_unit(units, "u")}/></ScalarVariable>']
    for i, (name, initial) in enumerate(outputs.items(), start=2):
        start = ' start="0"' if initial == "exact" else ""
        rows.append(f'<ScalarVariable name="{name}" valueReference="{i}" causality="output" variability="continuous" '
                    f'initial="{initial}"><Real{start}{_unit(units, name)}/></ScalarVariable>')
    unknowns = "".join(f'<Unknown index="{i}" dependencies=""/>' for i in range(3, 3 + len(outputs)))
    definitions = "".join(f'<Unit name="{u}"><BaseUnit {FMU_UNITS[u]}/></Unit>'
                          for u in sorted(set((units or {}).values())))
    xml = (f'<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" modelName="{dest.stem}" '
           f'guid="{{{dest.stem}}}" generationTool="gcc"><CoSimulation modelIdentifier="{dest.stem}"/>'
           + (f"<UnitDefinitions>{definitions}</UnitDefinitions>" if definitions else "")
           + f'<ModelVariables>{"".join(rows)}</ModelVariables><ModelStructure><Outputs>{unknowns}</Outputs>'
           '</ModelStructure></fmiModelDescription>')
    with zipfile.ZipFile(dest, "w") as z:
        z.writestr("modelDescription.xml", xml)
    return dest


def _unit(units: dict[str, str] | None, name: str) -> str:
    return f' unit="{units[name]}"' if units and name in units else ""


def component(name: str, source: str, *, connectors: str = "", binding: str = "") -> str:
    """An ssd:Component; connectors: ssd:Connector elements; binding: ssv:Parameter elements."""
    bindings = (f'<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" '
                f'name="{name}"><ssv:Parameters>{binding}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>'
                '</ssd:ParameterBinding></ssd:ParameterBindings>' if binding else "")
    own = f"<ssd:Connectors>{connectors}</ssd:Connectors>" if connectors else ""
    return f'<ssd:Component name="{name}" source="{source}">{own}{bindings}</ssd:Component>'


def connector(name: str, kind: str, type_: str = "Real", unit: str | None = None) -> str:
    return (f'<ssd:Connector name="{name}" kind="{kind}"><ssc:{type_}'
            + (f' unit="{unit}"' if unit else "") + "/></ssd:Connector>")


def system_file(dest: Path, components: list[str], connections: list[tuple[str, str]] | None = None, *,
                files: dict[str, Path] | None = None, units: str = "", connection_xml: str = "") -> Path:
    """An .ssp (files: archive member -> file) or, for dest *.ssd, the SSD alone (its files are
    put beside it by the test)."""
    links = "".join(f'<ssd:Connection startElement="{a.split(".")[0]}" startConnector="{a.split(".", 1)[1]}" '
                    f'endElement="{b.split(".")[0]}" endConnector="{b.split(".", 1)[1]}"/>'
                    for a, b in connections or []) + connection_xml
    ssd = (f'<?xml version="1.0" encoding="UTF-8"?>\n<ssd:SystemStructureDescription {SSD_NAMESPACES} '
           f'version="1.0" name="{dest.stem}"><ssd:System name="{dest.stem}"><ssd:Elements>{"".join(components)}'
           '</ssd:Elements>' + (f"<ssd:Connections>{links}</ssd:Connections>" if links else "")
           + f"</ssd:System>{units}</ssd:SystemStructureDescription>\n")
    if dest.suffix == ".ssd":
        dest.write_text(ssd)
        return dest
    with zipfile.ZipFile(dest, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        for member, file in (files or {}).items():
            z.write(file, member)
    return dest


def problems_of(path: Path) -> list[str]:
    system = read_system(path)
    try:
        return system_problems(system)
    finally:
        system.close()


# -- 2. a component's FMU is in the system, and the run vouches for each ---------------------------

@pytest.mark.parametrize("where", ["archive-absolute", "archive-up", "folder-absolute", "folder-up", "uri"])
def test_a_component_whose_source_leaves_the_system_is_refused_before_it_is_opened(tmp_path: Path,
                                                                                    where: str) -> None:
    """An FMU outside the archive (or the .ssd's folder) would be loaded and run as native code,
    and neither the run's record nor an export would hold it."""
    for folder in ("elsewhere", "sys"):
        (tmp_path / folder).mkdir()
    elsewhere, inside = described(tmp_path / "elsewhere" / "b.fmu"), described(tmp_path / "a.fmu")
    source = {"archive-absolute": str(elsewhere), "archive-up": "../../../../elsewhere/b.fmu",
              "folder-absolute": str(elsewhere), "folder-up": "../elsewhere/b.fmu",
              "uri": elsewhere.as_uri()}[where]
    suffix = ".ssp" if where.startswith(("archive", "uri")) else ".ssd"
    if suffix == ".ssd":
        (tmp_path / "sys" / "a.fmu").write_bytes(inside.read_bytes())
    path = system_file(tmp_path / "sys" / f"car{suffix}", [component("A", "a.fmu"), component("B", source)],
                       [("A.y", "B.u")], files={"a.fmu": inside})
    with pytest.raises(StudyError, match=rf"component B's source '{re.escape(source)}' lies outside the "
                                         rf"{'archive' if suffix == '.ssp' else 'folder of car.ssd'}: every FMU"):
        read_system(path)


def test_a_source_inside_the_archive_may_take_a_detour(tmp_path: Path) -> None:
    a = described(tmp_path / "a.fmu")
    path = system_file(tmp_path / "car.ssp", [component("A", "resources/../resources/a.fmu")],
                       files={"resources/a.fmu": a})
    assert problems_of(path) == []


@pytest.mark.slow
def test_a_run_records_each_components_sha256_and_resume_refuses_a_changed_one(native_fmu: Path, tmp_path: Path,
                                                                              capsys: pytest.CaptureFixture) -> None:
    """A bare .ssd's FMUs lie beside it: the .ssd's own hash does not cover them."""
    from cosim_opt.campaigns.rundir import recorded
    from cosim_opt.cli import main
    from cosim_opt.files import sha256_of

    (tmp_path / "sys").mkdir()
    ssd = write_ssp(tmp_path / "sys" / "chain.ssd", {"A": native_fmu, "B": native_fmu}, [("A.y", "B.u")],
                    {"A": {"p": 2.0}}, ssd_only=True)
    study = tmp_path / "chain.toml"
    study.write_text(CHAIN_STUDY.format(system=ssd))
    run = tmp_path / "run"
    assert main(["run", "--study", str(study), "--out", str(run), "--pop-size", "4", "--generations", "1",
                 "--workers", "0"]) == 0
    fmu = tmp_path / "sys" / "resources" / "native.fmu"
    before = sha256_of(fmu)
    assert main(["report", str(run)]) == 0
    with zipfile.ZipFile(fmu, "a") as z:  # the same model, another file: a rebuilt component
        z.writestr("documentation/changed.txt", "rebuilt")
    capsys.readouterr()
    assert main(["resume", str(run)]) == 1
    err = capsys.readouterr().err
    assert "the FMU of component A of chain.ssd is not the one this run used" in err and "restore" in err
    assert main(["report", str(run)]) == 1
    assert recorded(run)[0].components_sha256 == {"A": before, "B": before}


CHAIN_STUDY = """name = "chain"
system = "{system}"

[simulation]
stop_time_s = 0.1
step_s = 0.01
output_interval_s = 0.01

[[inputs]]
input = "A.u"
signal = "constant"
value = 0.0

[[design_variables]]
parameter = "B.p"
low = 0.9
high = 2.0

[[objectives]]
name = "area"
output = "B.area"
metric = "final"

[[objectives]]
name = "height"
output = "A.y"
metric = "final"
sense = "max"
"""


# -- 13. what the SSD says wrongly, named as it is --------------------------------------------------

def test_two_components_of_one_name_are_named_as_such(tmp_path: Path) -> None:
    a = described(tmp_path / "a.fmu")
    path = system_file(tmp_path / "car.ssp", [component("front", "a.fmu"), component("front", "a.fmu"),
                                              component("body", "a.fmu")],
                       [("front.y", "body.u"), ("body.y", "front.u")], files={"a.fmu": a})
    problems = problems_of(path)
    assert any("two components named 'front'" in p and "rename one" in p for p in problems), problems


@pytest.mark.parametrize("bound, why", [
    ("force", r"declares force an output that the FMU computes \(initial 'calculated'\), not a parameter"),
    ("k", r"parameter k = 'NaN' is not a finite number"),
])
def test_a_binding_that_no_design_could_set_is_refused_at_load(tmp_path: Path, bound: str, why: str) -> None:
    """Before, it passed load and then failed every design in fmi2SetReal."""
    a = described(tmp_path / "a.fmu", outputs={"force": "calculated"})
    value = "NaN" if bound == "k" else "1.0"
    path = system_file(tmp_path / "car.ssp", [component("front", "a.fmu", binding=(
        f'<ssv:Parameter name="{bound}"><ssv:Real value="{value}"/></ssv:Parameter>'))], files={"a.fmu": a})
    problems = problems_of(path)
    assert len(problems) == 1 and "component front" in problems[0], problems
    assert re.search(why, problems[0]), problems[0]


def test_a_system_inside_the_system_is_named_so_and_not_by_a_temporary_path(tmp_path: Path) -> None:
    a = described(tmp_path / "a.fmu")
    inner = system_file(tmp_path / "inner.ssp", [component("A", "a.fmu")], files={"a.fmu": a})
    path = system_file(tmp_path / "car.ssp", [component("A", "a.fmu"), component("sub", "resources/inner.ssp")],
                       [("A.y", "sub.u")], files={"a.fmu": a, "resources/inner.ssp": inner})
    problems = problems_of(path)
    assert problems == ["car.ssp: component sub's source 'resources/inner.ssp' is a system; nested systems are not "
                        "supported: flatten the SSD into one system of FMUs"]


def test_bad_system_input_exits_2_as_a_study_that_does_not_fit(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture) -> None:
    from cosim_opt.cli import main

    a = described(tmp_path / "a.fmu")
    path = system_file(tmp_path / "car.ssp", [component("A", "a.fmu"), component("B", "a.fmu")], [("A.u", "B.u")],
                       files={"a.fmu": a})
    (tmp_path / "study.toml").write_text(CHAIN_STUDY.format(system=path))
    assert main(["simulate", "--system", str(path), "--study", str(tmp_path / "study.toml")]) == 2
    assert "car.ssp: connection A.u -> B.u: A.u is an input" in capsys.readouterr().err


# -- connector types and units ----------------------------------------------------------------------

def test_a_connector_of_another_type_than_its_variable_is_refused(tmp_path: Path) -> None:
    a = described(tmp_path / "a.fmu")
    path = system_file(tmp_path / "car.ssp", [component("A", "a.fmu"),
                                              component("B", "a.fmu", connectors=connector("u", "input", "Integer"))],
                       [("A.y", "B.u")], files={"a.fmu": a})
    assert problems_of(path) == ["connector B.u is declared ssc:Integer in the SSD, but a.fmu declares u Real: a "
                                 "connector's type must be its variable's; declare it ssc:Real"]


def conversions_of(path: Path) -> dict[str, tuple[float, float]]:
    system = read_system(path)
    try:
        assert system_problems(system) == []
        return system.conversions()
    finally:
        system.close()


def test_a_connection_between_two_units_of_one_quantity_converts(tmp_path: Path) -> None:
    """Units from the connectors (where the FMU declares none) or from the FMU, defined in the
    SSD's Units or the FMU's UnitDefinitions."""
    a, cm = described(tmp_path / "a.fmu"), described(tmp_path / "cm.fmu", units={"u": "cm"})
    path = system_file(tmp_path / "car.ssp", [
        component("A", "a.fmu", connectors=connector("y", "output", unit="m")),
        component("B", "cm.fmu"),
        component("C", "a.fmu", connectors=connector("y", "output", unit="degC")),
        component("D", "a.fmu", connectors=connector("u", "input", unit="K")),
        component("E", "a.fmu")],  # no unit on either end: as it is
        [("A.y", "B.u"), ("C.y", "D.u"), ("E.y", "A.u")], files={"a.fmu": a, "cm.fmu": cm}, units=UNITS)
    converted = conversions_of(path)
    assert converted.keys() == {"B.u", "D.u"}
    assert converted["B.u"] == pytest.approx((100.0, 0.0), rel=1e-15)
    assert converted["D.u"] == (1.0, 273.15)


def test_suppress_unit_conversion_passes_values_as_they_are(tmp_path: Path) -> None:
    a = described(tmp_path / "a.fmu")
    path = system_file(tmp_path / "car.ssp", [component("A", "a.fmu", connectors=connector("y", "output", unit="m")),
                                              component("B", "a.fmu", connectors=connector("u", "input", unit="mm"))],
                       files={"a.fmu": a}, units=UNITS, connection_xml=(
                           '<ssd:Connection startElement="A" startConnector="y" endElement="B" endConnector="u" '
                           'suppressUnitConversion="true"/>'))
    assert conversions_of(path) == {}


@pytest.mark.parametrize("units, end_unit, said", [
    (UNITS, "s", "A.y is in 'm' and B.u in 's', and 'm' and 's' measure different quantities"),
    ("", "mm", "the unit 'm' is defined neither in the SSD's Units nor in its FMU's UnitDefinitions"),
])
def test_a_connection_whose_units_do_not_convert_is_refused(tmp_path: Path, units: str, end_unit: str,
                                                            said: str) -> None:
    a = described(tmp_path / "a.fmu")
    path = system_file(tmp_path / "car.ssp", [
        component("A", "a.fmu", connectors=connector("y", "output", unit="m")),
        component("B", "a.fmu", connectors=connector("u", "input", unit=end_unit))],
        [("A.y", "B.u")], files={"a.fmu": a}, units=units)
    problems = problems_of(path)
    assert len(problems) == 1 and problems[0].startswith("connection A.y -> B.u: ") and said in problems[0]


@pytest.mark.parametrize("unit, bound", [("m", 2000.0), ("mm", 2.0)])
def test_a_value_bound_in_another_unit_is_converted_to_the_fmus(tmp_path: Path, unit: str, bound: float) -> None:
    """As a parameter set's value is (simulate --parameters): before, 2 m was bound as 2 mm."""
    fmu = described(tmp_path / "mm.fmu", units={"u": "mm"})
    path = system_file(tmp_path / "car.ssp", [component("A", "mm.fmu", binding=(
        f'<ssv:Parameter name="u"><ssv:Real value="2.0" unit="{unit}"/></ssv:Parameter>'))],
        files={"mm.fmu": fmu}, units=UNITS)
    system = read_system(path)
    try:
        assert system_problems(system) == []
        assert float(system.variables["A.u"].start or "nan") == pytest.approx(bound, rel=1e-12)
    finally:
        system.close()


def test_a_value_bound_in_a_unit_that_does_not_convert_is_refused(tmp_path: Path) -> None:
    fmu = described(tmp_path / "mm.fmu", units={"u": "mm"})
    path = system_file(tmp_path / "car.ssp", [component("A", "mm.fmu", binding=(
        '<ssv:Parameter name="u"><ssv:Real value="2.0" unit="s"/></ssv:Parameter>'
        '<ssv:Parameter name="k"><ssv:Real value="2.0" unit="m"/></ssv:Parameter>'))], files={"mm.fmu": fmu},
        units=UNITS)
    assert problems_of(path) == [
        "car.ssp: component A binds u = 2.0 in 's', but 's' and 'mm' measure different quantities (their SI base "
        "units differ), so it cannot be converted to mm.fmu's 'mm': bind it in 'mm'",
        "car.ssp: component A binds k = 2.0 in 'm', but mm.fmu declares no unit for k: bind it in the FMU's own "
        "terms, without a unit"]


def test_a_connector_unit_that_contradicts_its_fmu_and_a_transformation_are_refused(tmp_path: Path) -> None:
    a, mm = described(tmp_path / "a.fmu"), described(tmp_path / "mm.fmu", units={"u": "mm"})
    path = system_file(tmp_path / "car.ssp", [component("A", "a.fmu"),
                                              component("B", "mm.fmu", connectors=connector("u", "input", unit="m"))],
                       files={"a.fmu": a, "mm.fmu": mm}, units=UNITS, connection_xml=(
                           '<ssd:Connection startElement="A" startConnector="y" endElement="B" endConnector="u">'
                           '<ssc:LinearTransformation factor="2"/></ssd:Connection>'))
    text = "\n".join(problems_of(path))
    assert "connector B.u is declared in 'm' in the SSD, but mm.fmu declares u in 'mm'" in text
    assert "connection A.y -> B.u: its ssc:LinearTransformation is not supported" in text


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_the_master_hands_on_a_value_converted_to_its_consumers_unit(native_fmu: Path, tmp_path: Path,
                                                                     compiled: bool) -> None:
    """A.y = p q t in m feeds B.u in mm: B integrates 1000 p q t exactly (Gauss-Seidel hands on
    the ramp and its slope, both converted); degC into K adds 273.15 to the value and nothing to
    the slope; the study reading B.u gets it in B's unit."""
    from cosim_opt.fmi.system_runner import SystemRunner

    def run(end_unit: str, start_unit: str) -> np.ndarray:
        path = system_file(tmp_path / f"{end_unit}.ssp", [
            component("A", "native.fmu", connectors=connector("y", "output", unit=start_unit),
                      binding='<ssv:Parameter name="p"><ssv:Real value="2.0"/></ssv:Parameter>'),
            component("B", "native.fmu", connectors=connector("u", "input", unit=end_unit))],
            [("A.y", "B.u")], files={"native.fmu": native_fmu}, units=UNITS)
        grid = Grid(1.0, 0.01)
        with SystemRunner(path) as runner:
            runner.use_compiled_loop = compiled
            return runner.simulate(grid=grid, parameters={"B.p": 0.9}, inputs={"A.u": np.zeros(grid.n_steps + 1)},
                                   outputs=["B.area", "B.u", "A.y"])

    t = np.arange(101) * 0.01
    same = run("m", "m")
    np.testing.assert_allclose(same[:, 0], 2.0 * t ** 2 / 2, rtol=1e-12, atol=1e-15)
    mm = run("mm", "m")
    np.testing.assert_allclose(mm[:, 0], 1000.0 * 2.0 * t ** 2 / 2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mm[:, 1], 1000.0 * mm[:, 2], rtol=1e-12)
    kelvin = run("K", "degC")
    np.testing.assert_allclose(kelvin[:, 0], 2.0 * t ** 2 / 2 + 273.15 * t, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(kelvin[:, 1], kelvin[:, 2] + 273.15, rtol=1e-12)
