"""A chosen design leaves as a standard file: an SSP 1.0 parameter set (SSV), which FMPy,
OMSimulator and libcosim read; a study's [fixed_parameters] table; or a description for
fmu-manipulation-toolbox's `fmucontainer`, which builds an FMU that carries the design as
its start values. A system run's design can also leave as its system (outputs/system_export.py)."""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Callable
from xml.sax.saxutils import quoteattr

from cosim_opt.errors import CosimOptError
from cosim_opt.files import write_atomic
from cosim_opt.problem.study import Study

SSV_NAMESPACE = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


def chosen_design(run_dir: Path, study: Study, design: str) -> tuple[str, dict[str, float]]:
    """(label, design variable -> value) of a pick letter ("E") or a pareto.csv row number."""
    design = design.strip()
    path = run_dir / "pareto.csv"
    rows = pareto_rows(path, study, f"cosim-opt report {run_dir}")
    span = f"0..{len(rows) - 1}"
    if not design:
        raise CosimOptError(f"--design is empty: give a pick letter ({', '.join(picks_of(rows))}) "
                            f"or a row number of pareto.csv ({span})")
    if design.isdigit():
        index = int(design)
        if index >= len(rows):
            raise CosimOptError(f"--design {design}: pareto.csv has rows {span}")
        label = rows[index]["label"] or f"row{index}"
    else:
        matches = [i for i, r in enumerate(rows) if design.upper() in r["label"].split(";")]
        if not matches:
            raise CosimOptError(f"--design {design}: no such pick; the run's picks are {', '.join(picks_of(rows))}, "
                                f"or give a row number of pareto.csv ({span})")
        index, label = matches[0], design.upper()
    return label, {d.parameter: float(rows[index][d.parameter]) for d in study.design_variables}


def picks_of(rows: list[dict[str, str]]) -> list[str]:
    """The pick letters of pareto.csv's rows (a row may carry several: "C;E")."""
    return sorted({x for r in rows for x in r["label"].split(";") if x})


def pareto_rows(path: Path, study: Study, rebuild: str) -> list[dict[str, str]]:
    """pareto.csv's rows, refused with one message naming the file and its damage (a missing
    column, a cell that is not a finite number, a truncated row) and how to rebuild it."""
    def damaged(what: str) -> CosimOptError:
        return CosimOptError(f"{path} is damaged: {what}; rebuild it with {rebuild}")

    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            columns = reader.fieldnames or []
            rows = list(reader)
    except OSError as e:
        raise CosimOptError(f"cannot read {path}: {e.strerror}; rebuild it with {rebuild}") from None
    except (csv.Error, UnicodeDecodeError) as e:
        raise damaged(f"not a CSV file ({e})") from None
    missing = [c for c in ["label", *(d.parameter for d in study.design_variables)] if c not in columns]
    if missing:
        raise damaged(f"it has no column {', '.join(missing)}")
    if not rows:
        raise damaged("it holds no design")
    for number, row in enumerate(rows):
        cells = sum(v is not None for k, v in row.items() if k is not None) + len(row.get(None) or [])
        if cells != len(columns):  # DictReader leaves missing cells None and keeps extra ones under None
            raise damaged(f"row {number} (line {number + 2}) has {cells} cells, its header {len(columns)} (truncated?)")
        for d in study.design_variables:
            try:
                value = float(row[d.parameter])
            except ValueError:
                value = float("nan")
            if not math.isfinite(value):
                raise damaged(f"row {number} (line {number + 2}), column {d.parameter}: {row[d.parameter]!r} is not "
                              "a finite number")
    return rows


Value = float | int | bool  # a parameter's value as its file writes it


def parameter_values(study: Study, design: dict[str, float]) -> dict[str, Value]:
    """Everything the design sets in the FMU: the study's fixed parameters, then its variables
    (an integer or enumeration one as an int, a boolean one as a bool)."""
    types = {d.parameter: d.type for d in study.design_variables}
    typed: dict[str, Value] = {**study.fixed_parameters}
    for parameter, value in design.items():
        kind = types.get(parameter, "real")
        typed[parameter] = float(value) if kind == "real" else bool(value) if kind == "boolean" else int(value)
    return typed


def _ssv_value(value: Value) -> str:
    """An SSV value element: ssv:Boolean, ssv:Integer (an enumeration's too: SSV's ssv:Enumeration
    names the item, which only the FMU knows) or ssv:Real."""
    if isinstance(value, bool):
        return f'<ssv:Boolean value="{str(value).lower()}"/>'
    if isinstance(value, int):
        return f'<ssv:Integer value="{value}"/>'
    return f'<ssv:Real value="{value!r}"/>'


def ssv_text(name: str, values: dict[str, Value]) -> str:
    """An SSP 1.0 ParameterSet (SystemStructureParameterValues)."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssv:ParameterSet xmlns:ssv="{SSV_NAMESPACE}" version="1.0" name={quoteattr(name)}>',
             "  <ssv:Parameters>"]
    for parameter, value in values.items():
        lines.append(f"    <ssv:Parameter name={quoteattr(parameter)}>{_ssv_value(value)}</ssv:Parameter>")
    lines += ["  </ssv:Parameters>", "</ssv:ParameterSet>", ""]
    return "\n".join(lines)


def toml_text(name: str, values: dict[str, Value]) -> str:
    """A study's [fixed_parameters] (numbers: a boolean as 0 or 1)."""
    import tomli_w
    numbers = {k: int(v) if isinstance(v, bool) else v for k, v in values.items()}
    return f"# design {name}, as a study's fixed parameters\n" + tomli_w.dumps({"fixed_parameters": numbers})


def container_text(fmu_name: str, values: dict[str, Value]) -> str:
    """An fmucontainer CSV: the FMU, and a START rule for each value (a boolean as 0 or 1)."""
    rows = ["rule;from_fmu;from_port;to_fmu;to_port", f"FMU;{fmu_name};;;"]
    rows += [f"START;{fmu_name};{name};{int(value) if isinstance(value, bool) else value!r};"
             for name, value in values.items()]
    return "\n".join(rows) + "\n"


WRITERS: dict[str, Callable[[str, dict[str, Value], str], str]] = {
    ".ssv": lambda name, values, fmu_name: ssv_text(name, values),
    ".toml": lambda name, values, fmu_name: toml_text(name, values),
    ".csv": lambda name, values, fmu_name: container_text(fmu_name, values),
}
# campaigns.store.DATABASE (a layer above, so named again here; a test holds them equal)
RUN_STORE = "run.sqlite"


def check_destination(path: Path) -> None:
    """An --out outside every run directory (whose files are the run's own), in a folder that exists."""
    run_dir = next((d for d in path.resolve().parents if (d / RUN_STORE).is_file()), None)
    if run_dir is not None:
        raise CosimOptError(f"--out {path}: {run_dir} is a run directory, whose files are the run's own; "
                            f"write the design outside it (e.g. --out {path.name})")
    if not path.parent.is_dir():
        raise CosimOptError(f"--out {path}: the folder {path.parent} does not exist; create it "
                            "or choose another --out")


def write_design(path: Path, name: str, values: dict[str, Value], fmu_name: str) -> None:
    """The design as the file its suffix names, never inside a run directory."""
    writer = WRITERS.get(path.suffix)
    if writer is None:
        raise CosimOptError(f"--out {path}: give a .ssv (an SSP parameter set), a .toml (a study's "
                            "fixed parameters), a .csv (an fmucontainer description) or, for a system run, "
                            "a .ssp (the system with the design bound) file")
    check_destination(path)
    try:
        write_atomic(path, writer(name, values, fmu_name))
    except OSError as e:
        raise CosimOptError(f"--out {path}: cannot write it: {e.strerror}; nothing was written") from None
