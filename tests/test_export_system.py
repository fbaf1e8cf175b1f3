"""A system run's design exported as its system: a copy of the .ssp with the design bound from
an SSV at the system level. Fast: the SSD rewrite, read back by FMPy and by cosim-opt, on FMUs
that are only a model description. Slow: a tiny optimisation of a chain of native FMUs whose
exported system, simulated with no parameter given, has the objectives of pareto.csv."""
from __future__ import annotations

import csv
import json
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.errors import CosimOptError
from cosim_opt.files import sha256_of
from cosim_opt.fmi.system import SSD_NAME, read_system
from cosim_opt.outputs.system_export import check_kind, write_system

sys.path.insert(0, str(Path(__file__).parent))
from native_fmus import write_ssp  # noqa: E402
from test_system import description_only  # noqa: E402

SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
SSV = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"
SYSTEM_BINDING = ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
                  '<ssv:ParameterSet version="1.0" name="earlier"><ssv:Parameters>'
                  '<ssv:Parameter name="B.k"><ssv:Real value="5.0"/></ssv:Parameter>'
                  '<ssv:Parameter name="A.k"><ssv:Real value="6.0"/></ssv:Parameter>'
                  '</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>'
                  '</ssd:ParameterBindings>')


def two_components(tmp_path: Path, *, system_children: str = "", ssd_only: bool = False) -> Path:
    """A.y -> B.u, component A binding k = 2.5; system_children: XML put first into the system."""
    a = description_only(tmp_path / "a.fmu")
    b = description_only(tmp_path / "b.fmu")
    path = write_ssp(tmp_path / ("car.ssd" if ssd_only else "car.ssp"), {"A": a, "B": b}, [("A.y", "B.u")],
                     {"A": {"k": 2.5}}, ssd_only=ssd_only)
    if system_children:
        with zipfile.ZipFile(path) as z:
            members = {n: z.read(n) for n in z.namelist()}
        ssd = members[SSD_NAME].decode()
        members[SSD_NAME] = ssd.replace('<ssd:System name="car">', f'<ssd:System name="car">{system_children}').encode()
        with zipfile.ZipFile(path, "w") as z:
            for name, data in members.items():
                z.writestr(name, data)
    return path


def export(tmp_path: Path, system: Path, values: dict[str, float | int | bool], label: str = "E") -> Path:
    out = tmp_path / "out" / f"{label}.ssp"
    out.parent.mkdir(exist_ok=True)
    write_system(out, str(system), sha256_of(system), "chain study", label, values)
    return out


def system_starts(path: Path) -> dict[str, float]:
    system = read_system(path)
    try:
        return {n: float(v.start or "nan") for n, v in system.variables.items() if n.endswith(".k")}
    finally:
        system.close()


def without_added_binding(ssd: bytes, source: str, drop_empty: bool) -> str:
    """The SSD in canonical form with the binding of `source` (and, if it made them, the
    system's ParameterBindings) taken out again."""
    root = ET.fromstring(ssd)
    system = root.find(f"{SSD}System")
    assert system is not None
    bindings = system.find(f"{SSD}ParameterBindings")
    assert bindings is not None
    added = [b for b in bindings if b.get("source") == source]
    assert len(added) == 1 and bindings[-1] is added[0]  # the last binding of the system
    bindings.remove(added[0])
    if drop_empty:
        assert len(bindings) == 0
        system.remove(bindings)
    return canonical(root)


def canonical(root: ET.Element) -> str:
    return ET.canonicalize(ET.tostring(root), strip_text=True)


def test_the_copy_keeps_every_member_and_adds_one_system_binding_last(tmp_path: Path) -> None:
    from fmpy.ssp.ssd import read_ssd

    system = two_components(tmp_path)
    out = export(tmp_path, system, {"A.k": 7.25, "B.k": 0.1 + 0.2})
    with zipfile.ZipFile(system) as before, zipfile.ZipFile(out) as after:
        ssv = "resources/chain_study_E.ssv"
        assert sorted(after.namelist()) == sorted([*before.namelist(), ssv])
        for name in before.namelist():
            if name != SSD_NAME:
                assert after.read(name) == before.read(name), name
        # the SSD: the same document but for the added binding
        assert without_added_binding(after.read(SSD_NAME), ssv, drop_empty=True) == \
            canonical(ET.fromstring(before.read(SSD_NAME)))
        assert after.read(SSD_NAME).count(b"xmlns:ssd=") == 1  # the document's own prefix, no new declaration
    ssd = read_ssd(str(out), validate=True)  # FMPy, against the SSP schema
    binding = ssd.system.parameterBindings[-1]
    assert binding.source == ssv
    assert {p.name: float(p.value) for p in binding.parameterValues[0].parameters} == {"A.k": 7.25, "B.k": 0.1 + 0.2}
    # the design wins over A's component-level binding (2.5): a system binding takes precedence
    assert system_starts(out) == {"A.k": 7.25, "B.k": 0.1 + 0.2}
    assert system_starts(system) == {"A.k": 2.5, "B.k": 1.0}


def test_existing_system_bindings_are_kept_and_the_design_comes_after_them(tmp_path: Path) -> None:
    from fmpy.ssp.ssd import read_ssd

    system = two_components(tmp_path, system_children=SYSTEM_BINDING)
    assert system_starts(system) == {"A.k": 6.0, "B.k": 5.0}
    out = export(tmp_path, system, {"B.k": 9.0})
    with zipfile.ZipFile(system) as before, zipfile.ZipFile(out) as after:
        assert without_added_binding(after.read(SSD_NAME), "resources/chain_study_E.ssv", drop_empty=False) == \
            canonical(ET.fromstring(before.read(SSD_NAME)))
    bindings = read_ssd(str(out), validate=True).system.parameterBindings
    assert [b.source for b in bindings] == [None, "resources/chain_study_E.ssv"]
    assert system_starts(out) == {"A.k": 6.0, "B.k": 9.0}  # the later system binding wins; A.k as it was


def test_new_system_bindings_go_where_the_schema_puts_them_after_the_systems_connectors(tmp_path: Path) -> None:
    from fmpy.ssp.ssd import read_ssd

    connectors = '<ssd:Connectors><ssd:Connector name="x" kind="parameter"><ssc:Real/></ssd:Connector></ssd:Connectors>'
    out = export(tmp_path, two_components(tmp_path, system_children=connectors), {"B.k": 9.0})
    assert read_ssd(str(out), validate=True).system.parameterBindings[-1].source == "resources/chain_study_E.ssv"
    with zipfile.ZipFile(out) as z:
        system = ET.fromstring(z.read(SSD_NAME)).find(f"{SSD}System")
    assert system is not None and [c.tag for c in system][:3] == [f"{SSD}Connectors", f"{SSD}ParameterBindings",
                                                                   f"{SSD}Elements"]


def test_a_system_exported_twice_gets_a_second_parameter_set_that_wins(tmp_path: Path) -> None:
    first = export(tmp_path, two_components(tmp_path), {"A.k": 3.0, "B.k": 4.0})
    (tmp_path / "again").mkdir()
    again = tmp_path / "again" / "E.ssp"
    write_system(again, str(first), None, "chain study", "E", {"A.k": 8.0, "B.k": 4.0})
    with zipfile.ZipFile(again) as z:
        assert {"resources/chain_study_E.ssv", "resources/chain_study_E_2.ssv"} <= set(z.namelist())
    assert system_starts(again) == {"A.k": 8.0, "B.k": 4.0}


def test_integer_and_boolean_values_are_typed_in_the_parameter_set(tmp_path: Path) -> None:
    out = export(tmp_path, two_components(tmp_path), {"A.k": 3, "B.k": True})
    with zipfile.ZipFile(out) as z:
        parameters = {p.get("name"): p[0] for p in ET.fromstring(z.read("resources/chain_study_E.ssv")).iter(
            f"{SSV}Parameter")}
    assert (parameters["A.k"].tag, parameters["A.k"].get("value")) == (f"{SSV}Integer", "3")
    assert (parameters["B.k"].tag, parameters["B.k"].get("value")) == (f"{SSV}Boolean", "true")
    assert system_starts(out) == {"A.k": 3.0, "B.k": 1.0}


def test_an_ssd_beside_its_fmus_is_packed_into_an_archive(tmp_path: Path) -> None:
    (tmp_path / "bare").mkdir()
    ssd = two_components(tmp_path / "bare", ssd_only=True)
    out = export(tmp_path, ssd, {"A.k": 7.0})
    with zipfile.ZipFile(out) as z:
        assert sorted(z.namelist()) == [SSD_NAME, "resources/a.fmu", "resources/b.fmu", "resources/chain_study_E.ssv"]
        for fmu in ("a.fmu", "b.fmu"):
            assert z.read(f"resources/{fmu}") == (tmp_path / "bare" / "resources" / fmu).read_bytes()
    assert system_starts(out) == {"A.k": 7.0, "B.k": 1.0}


def test_an_ssd_naming_a_file_outside_its_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "bare").mkdir()
    ssd = two_components(tmp_path / "bare", ssd_only=True)
    ssd.write_text(ssd.read_text().replace('source="resources/a.fmu"', 'source="../a.fmu"'))
    (tmp_path / "out").mkdir()
    with pytest.raises(CosimOptError, match=r"source '\.\./a\.fmu' is no path inside the SSD's folder"):
        write_system(tmp_path / "out" / "e.ssp", str(ssd), None, "s", "E", {"A.k": 1.0})
    assert not (tmp_path / "out" / "e.ssp").exists()


def test_refusals_name_the_fix(tmp_path: Path) -> None:
    with pytest.raises(CosimOptError, match=r"needs a system run .* this run simulated one FMU \(halfcar\.fmu\).*"
                                            r"--out e\.ssv"):
        check_kind(Path("e.ssp"), "/runs/halfcar.fmu")
    with pytest.raises(CosimOptError, match=r"fmucontainer description holds one FMU.*--out e\.ssp"):
        check_kind(Path("e.csv"), "/runs/car.ssp")
    check_kind(Path("e.ssv"), "/runs/car.ssp")  # a parameter set of component.variable names
    check_kind(Path("e.ssp"), "/runs/car.ssd")
    system = two_components(tmp_path)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "run.sqlite").write_bytes(b"")
    with pytest.raises(CosimOptError, match="is a run directory"):
        write_system(tmp_path / "run" / "e.ssp", str(system), None, "s", "E", {"A.k": 1.0})
    with pytest.raises(CosimOptError, match="is the run's system itself"):
        write_system(system, str(system), None, "s", "E", {"A.k": 1.0})
    with pytest.raises(CosimOptError, match="changed since the run"):
        write_system(tmp_path / "e.ssp", str(system), "0" * 64, "s", "E", {"A.k": 1.0})
    with pytest.raises(CosimOptError, match="the run's system .*gone.* or export it as a parameter set"):
        write_system(tmp_path / "e.ssp", str(tmp_path / "moved.ssp"), None, "s", "E", {"A.k": 1.0})
    assert not (tmp_path / "e.ssp").exists()


# -- the round trip, on native FMUs --------------------------------------------------------------

STUDY = """name = "chain_study"
system = "{system}"

[simulation]
stop_time_s = 1.0
step_s = 0.01
output_interval_s = 0.01

[[inputs]]
input = "A.u"
signal = "constant"
value = 0.0

[fixed_parameters]
"B.q" = 1.25

[[design_variables]]
parameter = "A.p"
low = 0.9
high = 2.0

[[design_variables]]
parameter = "A.q"
low = 0.9
high = 2.0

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


ChainRun = tuple[Path, Path, Path, list[dict[str, str]]]  # run directory, its system, its study, pareto.csv


@pytest.fixture(scope="module")
def chain_run(native_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> ChainRun:
    """A tiny optimisation of A -> B (native.fmu twice: A.y = p q t, B integrates it, so
    area = p q / 2 and height = p q at t = 1), A bound p = 2, q = 1.5 in the SSD."""
    from cosim_opt.campaigns import optimisation
    from cosim_opt.optimisers.settings import Settings
    from cosim_opt.problem.study_file import load_study

    folder = tmp_path_factory.mktemp("chain-run")
    ssp = write_ssp(folder / "chain.ssp", {"A": native_fmu, "B": native_fmu}, [("A.y", "B.u")],
                    {"A": {"p": 2.0, "q": 1.5}})
    study_file = folder / "chain.toml"
    study_file.write_text(STUDY.format(system=ssp))
    run = folder / "run"
    optimisation.start(load_study(study_file), ssp, Settings(pop_size=8, generations=2), run, workers=0)
    with open(run / "pareto.csv", newline="") as f:
        return run, ssp, study_file, list(csv.DictReader(f))


@pytest.mark.slow
def test_the_exported_system_simulates_the_design_with_no_parameter_given(chain_run: ChainRun, tmp_path: Path,
                                                                          capsys: pytest.CaptureFixture) -> None:
    from fmpy.ssp.ssd import read_ssd
    from cosim_opt.cli import main
    from cosim_opt.fmi.model import Grid
    from cosim_opt.fmi.system_runner import SystemRunner

    run, ssp, study_file, rows = chain_run
    out = tmp_path / "b.ssp"
    assert main(["export", str(run), "--design", "B", "--out", str(out)]) == 0
    row = next(r for r in rows if "B" in r["label"].split(";"))
    design = {n: float(row[n]) for n in ("A.p", "A.q", "B.p")}
    bound = {**design, "B.q": 1.25}
    binding = read_ssd(str(out), validate=True).system.parameterBindings[-1]
    assert {p.name: float(p.value) for p in binding.parameterValues[0].parameters} == bound
    bound_system = read_system(out)
    try:
        assert {n: float(bound_system.variables[n].start or "nan") for n in bound} == bound
    finally:
        bound_system.close()
    # the run's system with the design given, and the exported one with none: the same master, the same values
    grid = Grid(1.0, 0.01)
    outputs = ["B.area", "A.y", "B.last_du"]
    with SystemRunner(ssp) as given, SystemRunner(out) as exported:
        inputs = {"A.u": np.zeros(grid.n_steps + 1)}
        np.testing.assert_array_equal(exported.simulate(grid=grid, parameters={}, inputs=inputs, outputs=outputs),
                                      given.simulate(grid=grid, parameters=bound, inputs=inputs, outputs=outputs))
    # and cosim-opt simulate of the exported system (its reference design is the bound one): pareto.csv's row
    capsys.readouterr()
    assert main(["simulate", "--system", str(out), "--study", str(study_file), "--json",
                 "--out", str(tmp_path / "sim")]) == 0
    values = json.loads(capsys.readouterr().out)
    for name in ("area", "height"):
        assert values[name] == pytest.approx(float(row[name]), rel=1e-9)
    p_q = design["A.p"] * design["A.q"]
    assert values["area"] == pytest.approx(p_q / 2, rel=1e-9) and values["height"] == pytest.approx(p_q, rel=1e-9)


FMU_STUDY = """name = "one_fmu"
fmu = "{fmu}"

[simulation]
stop_time_s = 0.1
step_s = 0.01
output_interval_s = 0.01

[[inputs]]
input = "u"
signal = "constant"
value = 1.0

[[design_variables]]
parameter = "p"
low = 0.9
high = 2.0

[[objectives]]
name = "height"
output = "y"
metric = "final"

[[objectives]]
name = "area"
output = "area"
metric = "final"
sense = "max"
"""


@pytest.mark.slow
def test_a_system_run_still_exports_a_parameter_set_and_an_fmu_run_refuses_an_ssp(
        chain_run: ChainRun, native_fmu: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from fmpy.ssp.ssd import read_ssv
    from cosim_opt.cli import main

    run, ssp, study_file, rows = chain_run
    assert main(["export", str(run), "--design", "0", "--out", str(tmp_path / "d.ssv")]) == 0
    values = {p.name: float(p.value) for p in read_ssv(str(tmp_path / "d.ssv"), validate=True).parameters}
    assert values == {"B.q": 1.25, **{n: float(rows[0][n]) for n in ("A.p", "A.q", "B.p")}}
    assert main(["export", str(run), "--design", "0", "--out", str(run / "d.ssp")]) == 1
    assert "is a run directory" in capsys.readouterr().err
    (tmp_path / "one.toml").write_text(FMU_STUDY.format(fmu=native_fmu))
    fmu_run = tmp_path / "fmu-run"
    assert main(["run", "--study", str(tmp_path / "one.toml"), "--out", str(fmu_run), "--pop-size", "4",
                 "--generations", "1", "--workers", "0"]) == 0
    capsys.readouterr()
    assert main(["export", str(fmu_run), "--design", "0", "--out", str(tmp_path / "x.ssp")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "needs a system run" in err and "--out x.ssv" in err
    assert not (tmp_path / "x.ssp").exists()
