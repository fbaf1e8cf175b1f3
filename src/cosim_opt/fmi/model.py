"""What an FMU is, read without running it: its archive, its model description and variables,
whether this process can co-simulate it, and the communication grid of a simulation."""
from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import numpy as np

from cosim_opt.errors import FmuError

ModelDescription = Any  # fmpy.model_description.ModelDescription (fmpy is imported lazily)


@dataclass(frozen=True)
class Variable:
    """What a model description says of one variable."""

    name: str
    value_reference: int
    causality: str
    variability: str
    type: str
    unit: str | None
    start: str | None
    min: str | None
    max: str | None
    description: str | None
    initial: str | None = None  # exact | approx | calculated (fmpy fills FMI 2's defaults)
    items: tuple[int, ...] = ()  # an Enumeration's declared item values


FLOAT32_MAX = float(np.finfo(np.float32).max)
# the values an FMI type holds: FMI 1 and 2 Integer is a C int (32 bits), FMI 3 has each width;
# a value beyond them would wrap (or overflow to inf) in the ctypes array it is passed in
VALUE_RANGES: dict[str, tuple[float, float]] = {
    "Integer": (-2**31, 2**31 - 1), "Float32": (-FLOAT32_MAX, FLOAT32_MAX),
    **{f"Int{n}": (-2**(n - 1), 2**(n - 1) - 1) for n in (8, 16, 32, 64)},
    **{f"UInt{n}": (0, 2**n - 1) for n in (8, 16, 32, 64)}}


def range_problem(fmi_type: str, value: float, fmu_name: str) -> str | None:
    """Why a value does not fit an FMI type, e.g. 4294967299 an Integer (None: it does; a
    study's Enumeration is checked by its items, which fit its type)."""
    if fmi_type not in VALUE_RANGES:
        return None
    low, high = VALUE_RANGES[fmi_type]
    if low <= value <= high:  # Python compares a float with an int exactly (2.0**63 > 2**63 - 1)
        return None
    kind = "Integer (32 bits)" if fmi_type == "Integer" else fmi_type
    holds = f"±{high:.6g}" if fmi_type == "Float32" else f"{int(low)}..{int(high)}"
    if value > high and float(high) != high:  # an Int64's or UInt64's largest is no float64: it reads as 2**63 (2**64)
        return (f"it is {kind} in {fmu_name}, which holds {holds}, but its largest is not representable as a "
                f"float64 (values pass through float64 in a study, where it reads as {int(float(high))}): the "
                f"largest value that can be set is {int(math.nextafter(float(high), 0.0))}")
    return f"it is {kind} in {fmu_name}, which holds {holds}"


@dataclass(frozen=True)
class Grid:
    """Communication points t_k = k * step_s, k = 0..n_steps; outputs every `output_every` steps."""

    stop_time_s: float
    step_s: float
    output_every: int = 1

    @property
    def n_steps(self) -> int:
        return int(round(self.stop_time_s / self.step_s))

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.n_steps + 1) * self.step_s

    @property
    def output_times(self) -> np.ndarray:
        return self.times[:: self.output_every]


def read_variables(model_description: ModelDescription) -> dict[str, Variable]:
    """Name -> Variable for every model variable; a unit, min or max the variable does not give
    is its declared type's (FMI 2 SimpleType, FMI 3 *Type)."""
    out = {}
    for v in model_description.modelVariables:
        declared = getattr(v, "declaredType", None)
        unit = v.unit or (declared.unit if declared is not None else None)
        low, high = (v.min if v.min is not None else getattr(declared, "min", None),
                     v.max if v.max is not None else getattr(declared, "max", None))
        items = tuple(int(i.value) for i in getattr(declared, "items", None) or ()) if v.type == "Enumeration" else ()
        out[v.name] = Variable(v.name, v.valueReference, v.causality, v.variability, v.type,
                               unit, v.start, low, high, v.description, v.initial, items)
    return out


def _read_unsigned_bounds(model_description: ModelDescription, xml: bytes) -> None:
    """Give FMI 3 unsigned integers the min and max their XML declares: FMPy reads them only for
    Real, Enumeration, Float* and Int* variables, so a UInt32 with max="10" would arrive
    unbounded (a UInt*Type's it keeps, with all its attributes)."""
    if not model_description.fmiVersion.startswith("3."):
        return
    root = ElementTree.fromstring(xml)
    bounds = {e.get("name"): (e.get("min"), e.get("max")) for e in root.iterfind("ModelVariables/*")
              if e.tag.startswith("UInt")}
    for v in model_description.modelVariables:
        if v.name in bounds:
            v.min, v.max = bounds[v.name]


def variable_lines(variables: Mapping[str, Variable]) -> list[str]:
    """The variables by causality, one line each, as `cosim-opt inspect` lists them."""
    lines = []
    for causality in ("parameter", "input", "output", "local"):
        rows = [v for v in variables.values() if v.causality == causality]
        if rows:
            lines.append(f"\n{causality}s ({len(rows)}):")
        for v in rows:
            bounds = f" [{v.min or '-inf'}, {v.max or 'inf'}]" if (v.min or v.max) else ""
            lines.append(f"  {v.name:<18} {v.type:<8} {v.unit or '':<7} start={v.start or '-':<10}{bounds}"
                         f"  {v.variability:<10} {v.description or ''}")
    return lines


def unsafe_members(names: list[str]) -> list[str]:
    """The members of an archive (an FMU, an SSP) that would land outside its folder when
    extracted: absolute paths, '..', drive letters."""
    return [n for n in names if n.startswith(("/", "\\")) or ".." in n.replace("\\", "/").split("/")
            or (len(n) > 1 and n[1] == ":")]


def check_archive(path: Path) -> None:
    """Refuse, before anything is extracted, an FMU that is no zip archive or holds paths
    that would land outside its folder (absolute paths, '..', drive letters)."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except (zipfile.BadZipFile, OSError) as e:
        raise FmuError(f"{path} is not a readable FMU (an FMU is a zip archive): {e}") from None
    unsafe = unsafe_members(names)
    if unsafe:
        raise FmuError(f"{path} holds paths that escape its folder, refused before extraction: "
                       + ", ".join(repr(n) for n in unsafe[:5]))
    if "modelDescription.xml" not in names:
        raise FmuError(f"{path} is not a readable FMU: it has no modelDescription.xml")


def _check_root(path: Path) -> None:
    """fmpy assumes <fmiModelDescription fmiVersion=...>; say so plainly when it is not there."""
    try:
        with zipfile.ZipFile(path) as archive, archive.open("modelDescription.xml") as xml:
            _, root = next(ElementTree.iterparse(xml, events=("start",)))
    except (ElementTree.ParseError, StopIteration) as e:
        raise FmuError(f"{path}: its modelDescription.xml is not well-formed XML ({e}); re-export the FMU") from None
    if root.tag != "fmiModelDescription":
        raise FmuError(f"{path}: its modelDescription.xml has the root element <{root.tag}>, not "
                       "<fmiModelDescription>, so it is no FMI model description; re-export the FMU")
    if root.get("fmiVersion") is None:
        raise FmuError(f"{path}: its modelDescription.xml does not say its FMI version (no fmiVersion "
                       "attribute on <fmiModelDescription>); re-export the FMU")


_DESCRIPTIONS: dict[tuple[str, int, int], ModelDescription] = {}  # (path, mtime, size) -> its description
_KEPT = 32  # descriptions a process keeps: a system's components and a study's FMU, with room


def describe_fmu(path: str | Path) -> ModelDescription:
    """The model description of an FMU file, without extracting or instantiating it: read once
    per process while the file stays as it is (the command's checks, the evaluator and the
    runner's loop description all ask; a rewritten file is read again). Treat it as read-only."""
    path = Path(path)
    if not path.is_file():
        raise FmuError(f"FMU file not found: {path}")
    stat = path.stat()
    key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    if key not in _DESCRIPTIONS:
        if len(_DESCRIPTIONS) >= _KEPT:
            del _DESCRIPTIONS[next(iter(_DESCRIPTIONS))]  # the oldest
        _DESCRIPTIONS[key] = _read_description(path)
    return _DESCRIPTIONS[key]


def _read_description(path: Path) -> ModelDescription:
    from fmpy import read_model_description
    check_archive(path)
    _check_root(path)
    try:
        model_description = read_model_description(str(path))
        with zipfile.ZipFile(path) as archive:
            _read_unsigned_bounds(model_description, archive.read("modelDescription.xml"))
        return model_description
    except Exception as e:
        raise FmuError(f"{path} is not a readable FMU: {e}") from None


def check_runnable(path: str | Path, model_description: ModelDescription) -> list[str]:
    """Why this process cannot simulate the FMU (empty: it can)."""
    from fmpy import platform, supported_platforms
    problems = []
    if model_description.coSimulation is None and model_description.modelExchange is None:
        if getattr(model_description, "scheduledExecution", None) is not None:
            problems.append(f"{path} offers only scheduled execution (FMI 3), which cosim-opt does not run: "
                            "re-export it with a co-simulation or model-exchange interface")
        else:
            problems.append(f"{path} has neither a co-simulation nor a model-exchange interface; re-export it")
    version = model_description.fmiVersion
    if version not in ("1.0", "2.0") and not version.startswith("3."):
        problems.append(f"{path} is FMI {version}: only FMI 1.0, 2.0 and 3.0 are supported")
    try:
        platforms = supported_platforms(str(path))
    except Exception:
        platforms = []
    if platform not in platforms:
        problems.append(f"{path} has no binary for this platform ({platform}); it has: "
                        f"{', '.join(p for p in platforms if p != 'c-code') or 'none'}")
    return problems


def fmu_summary(path: str | Path, model_description: ModelDescription) -> str:
    """One line of what the FMU is: its model, FMI version, the interface this process simulates
    (none named where it has neither: check_runnable says what it offers), its generator."""
    md = model_description
    interface = "co-simulation" if md.coSimulation is not None else \
        "model exchange only" if md.modelExchange is not None else None
    parts = (md.modelName, f"FMI {md.fmiVersion}", interface, md.generationTool and f"generated by {md.generationTool}")
    return f"{path}: " + ", ".join(part for part in parts if part)


def is_model_exchange(model_description: ModelDescription) -> bool:
    """Simulated as model exchange (FMPy's CVODE): an FMU without a co-simulation interface;
    one with both interfaces is co-simulated."""
    return model_description.coSimulation is None


def fixed_step_s(model_description: ModelDescription) -> tuple[float, str] | None:
    """(the step every communication step must be a whole multiple of, where the FMU says so),
    or None: FMI 3 fixedInternalStepSize, or the default experiment's step of an FMI 2
    co-simulation FMU that cannot handle a variable communication step."""
    cs = model_description.coSimulation
    if cs is None:
        return None
    if model_description.fmiVersion.startswith("3.") and cs.fixedInternalStepSize:
        return float(cs.fixedInternalStepSize), "its fixedInternalStepSize"
    experiment = model_description.defaultExperiment
    if model_description.fmiVersion == "2.0" and not cs.canHandleVariableCommunicationStepSize \
            and experiment is not None and experiment.stepSize:
        return float(experiment.stepSize), ("the step of its DefaultExperiment: it cannot handle a variable "
                                            "communication step (canHandleVariableCommunicationStepSize=\"false\")")
    return None


def step_problem(model_description: ModelDescription, step_s: float, fmu_name: str) -> str | None:
    """The problem of a communication step that is no whole multiple of the FMU's fixed step."""
    fixed = fixed_step_s(model_description)
    if fixed is None or not (step_s > 0):
        return None
    needed, why = fixed
    ratio = step_s / needed
    if round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9 * max(1.0, ratio):
        return None
    return (f"simulation.step_s = {step_s:g} is not a whole multiple of {fmu_name}'s fixed step {needed:g} s "
            f"({why}): use step_s = {needed:g} or a whole multiple of it")
