"""The split half car's C components (fmu_src/split/), each alone against an independent scipy
integration of its equations, their declared feed-through against their behaviour, the semi-active
corner reduced to the passive one, and the two SSP systems against SPEC's Table-1 values."""
from __future__ import annotations

import math
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmu_src.split import build
from fmu_src.split.build import BuildError, Element, build_systems

STEP_S = 1e-3
Signal = Callable[[float], tuple[float, float, float]]  # t -> value, first and second derivative


@pytest.fixture(scope="session")
def systems(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """halfcar_split.ssp and semi_active.ssp, built once into a temporary folder."""
    return {p.stem: p for p in build_systems(tmp_path_factory.mktemp("split"))}


@pytest.fixture(scope="session")
def fmus(systems: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The four component FMUs, as the .ssp files carry them."""
    folder = tmp_path_factory.mktemp("components")
    found = {}
    for ssp in systems.values():
        with zipfile.ZipFile(ssp) as z:
            for name in z.namelist():
                if name.startswith("resources/") and name.endswith(".fmu"):
                    found[Path(name).stem] = Path(z.extract(name, folder))
    return found


class Slave:
    """One FMU2Slave, its variables by name and the messages it logged."""

    def __init__(self, fmu: Path, unzipdir: Path) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        extract(str(fmu), str(unzipdir))
        self.md = read_model_description(str(unzipdir))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[str] = []

        def logger(component: Any, instance: Any, status: int, category: Any, message: bytes) -> None:
            self.log.append(message.decode())

        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(unzipdir),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=fmu.stem)
        self.fmu.instantiate(callbacks=self.callbacks)

    def start(self, parameters: dict[str, float]) -> None:
        """Reset, set the parameters, initialise at t = 0."""
        self.fmu.reset()
        self.fmu.setupExperiment(startTime=0.0)
        self.set(parameters)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set(self, values: dict[str, float]) -> None:
        """Set variables by name."""
        if values:
            self.fmu.setReal([self.vr[n] for n in values], list(values.values()))

    def drive(self, signals: dict[str, Signal], t: float) -> None:
        """Set each input to its signal's value and first two derivatives at t."""
        names = list(signals)
        at = [signals[n](t) for n in names]
        self.set({n: v[0] for n, v in zip(names, at)})
        vrs = [self.vr[n] for n in names]
        self.fmu.setRealInputDerivatives(vrs * 2, [1] * len(names) + [2] * len(names),
                                         [v[1] for v in at] + [v[2] for v in at])

    def get(self, names: list[str]) -> list[float]:
        """Variables by name."""
        return self.fmu.getReal([self.vr[n] for n in names])


@pytest.fixture
def open_slave(tmp_path: Path) -> Iterator[Callable[[Path], Slave]]:
    """Opens slaves that are freed when the test ends."""
    opened: list[Slave] = []

    def open_one(fmu: Path) -> Slave:
        opened.append(Slave(fmu, tmp_path / f"{fmu.stem}{len(opened)}"))
        return opened[-1]

    yield open_one
    for s in opened:
        s.fmu.terminate()
        s.fmu.freeInstance()


def simulate(slave: Slave, parameters: dict[str, float], signals: dict[str, Signal], outputs: list[str],
             stop_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and outputs at every communication point, the inputs given as value + derivatives."""
    slave.start(parameters)
    n = int(round(stop_s / STEP_S))
    rows = []
    for k in range(n + 1):
        t = k * STEP_S
        slave.drive(signals, t)
        rows.append(slave.get(outputs))
        if k < n:
            slave.fmu.doStep(t, STEP_S)
    return np.arange(n + 1) * STEP_S, np.array(rows)


def sine(amplitude: float, frequency_hz: float, phase: float = 0.0, offset: float = 0.0) -> Signal:
    """offset + amplitude sin(w t + phase), with its derivatives."""
    w = 2 * math.pi * frequency_hz
    return lambda t: (offset + amplitude * math.sin(w * t + phase), amplitude * w * math.cos(w * t + phase),
                      -amplitude * w * w * math.sin(w * t + phase))


def relative_error(y: np.ndarray, reference: np.ndarray) -> float:
    """The largest deviation of each column over its largest magnitude, over all columns."""
    return float(np.max(np.max(np.abs(y - reference), axis=0) / np.max(np.abs(reference), axis=0)))


Inputs = dict[str, float]


def integrate(rhs: Callable[[float, np.ndarray, Inputs], np.ndarray], signals: dict[str, Signal], n_state: int,
              t: np.ndarray) -> np.ndarray:
    """scipy's reference integration from the zero state, sampled at t (rows: states).

    Across each communication step the inputs are what the FMU is given: the quadratic through the
    signal's value and derivatives at the step's start. So the comparison measures the component's
    own integration error, not the master's input extrapolation."""
    x = np.zeros(n_state)
    rows = [x]
    for t0, t1 in zip(t[:-1], t[1:]):
        taylor = {n: s(float(t0)) for n, s in signals.items()}

        def step_rhs(time: float, state: np.ndarray) -> np.ndarray:
            ds = time - t0
            return rhs(time, state, {n: v + ds * d1 + 0.5 * ds * ds * d2 for n, (v, d1, d2) in taylor.items()})

        solution = solve_ivp(step_rhs, (float(t0), float(t1)), x, rtol=1e-10, atol=1e-14, method="DOP853")
        assert solution.success
        x = solution.y[:, -1]
        rows.append(x)
    return np.array(rows).T


@pytest.mark.slow
def test_body_matches_an_independent_integration(fmus: dict[str, Path], open_slave: Callable[[Path], Slave]) -> None:
    """Heave and pitch (large enough for sin and cos to matter) under prescribed forces."""
    M, I, a, b = 600.0, 950.0, 1.2, 1.5
    F_front, F_rear = sine(2500.0, 1.3, offset=300.0), sine(1800.0, 0.7, phase=1.0)
    names = ["z_front", "z_rear", "v_front", "v_rear", "acc_front", "acc_rear", "zc", "theta"]
    t, y = simulate(open_slave(fmus["body"]), {"M": M, "I": I, "a": a, "b": b},
                    {"F_front": F_front, "F_rear": F_rear}, names, 2.0)

    def rhs(time: float, x: np.ndarray, u: Inputs) -> np.ndarray:
        ff, fr = u["F_front"], u["F_rear"]
        return np.array([x[2], x[3], (ff + fr) / M, (ff * a - fr * b) * math.cos(x[1]) / I])

    zc, th, zcd, thd = integrate(rhs, {"F_front": F_front, "F_rear": F_rear}, 4, t)
    forces = np.array([[F_front(s)[0], F_rear(s)[0]] for s in t])
    zcdd = forces.sum(axis=1) / M
    thdd = (forces[:, 0] * a - forces[:, 1] * b) * np.cos(th) / I
    reference = np.column_stack([zc + a * np.sin(th), zc - b * np.sin(th), zcd + a * thd * np.cos(th),
                                 zcd - b * thd * np.cos(th), zcdd + a * thdd, zcdd - b * thdd, zc, th])
    assert np.max(np.abs(th)) > 0.3  # far from the small-angle regime
    assert relative_error(y, reference) < 1e-6


def corner_reference(p: dict[str, float], signals: dict[str, Signal], t: np.ndarray,
                     damping: Callable[[Inputs], float]) -> np.ndarray:
    """The corner's outputs (force .. z_dot) from scipy, the damping coefficient a function of the inputs."""
    def rhs(time: float, x: np.ndarray, u: Inputs) -> np.ndarray:
        force = p["k_spring"] * (x[0] - u["z_body"]) + damping(u) * (x[1] - u["v_body"])
        return np.array([x[1], (-p["k_tyre"] * (x[0] - u["z_road"]) - force) / p["m_unsprung"]])

    z, zd = integrate(rhs, signals, 2, t)
    u = {n: np.array([s(time)[0] for time in t]) for n, s in signals.items()}
    c = np.array([damping({n: float(v[i]) for n, v in u.items()}) for i in range(len(t))])
    return np.column_stack([p["k_spring"] * (z - u["z_body"]) + c * (zd - u["v_body"]), z - u["z_body"],
                            z - u["z_road"], p["static_load"] + p["k_tyre"] * (u["z_road"] - z), z, zd])


CORNER_OUTPUTS = ["force", "deflection", "tyre_deflection", "tyre_load", "z", "z_dot"]
BOB_HZ = 1.5  # the body's attachment point bobbing (height and velocity consistent) over a road bump train
CORNER_SIGNALS = {"z_body": sine(0.03, BOB_HZ), "v_body": sine(0.03 * 2 * math.pi * BOB_HZ, BOB_HZ, phase=math.pi / 2),
                  "z_road": sine(0.02, 9.0, offset=0.02)}
REAR_CORNER = {"k_spring": 12000.0, "damping": 1500.0, "k_tyre": 90000.0, "m_unsprung": 30.0, "static_load": 2900.0}


@pytest.mark.slow
def test_corner_matches_an_independent_integration(fmus: dict[str, Path],
                                                   open_slave: Callable[[Path], Slave]) -> None:
    """The unsprung mass between its suspension and its tyre, under prescribed body and road motion."""
    t, y = simulate(open_slave(fmus["corner"]), REAR_CORNER, CORNER_SIGNALS, CORNER_OUTPUTS, 1.5)
    reference = corner_reference(REAR_CORNER, CORNER_SIGNALS, t, lambda u: REAR_CORNER["damping"])
    assert relative_error(y, reference) < 1e-6


@pytest.mark.slow
def test_semi_active_corner_clips_its_command(fmus: dict[str, Path], open_slave: Callable[[Path], Slave]) -> None:
    """The delivered damping is the command clipped to [c_min, c_max], both bounds reached."""
    p = {"k_spring": 12000.0, "c_min": 400.0, "c_max": 3000.0, "k_tyre": 90000.0, "m_unsprung": 30.0,
         "static_load": 2900.0}
    command = sine(2500.0, 2.0, offset=1700.0)
    signals = {**CORNER_SIGNALS, "c_command": command}
    t, y = simulate(open_slave(fmus["corner_sa"]), p, signals, CORNER_OUTPUTS + ["damping"], 1.5)

    def delivered(u: Inputs) -> float:
        return min(max(u["c_command"], p["c_min"]), p["c_max"])

    assert relative_error(y[:, :6], corner_reference(p, signals, t, delivered)) < 1e-6
    assert y[:, 6].min() == p["c_min"] and y[:, 6].max() == p["c_max"]


def skyhook_groundhook(c_sky: float, c_ground: float, c_min: float, c_max: float, v_body: float,
                       v_wheel: float) -> float:
    """The damping that puts -c_sky v_body + c_ground v_wheel on the body, as far as a damper can."""
    wanted, v_rel = -c_sky * v_body + c_ground * v_wheel, v_wheel - v_body
    if v_rel == 0.0 or wanted / v_rel <= 0.0:  # no force asked, or one a damper cannot give
        return c_min
    return min(max(wanted / v_rel, c_min), c_max)


@pytest.mark.slow
def test_controller_follows_the_skyhook_groundhook_law(fmus: dict[str, Path],
                                                       open_slave: Callable[[Path], Slave]) -> None:
    """The command over many velocity pairs, including equal velocities and nearly equal ones."""
    gains = {"c_sky": 2500.0, "c_ground": 800.0, "c_min": 300.0, "c_max": 4000.0}
    controller = open_slave(fmus["controller"])
    controller.start(gains)
    rng = np.random.default_rng(3)
    pairs = [tuple(v) for v in rng.normal(0.0, 0.5, (400, 2))] + [(0.3, 0.3), (0.0, 0.0), (0.2, 0.2 + 1e-13),
                                                                   (-0.4, -0.4 - 1e-15), (0.1, -0.2)]
    seen = set()
    for v_body, v_wheel in pairs:
        controller.set({"v_body": v_body, "v_wheel": v_wheel})
        (command,) = controller.get(["c_command"])
        expected = skyhook_groundhook(gains["c_sky"], gains["c_ground"], gains["c_min"], gains["c_max"],
                                      v_body, v_wheel)
        assert command == pytest.approx(expected, rel=1e-12), (v_body, v_wheel)
        seen.add("min" if command == 300.0 else "max" if command == 4000.0 else "between")
    assert seen == {"min", "max", "between"}


EXPECTED_FEED_THROUGH = {
    "body": {"z_front": set(), "z_rear": set(), "v_front": set(), "v_rear": set(), "zc": set(), "theta": set(),
             "acc_front": {"F_front", "F_rear"}, "acc_rear": {"F_front", "F_rear"}},
    "corner": {"force": {"z_body", "v_body"}, "deflection": {"z_body"}, "tyre_deflection": {"z_road"},
               "tyre_load": {"z_road"}, "z": set(), "z_dot": set()},
    "corner_sa": {"force": {"z_body", "v_body", "c_command"}, "deflection": {"z_body"},
                  "tyre_deflection": {"z_road"}, "tyre_load": {"z_road"}, "z": set(), "z_dot": set(),
                  "damping": {"c_command"}},
    "controller": {"c_command": {"v_body", "v_wheel"}},
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(EXPECTED_FEED_THROUGH))
def test_declared_feed_through_is_the_behaviour(name: str, fmus: dict[str, Path],
                                                open_slave: Callable[[Path], Slave]) -> None:
    """Each output declares the inputs it feeds through, and exactly those change it at once."""
    slave = open_slave(fmus[name])
    declared = {u.variable.name: {d.name for d in u.dependencies} for u in slave.md.outputs}
    assert declared == EXPECTED_FEED_THROUGH[name]
    inputs = [v.name for v in slave.md.modelVariables if v.causality == "input"]
    outputs = list(declared)
    slave.start({})
    start = {n: 0.1 * (i + 1) * (-1) ** i for i, n in enumerate(inputs)}
    if "c_command" in start:
        start["c_command"] = 1500.0
    for k in range(50):  # away from the zero state
        slave.set(start)
        slave.fmu.doStep(k * STEP_S, STEP_S)
    slave.set(start)
    before = slave.get(outputs)
    for changed in inputs:
        slave.set({**start, changed: start[changed] + (700.0 if changed == "c_command" else 0.37)})
        after = slave.get(outputs)
        for out, y0, y1 in zip(outputs, before, after):
            assert (y1 != y0) == (changed in declared[out]), f"{name}.{out} after changing {changed}"
        slave.set(start)


@pytest.mark.slow
def test_semi_active_corner_without_control_is_the_passive_corner(
        fmus: dict[str, Path], open_slave: Callable[[Path], Slave]) -> None:
    """c_sky = c_ground = 0 and c_min = c_max = damping: corner_sa + controller give corner's outputs."""
    passive, semi, controller = (open_slave(fmus[n]) for n in ("corner", "corner_sa", "controller"))
    damping = REAR_CORNER["damping"]
    passive.start(REAR_CORNER)
    semi.start({**{k: v for k, v in REAR_CORNER.items() if k != "damping"}, "c_min": damping, "c_max": damping})
    controller.start({"c_sky": 0.0, "c_ground": 0.0, "c_min": damping, "c_max": damping})
    worst = 0.0
    for k in range(1000):
        t = k * STEP_S
        passive.drive(CORNER_SIGNALS, t)
        semi.drive(CORNER_SIGNALS, t)
        controller.set({"v_body": CORNER_SIGNALS["v_body"](t)[0], "v_wheel": semi.get(["z_dot"])[0]})
        semi.set({"c_command": controller.get(["c_command"])[0]})
        y_passive, y_semi = np.array(passive.get(CORNER_OUTPUTS)), np.array(semi.get(CORNER_OUTPUTS))
        worst = max(worst, float(np.max(np.abs(y_semi - y_passive) / np.maximum(np.abs(y_passive), 1e-3))))
        for s in (passive, semi, controller):
            s.fmu.doStep(t, STEP_S)
    assert abs(y_passive[0]) > 10.0  # the comparison saw real suspension forces
    assert worst < 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("fmu, parameter, value", [("corner", "m_unsprung", 0.0), ("corner_sa", "m_unsprung", 0.0),
                                                   ("body", "I", -1.0), ("controller", "c_max", 100.0)])
def test_a_bad_parameter_fails_initialisation_naming_it(fmu: str, parameter: str, value: float, fmus: dict[str, Path],
                                                         open_slave: Callable[[Path], Slave]) -> None:
    """m_unsprung = 0 (and the like) is refused at fmi2ExitInitializationMode with its name and value."""
    from fmpy.fmi1 import FMICallException
    slave = open_slave(fmus[fmu])
    with pytest.raises(FMICallException):
        slave.start({parameter: value})
    assert any(f"{parameter} = {value:g}" in m for m in slave.log), slave.log


@pytest.mark.slow
def test_a_diverging_state_is_an_error_naming_it(fmus: dict[str, Path], open_slave: Callable[[Path], Slave]) -> None:
    """A tyre far too stiff for the internal step blows up: fmi2Error and a message, not NaN outputs."""
    from fmpy.fmi1 import FMICallException
    slave = open_slave(fmus["corner"])
    slave.start({"k_tyre": 1e13})
    with pytest.raises(FMICallException):
        for k in range(1000):
            slave.set({"z_road": 0.01})
            slave.fmu.doStep(k * STEP_S, STEP_S)
    assert any("is no longer finite" in m and ("state z " in m or "state z_dot" in m) for m in slave.log), slave.log


@pytest.mark.slow
def test_reset_restores_the_start_values(fmus: dict[str, Path], open_slave: Callable[[Path], Slave]) -> None:
    """After a run with other parameters, fmi2Reset brings back the model description's start values."""
    slave = open_slave(fmus["corner"])
    starts = {v.name: float(v.start) for v in slave.md.modelVariables if v.causality == "parameter"}
    slave.start(REAR_CORNER)
    slave.fmu.doStep(0.0, STEP_S)
    slave.fmu.reset()
    assert slave.get(list(starts)) == list(starts.values())


# -- the systems ------------------------------------------------------------------------------------
G = 9.80665
TABLE1 = {"M": 580.0, "I": 910.0, "a": 1.25, "b": 1.45}
FRONT = {"k_spring": 10000.0, "damping": 1000.0, "k_tyre": 100000.0, "m_unsprung": 40.0,
         "static_load": G * (580.0 * 1.45 / 2.7 + 40.0)}
REAR = {"k_spring": 10000.0, "damping": 1000.0, "k_tyre": 100000.0, "m_unsprung": 30.0,
        "static_load": G * (580.0 * 1.25 / 2.7 + 30.0)}
PASSIVE_WIRING = {("body", "z_front", "front", "z_body"), ("body", "v_front", "front", "v_body"),
                  ("front", "force", "body", "F_front"), ("body", "z_rear", "rear", "z_body"),
                  ("body", "v_rear", "rear", "v_body"), ("rear", "force", "body", "F_rear")}


def read_system(path: Path) -> tuple[dict[str, tuple[str, dict[str, float]]], set[tuple[str, str, str, str]]]:
    """fmpy's validating SSD reader: element -> (source, bound parameters), and the connections."""
    from fmpy.ssp.ssd import read_ssd
    system = read_ssd(str(path), validate=True).system
    elements = {e.name: (e.source, {p.name: float(p.value) for b in e.parameterBindings
                                    for s in b.parameterValues for p in s.parameters})
                for e in system.elements}
    connections = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in system.connections}
    return elements, connections


@pytest.mark.slow
def test_halfcar_split_system_holds_the_paper_values(systems: dict[str, Path], fmus: dict[str, Path]) -> None:
    """Table-1 and the reference design bound to body, front and rear; the corners wired to the body."""
    elements, connections = read_system(systems["halfcar_split"])
    assert elements == {"body": ("resources/body.fmu", TABLE1), "front": ("resources/corner.fmu", pytest.approx(FRONT)),
                        "rear": ("resources/corner.fmu", pytest.approx(REAR))}
    assert connections == PASSIVE_WIRING
    assert FRONT["static_load"] == pytest.approx(3446.9, abs=0.05)  # SPEC section 8's figures
    assert REAR["static_load"] == pytest.approx(2927.5, abs=0.05)
    with zipfile.ZipFile(systems["halfcar_split"]) as z:
        assert sorted(z.namelist()) == ["SystemStructure.ssd", "resources/body.fmu", "resources/corner.fmu"]
    from fmpy import read_model_description
    for fmu, values in (("body", TABLE1), ("corner", FRONT)):  # the FMUs start where the system binds them
        starts = {v.name: float(v.start) for v in read_model_description(str(fmus[fmu])).modelVariables
                  if v.causality == "parameter"}
        assert starts == pytest.approx(values)


@pytest.mark.slow
def test_semi_active_system_wires_the_controllers(systems: dict[str, Path]) -> None:
    """Each controller reads its corner's body and wheel velocities and commands its damper."""
    elements, connections = read_system(systems["semi_active"])
    assert {n: source for n, (source, _) in elements.items()} == {
        "body": "resources/body.fmu", "front": "resources/corner_sa.fmu", "rear": "resources/corner_sa.fmu",
        "front_controller": "resources/controller.fmu", "rear_controller": "resources/controller.fmu"}
    assert elements["body"][1] == TABLE1
    for corner, passive in (("front", FRONT), ("rear", REAR)):
        bound = elements[corner][1]
        assert {k: bound[k] for k in ("k_spring", "k_tyre", "m_unsprung", "static_load")} == pytest.approx(
            {k: passive[k] for k in ("k_spring", "k_tyre", "m_unsprung", "static_load")})
        controller = elements[f"{corner}_controller"][1]
        assert (controller["c_min"], controller["c_max"]) == (bound["c_min"], bound["c_max"])
        assert 0 < bound["c_min"] < passive["damping"] < bound["c_max"]
    assert connections == PASSIVE_WIRING | {
        ("body", f"v_{c}", f"{c}_controller", "v_body") for c in ("front", "rear")} | {
        (c, "z_dot", f"{c}_controller", "v_wheel") for c in ("front", "rear")} | {
        (f"{c}_controller", "c_command", c, "c_command") for c in ("front", "rear")}


def test_without_gcc_the_build_says_so_in_one_line(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """No compiler: one line naming gcc, before anything is written."""
    monkeypatch.setattr(build.shutil, "which", lambda name: None)
    with pytest.raises(BuildError, match="^gcc is not on PATH") as raised:
        build.build_component(build.BODY_FMU, tmp_path / "body.fmu")
    assert "\n" not in str(raised.value) and not list(tmp_path.iterdir())


def test_miswired_systems_are_refused() -> None:
    """An output fed to an output, an input fed twice and an unknown parameter are each reported."""
    elements = [Element("body", build.BODY_FMU, {"M": 580.0}), Element("front", build.CORNER_FMU, {"mass": 40.0})]
    problems = build.wiring_problems(elements, [("body.z_front", "front.force"), ("body.z_front", "front.z_body"),
                                                ("body.z_rear", "front.z_body")])
    assert problems == ["body.z_front -> front.force: front.force is not an input", "front.z_body is fed twice",
                        "front.mass is not a parameter of corner"]
    assert build.wiring_problems(*build.HALFCAR_SPLIT) == [] and build.wiring_problems(*build.SEMI_ACTIVE) == []
