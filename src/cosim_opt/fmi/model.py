"""What an FMU is, read without running it: its archive, its model description and variables,
whether this process can co-simulate it, and the communication grid of a simulation."""
from __future__ import annotations

import zipfile
from dataclasses import dataclass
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
    """Name -> Variable for every model variable."""
    out = {}
    for v in model_description.modelVariables:
        declared = getattr(v, "declaredType", None)
        unit = v.unit or (declared.unit if declared is not None else None)
        items = tuple(int(i.value) for i in getattr(declared, "items", None) or ()) if v.type == "Enumeration" else ()
        out[v.name] = Variable(v.name, v.valueReference, v.causality, v.variability, v.type,
                               unit, v.start, v.min, v.max, v.description, v.initial, items)
    return out


def check_archive(path: Path) -> None:
    """Refuse, before anything is extracted, an FMU that is no zip archive or holds paths
    that would land outside its folder (absolute paths, '..', drive letters)."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except (zipfile.BadZipFile, OSError) as e:
        raise FmuError(f"{path} is not a readable FMU (an FMU is a zip archive): {e}") from None
    unsafe = []
    for name in names:
        parts = name.replace("\\", "/").split("/")
        if name.startswith(("/", "\\")) or ".." in parts or (len(name) > 1 and name[1] == ":"):
            unsafe.append(name)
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


def describe_fmu(path: str | Path) -> ModelDescription:
    """The model description of an FMU file, without extracting or instantiating it."""
    from fmpy import read_model_description
    path = Path(path)
    if not path.is_file():
        raise FmuError(f"FMU file not found: {path}")
    check_archive(path)
    _check_root(path)
    try:
        return read_model_description(str(path))
    except Exception as e:
        raise FmuError(f"{path} is not a readable FMU: {e}") from None


def check_runnable(path: str | Path, model_description: ModelDescription) -> list[str]:
    """Why this process cannot co-simulate the FMU (empty: it can)."""
    from fmpy import platform, supported_platforms
    problems = []
    if model_description.coSimulation is None:
        problems.append(f"{path} has no co-simulation interface (it is model exchange only); "
                        "export it from its tool as a co-simulation FMU")
    if model_description.fmiVersion not in ("2.0",) and not model_description.fmiVersion.startswith("3."):
        problems.append(f"{path} is FMI {model_description.fmiVersion}: only FMI 2.0 and 3.0 are supported")
    try:
        platforms = supported_platforms(str(path))
    except Exception:
        platforms = []
    if platform not in platforms:
        problems.append(f"{path} has no binary for this platform ({platform}); it has: "
                        f"{', '.join(p for p in platforms if p != 'c-code') or 'none'}")
    return problems
