"""Our system master checked by one we did not write: FMPy's `fmpy.ssp.simulation.simulate_ssp`
co-simulates the same halfcar_split.ssp (same FMUs, same connections) over the paper's double
bump, and both are compared with the monolithic halfcar.fmu at the same step.

FMPy's master is another scheme: Jacobi (every component steps on the others' values of the
previous communication point) with a zero-order hold, so its error is first order, where ours
(Gauss-Seidel, connections and the road handed on as quadratics across the step) is third.
What it takes, read from its source (fmpy 0.3.x), and how this test meets it:

- inputs only through the system's own input connectors, as functions of time: the test writes
  a variant of the .ssp with two (front_road, rear_road) wired to front.z_road and rear.z_road
  (our reader refuses system connectors; ours runs the original archive);
- a system input reaches its component one step late (it is copied along the connections after
  the components have stepped), so the test gives it road(t + h): the step from t_k holds road(t_k);
- it ignores the SSD's parameter bindings (only its `parameter_set` argument is applied): run as
  it is, the rear corner keeps its FMU's start values, which are the front's (acc_rear 12 % of its
  peak off, not shrinking with the step); the test hands it the SSD's bindings, read by fmpy's own
  read_ssd, with the design over them;
- each result row is labelled with a step's start time but holds the outputs at its end, and the
  time is accumulated in floating point (4501 steps to 4.5 s at 1 ms): rows 0..n-1 are t_1..t_n.

Measured (Dec 2026) at the design below, max |difference| over the 4.5 s as a fraction of each
output's peak (body.acc_front, body.acc_rear, front.deflection, rear.deflection):
    fmpy at 2 ms minus fmpy at 1 ms:                 4.1 %,  4.0 %,  1.6 %,  1.5 %
    fmpy at 1 ms minus fmpy at 0.5 ms:               2.0 %,  2.0 %,  0.77 %, 0.72 %
      (first order: it halves with the step; fmpy's own error at 1 ms is about twice it)
    ours at 1 ms minus fmpy at 1 ms:                 4.0 %,  4.0 %,  1.5 %,  1.4 %  (fmpy's error)
    ours minus fmpy extrapolated, 2 F(h/2) - F(h):   0.059 %, 0.061 %, 0.021 %, 0.013 % at h = 1 ms
      (0.24 %, 0.25 %, 0.084 %, 0.053 % at h = 2 ms: second order, the extrapolation's own residual)
    the monolithic FMU minus fmpy extrapolated:      the same to 0.0002 %
    ours minus the monolithic FMU at 1 ms:           3.3e-6, 2.3e-6, 2.7e-6, 1.6e-6 of the peaks
Asserted: fmpy converges at first order (each halving shrinks its change by 1.6-2.5x); ours lies
within 1.25x fmpy's own error estimate of fmpy's result; ours and the monolithic each lie within
0.2 % of the extrapolated fmpy result (3x its residual measured at 1 ms); ours within 1e-4 of the
monolithic. About 15 s, fmpy's Python loop at 0.5 ms the most of it.
"""
from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.roads import double_bump
from fmu_src.split.build import build_systems

sys.path.insert(0, str(Path(__file__).parent))
from split_study import SPLIT_NAMES, monolithic_study, split_study  # noqa: E402

pytestmark = pytest.mark.slow

STEP_S = 0.001
STOP_S = 4.5
OUTPUTS = ["body.acc_front", "body.acc_rear", "front.deflection", "rear.deflection"]
MONOLITHIC = {split: mono for mono, split in SPLIT_NAMES.items()}
# off the reference design, so that the designed values must reach every component
DESIGN = {"front.k_spring": 12000.0, "rear.k_spring": 8000.0, "front.damping": 1500.0, "rear.damping": 700.0,
          "front.k_tyre": 120000.0, "rear.k_tyre": 80000.0}
NS = {"ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}


def with_road_connectors(ssp: Path, dest: Path) -> Path:
    """A copy of the system with input connectors front_road and rear_road of its own, wired to
    front.z_road and rear.z_road (fmpy feeds a system only through those)."""
    for prefix, uri in NS.items():
        ET.register_namespace(prefix, uri)
    ET.register_namespace("ssv", "http://ssp-standard.org/SSP1/SystemStructureParameterValues")
    with zipfile.ZipFile(ssp) as source, zipfile.ZipFile(dest, "w") as target:
        root = ET.fromstring(source.read("SystemStructure.ssd"))
        system = root.find("ssd:System", NS)
        assert system is not None
        connections = system.find("ssd:Connections", NS)
        assert connections is not None
        connectors = ET.Element(f"{{{NS['ssd']}}}Connectors")
        for corner in ("front", "rear"):
            connector = ET.SubElement(connectors, f"{{{NS['ssd']}}}Connector", name=f"{corner}_road", kind="input")
            ET.SubElement(connector, f"{{{NS['ssc']}}}Real")
            ET.SubElement(connections, f"{{{NS['ssd']}}}Connection", startConnector=f"{corner}_road",
                          endElement=corner, endConnector="z_road")
        system.insert(0, connectors)  # SSP 1.0: a system's connectors come before its elements
        for item in source.infolist():
            data = ET.tostring(root, xml_declaration=True, encoding="UTF-8") \
                if item.filename == "SystemStructure.ssd" else source.read(item)
            target.writestr(item, data)
    return dest


def fmpy_run(ssp: Path, step_s: float, design: dict[str, float]) -> np.ndarray:
    """fmpy's simulate_ssp of the variant with the SSD's bindings and the design: OUTPUTS at
    t_1 .. t_n, shape (n, len(OUTPUTS))."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

    bound = {f"{e.name}.{p.name}": p.value for e in read_ssd(str(ssp)).system.elements
             for binding in e.parameterBindings for values in binding.parameterValues for p in values.parameters}
    values = {**{k: float(v) for k, v in bound.items()}, **design}
    parameter_set = ParameterSet(parameters=[Parameter(name=k, type="Real", value=v) for k, v in values.items()])
    road = split_study().road
    assert road is not None
    delay = (values["body.a"] + values["body.b"]) / road.speed_m_s

    def height(t: float) -> float:
        return float(double_bump(np.array(t), road.amplitude_m))

    # a system input arrives one step late: give it the road one step ahead
    inputs: dict[str, Any] = {"front_road": lambda t: height(t + step_s),
                              "rear_road": lambda t: height(t + step_s - delay)}
    result = simulate_ssp(str(ssp), stop_time=STOP_S, step_size=step_s, parameter_set=parameter_set, input=inputs)
    n = int(round(STOP_S / step_s))
    assert len(result) >= n
    return np.column_stack([result[name][:n] for name in OUTPUTS])


@pytest.fixture(scope="module")
def series(tmp_path_factory: pytest.TempPathFactory, halfcar_fmu: Path) -> dict[str, np.ndarray]:
    """The outputs at t_1 .. t_n of the 1 ms grid: ours, the monolithic FMU's, and fmpy's at 2, 1
    and 0.5 ms (each sampled at the 1 ms points; fmpy at 2 ms at every other point)."""
    folder = tmp_path_factory.mktemp("independent")
    ssp = next(p for p in build_systems(folder) if p.stem == "halfcar_split")
    x_split = np.array([DESIGN[d.parameter] for d in split_study().design_variables])
    with Evaluator.open(split_study(STEP_S, STEP_S), ssp) as ours:
        assert ours.runner.loop_info["master"] == "gauss-seidel"
        response = ours.response(x_split, outputs=OUTPUTS)
    ours_y = np.column_stack([response.outputs[n] for n in OUTPUTS])[1:]
    with Evaluator.open(monolithic_study(STEP_S, STEP_S), halfcar_fmu) as monolithic:
        x_mono = np.array([DESIGN[SPLIT_NAMES[d.parameter]] for d in monolithic.study.design_variables])
        mono = monolithic.response(x_mono, outputs=[MONOLITHIC[n] for n in OUTPUTS])
    mono_y = np.column_stack([mono.outputs[MONOLITHIC[n]] for n in OUTPUTS])[1:]
    variant = with_road_connectors(ssp, folder / "halfcar_split_inputs.ssp")
    coarse = fmpy_run(variant, 2 * STEP_S, DESIGN)
    return {"ours": ours_y, "monolithic": mono_y, "fmpy 2 ms": coarse,
            "fmpy 1 ms": fmpy_run(variant, STEP_S, DESIGN), "fmpy 0.5 ms": fmpy_run(variant, STEP_S / 2, DESIGN)[1::2]}


def off(a: np.ndarray, b: np.ndarray, peak: np.ndarray) -> np.ndarray:
    """Max |a - b| per output, as a fraction of its peak."""
    return np.abs(a - b).max(axis=0) / peak


def test_fmpy_converges_at_first_order(series: dict[str, np.ndarray]) -> None:
    peak = np.abs(series["monolithic"]).max(axis=0)
    coarse_change = off(series["fmpy 2 ms"], series["fmpy 1 ms"][1::2], peak)
    fine_change = off(series["fmpy 1 ms"], series["fmpy 0.5 ms"], peak)
    assert np.all(fine_change < 0.05), fine_change  # small enough for a comparison to mean something
    assert np.all((1.6 < coarse_change / fine_change) & (coarse_change / fine_change < 2.5)), \
        (coarse_change, fine_change)


def test_ours_is_where_fmpy_converges(series: dict[str, np.ndarray]) -> None:
    """Ours lies within fmpy's own error estimate of fmpy's result at the same step, and close to
    fmpy's step-halving (Richardson) extrapolation."""
    peak = np.abs(series["monolithic"]).max(axis=0)
    fmpy_error = 2.0 * off(series["fmpy 1 ms"], series["fmpy 0.5 ms"], peak)  # first order: e(h) ~ 2 (F_h - F_h/2)
    assert np.all(off(series["ours"], series["fmpy 1 ms"], peak) <= 1.25 * fmpy_error)
    extrapolated = 2.0 * series["fmpy 0.5 ms"] - series["fmpy 1 ms"]
    assert np.all(off(series["ours"], extrapolated, peak) < 2e-3), off(series["ours"], extrapolated, peak)


def test_both_masters_agree_with_the_monolithic_fmu(series: dict[str, np.ndarray]) -> None:
    """The physics: the monolithic half car at the same step agrees with ours to 1e-4 of each
    output's peak, and with fmpy's extrapolated result as ours does."""
    peak = np.abs(series["monolithic"]).max(axis=0)
    assert np.all(off(series["ours"], series["monolithic"], peak) < 1e-4)
    extrapolated = 2.0 * series["fmpy 0.5 ms"] - series["fmpy 1 ms"]
    assert np.all(off(series["monolithic"], extrapolated, peak) < 2e-3)
