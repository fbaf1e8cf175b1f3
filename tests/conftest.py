"""Shared fixtures: one build of halfcar.fmu per test session, and a plain fmpy driver."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import build_fmu  # noqa: E402
from native_fmus import NATIVE_XML, build_native_fmu, halfcar_native_xml  # noqa: E402


FMUS = Path(__file__).resolve().parent / "fmus"

# a test that needs one of these builds an FMU (PythonFMU or gcc) in its session: the slow layer
FMU_FIXTURES = {"halfcar_fmu", "quartercar_fmu", "faulty_fmu", "quartercar3_fmu", "native_fmu", "first_order_fmu",
                "ishigami_fmu", "halfcar_native_fmu", "native3_fmu", "fmpy_driver"}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Tests on a built FMU are slow whether or not they say so: `pytest -m "not slow"` is the
    fast layer of fakes and analytic problems."""
    for item in items:
        params = getattr(getattr(item, "callspec", None), "params", {})  # a fixture named by a parameter, too
        named = {value for value in params.values() if isinstance(value, str)}
        if FMU_FIXTURES & (set(getattr(item, "fixturenames", ())) | named):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def halfcar_fmu(tmp_path_factory) -> Path:
    return build_fmu.build(tmp_path_factory.mktemp("fmu") / "halfcar.fmu")


def python_fmu(tmp_path_factory, name: str, slave: str, *project_files: str, fmi3: bool = False) -> Path:
    """tests/fmus/<slave> built into <name>.fmu by PythonFMU (pythonfmu3 for FMI 3.0)."""
    if fmi3:
        from pythonfmu3 import FmuBuilder
    else:
        from pythonfmu import FmuBuilder
    dest = tmp_path_factory.mktemp(name) / f"{name}.fmu"
    return Path(FmuBuilder.build_FMU(FMUS / slave, dest=dest, project_files=[FMUS / f for f in project_files]))


@pytest.fixture(scope="session")
def quartercar_fmu(tmp_path_factory) -> Path:
    """A vehicle FMU that is not ours: FMI 2.0, other model, other names."""
    return python_fmu(tmp_path_factory, "quartercar2", "quartercar_fmi2.py", "quartercar_model.py", "fmu_xml.py")


@pytest.fixture(scope="session")
def faulty_fmu(tmp_path_factory) -> Path:
    """Errors, raises, returns NaN or hangs, by region of its parameter space."""
    return python_fmu(tmp_path_factory, "faulty", "faulty_slave.py", "fmu_xml.py")


@pytest.fixture(scope="session")
def quartercar3_fmu(tmp_path_factory) -> Path:
    """The same quarter car as an FMI 3.0 co-simulation FMU."""
    return python_fmu(tmp_path_factory, "quartercar3", "quartercar_fmi3.py", "quartercar_model.py", fmi3=True)


class PlainFmpyDriver:
    """Drives an FMU through fmpy's FMU2Slave directly, capturing its log messages."""

    def __init__(self, fmu_path: Path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
        from fmpy.fmi1 import calloc, free

        self.unzipdir = extract(str(fmu_path))
        self.md = read_model_description(self.unzipdir)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[tuple[int, str]] = []

        def logger(component, instance, status, category, message):
            self.log.append((status, message.decode()))

        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="test")
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)

    def run(self, step_s: float, stop_s: float, parameters: dict[str, float] | None = None,
            inputs: dict[str, np.ndarray] | None = None, outputs: tuple[str, ...] = ()) -> np.ndarray:
        """Reset, initialise, step; inputs hold one value per communication point."""
        f = self.fmu
        n = int(round(stop_s / step_s))
        f.reset()
        f.setupExperiment(startTime=0.0)
        for name, value in (parameters or {}).items():
            f.setReal([self.vr[name]], [value])
        in_names = list(inputs or {})
        in_vr = [self.vr[k] for k in in_names]
        f.enterInitializationMode()
        if in_vr:
            f.setReal(in_vr, [float(inputs[k][0]) for k in in_names])
        f.exitInitializationMode()
        out_vr = [self.vr[k] for k in outputs]
        rows = [f.getReal(out_vr)]
        for k in range(n):
            if in_vr:
                f.setReal(in_vr, [float(inputs[name][k]) for name in in_names])
            f.doStep(k * step_s, step_s)
            rows.append(f.getReal(out_vr))
        return np.array(rows)

    def close(self):
        import shutil
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.unzipdir, ignore_errors=True)


@pytest.fixture
def fmpy_driver(halfcar_fmu):
    driver = PlainFmpyDriver(halfcar_fmu)
    yield driver
    try:
        driver.close()
    except Exception:
        pass  # a test may have left the instance in an error state on purpose


@pytest.fixture(scope="session")
def native_fmu(tmp_path_factory) -> Path:
    """A native FMI 2.0 FMU (C, gcc) that returns fmi2Error, fmi2Fatal, infinite outputs or
    aborts by region of p, and integrates its input from the input derivatives it is sent."""
    folder = tmp_path_factory.mktemp("native")
    return build_native_fmu(FMUS / "native_fmi2.c", NATIVE_XML, "native", folder / "native.fmu")


@pytest.fixture(scope="session")
def first_order_fmu(tmp_path_factory) -> Path:
    """The native FMU built to refuse second input derivatives."""
    folder = tmp_path_factory.mktemp("native1")
    return build_native_fmu(FMUS / "native_fmi2.c", NATIVE_XML, "native", folder / "native.fmu", ("FIRST_ORDER_ONLY",))


@pytest.fixture(scope="session")
def ishigami_fmu(tmp_path_factory) -> Path:
    """Its output is the Ishigami function of its three parameters."""
    return python_fmu(tmp_path_factory, "ishigami", "ishigami_slave.py", "fmu_xml.py")


@pytest.fixture(scope="session")
def halfcar_native_fmu(tmp_path_factory) -> Path:
    """A hand-written C half car: FMI 2.0, canInterpolateInputs, RK4 inside, other names."""
    folder = tmp_path_factory.mktemp("halfcar_native")
    return build_native_fmu(FMUS / "halfcar_native.c", halfcar_native_xml(), "halfcar_native",
                            folder / "halfcar_native.fmu")


@pytest.fixture(scope="session")
def native3_fmu(tmp_path_factory) -> Path:
    """A native FMI 3.0 co-simulation FMU written in C."""
    from native_fmus import NATIVE3_XML
    folder = tmp_path_factory.mktemp("native3")
    return build_native_fmu(FMUS / "native_fmi3.c", NATIVE3_XML, "native3", folder / "native3.fmu")
