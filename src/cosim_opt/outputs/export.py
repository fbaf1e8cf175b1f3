"""A chosen design leaves as a standard file: an SSP 1.0 parameter set (SSV), which FMPy,
OMSimulator and libcosim read; a study's [fixed_parameters] table; or a description for
fmu-manipulation-toolbox's `fmucontainer`, which builds an FMU that carries the design as
its start values."""
from __future__ import annotations

import csv
from pathlib import Path
from xml.sax.saxutils import quoteattr

from cosim_opt.errors import CosimOptError
from cosim_opt.files import write_atomic
from cosim_opt.problem.study import Study

SSV_NAMESPACE = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


def chosen_design(run_dir: Path, study: Study, design: str) -> tuple[str, dict[str, float]]:
    """(label, design variable -> value) of a pick letter ("E") or a pareto.csv row number."""
    path = run_dir / "pareto.csv"
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise CosimOptError(f"cannot read {path}: {e.strerror}; rebuild it with cosim-opt report {run_dir}") from None
    if design.isdigit():
        index = int(design)
        if index >= len(rows):
            raise CosimOptError(f"--design {design}: pareto.csv has rows 0..{len(rows) - 1}")
        label = rows[index]["label"] or f"row{index}"
    else:
        matches = [i for i, r in enumerate(rows) if design.upper() in r["label"].split(";")]
        letters = sorted({x for r in rows for x in r["label"].split(";") if x})
        if not matches:
            raise CosimOptError(f"--design {design}: no such pick; the run's picks are {', '.join(letters)}, "
                                f"or give a row number of pareto.csv (0..{len(rows) - 1})")
        index, label = matches[0], design.upper()
    row = rows[index]
    return label, {d.parameter: float(row[d.parameter]) for d in study.design_variables}


def parameter_values(study: Study, design: dict[str, float]) -> dict[str, float]:
    """Everything the design sets in the FMU: the study's fixed parameters, then its variables."""
    return {**study.fixed_parameters, **design}


def ssv_text(name: str, values: dict[str, float]) -> str:
    """An SSP 1.0 ParameterSet (SystemStructureParameterValues) of Real parameters."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssv:ParameterSet xmlns:ssv="{SSV_NAMESPACE}" version="1.0" name={quoteattr(name)}>',
             "  <ssv:Parameters>"]
    for parameter, value in values.items():
        lines.append(f"    <ssv:Parameter name={quoteattr(parameter)}><ssv:Real value=\"{value!r}\"/></ssv:Parameter>")
    lines += ["  </ssv:Parameters>", "</ssv:ParameterSet>", ""]
    return "\n".join(lines)


def toml_text(name: str, values: dict[str, float]) -> str:
    import tomli_w
    return f"# design {name}, as a study's fixed parameters\n" + tomli_w.dumps({"fixed_parameters": values})


def container_text(fmu_name: str, values: dict[str, float]) -> str:
    """An fmucontainer CSV: the FMU, and a START rule for each value."""
    rows = ["rule;from_fmu;from_port;to_fmu;to_port", f"FMU;{fmu_name};;;"]
    rows += [f"START;{fmu_name};{name};{value!r};" for name, value in values.items()]
    return "\n".join(rows) + "\n"


def write_design(path: Path, name: str, values: dict[str, float], fmu_name: str) -> None:
    if path.suffix == ".ssv":
        write_atomic(path, ssv_text(name, values))
    elif path.suffix == ".toml":
        write_atomic(path, toml_text(name, values))
    elif path.suffix == ".csv":
        write_atomic(path, container_text(fmu_name, values))
    else:
        raise CosimOptError(f"--out {path}: give a .ssv (an SSP parameter set), a .toml (a study's "
                            "fixed parameters) or a .csv (an fmucontainer description) file")

