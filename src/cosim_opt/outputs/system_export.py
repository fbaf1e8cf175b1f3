"""A chosen design of a system run, as the system itself: a copy of the run's SSP archive
(every member byte for byte) plus an SSV of the design's values, `resources/<study>_<label>.ssv`,
which the SSD binds at the system level; any SSP tool (FMPy, OMSimulator, cosim-opt's own
`--system`) then simulates the design with no parameter given.

Which value wins, by SSP 1.0's ParameterBindings rules: "bindings at a higher hierarchy level
take precedence over lower levels, i.e. bindings at a system level take precedence over
bindings at a sub-system or component level", and at one level a binding later in the element
order takes priority over those before it. The design's binding is therefore appended as the
system's last: its values win over every binding the archive had, the components' and the
system's. cosim-opt's reader (fmi/system.py) applies bindings in this same order.
"""
from __future__ import annotations

import re
import zipfile
from pathlib import Path, PurePosixPath
from typing import Any
from urllib.parse import urlparse

from cosim_opt.errors import CosimOptError
from cosim_opt.files import atomic_path, sha256_of
from cosim_opt.fmi.system import is_system
from cosim_opt.fmi.system_files import SSD_NAME
from cosim_opt.outputs.export import Value, check_destination, ssv_text

SSD_NAMESPACE = "http://ssp-standard.org/SSP1/SystemStructureDescription"
Member = tuple[zipfile.ZipInfo, bytes]


def check_kind(out: Path, model: str | None) -> None:
    """An .ssp needs a system run; an fmucontainer description (.csv) names one FMU."""
    system = model is not None and is_system(model)
    if out.suffix.lower() == ".ssp" and not system:
        raise CosimOptError(f"--out {out}: an .ssp export needs a system run (--system), and this run simulated "
                            f"one FMU ({Path(model or '?').name}); export its design as a parameter set: "
                            f"--out {out.with_suffix('.ssv').name}")
    if out.suffix.lower() == ".csv" and system:
        raise CosimOptError(f"--out {out}: an fmucontainer description holds one FMU, and this run simulated the "
                            f"system {Path(model or '?').name}; export the system with the design bound: "
                            f"--out {out.with_suffix('.ssp').name}")


def write_system(out: Path, model: str | None, model_sha256: str | None, study: str, label: str,
                 values: dict[str, Value]) -> str:
    """The run's system (the .ssp, or an .ssd packed with the files it names) written to
    `out` with the design bound; returns the SSV's member name. The system must be the
    file the run used (its recorded sha256)."""
    check_destination(out)
    path = Path(model or "")
    if model is None or not path.is_file():
        raise CosimOptError(f"the run's system {model or '(not recorded)'} is gone: put it back to export "
                            "the design as a system, or export it as a parameter set (--out e.ssv)")
    if out.resolve() == path.resolve():
        raise CosimOptError(f"--out {out} is the run's system itself, which the run needs as it is; write the "
                            f"design to another file (e.g. --out {out.stem}_design.ssp)")
    if model_sha256 is not None and sha256_of(path) != model_sha256:
        raise CosimOptError(f"{path} changed since the run (its sha256 differs from the recorded one): restore "
                            "the run's system, or export the design as a parameter set (--out e.ssv)")
    members = _archive_members(path) if path.suffix.lower() == ".ssp" else _ssd_members(path)
    names = {info.filename for info, _ in members}
    ssv = _free_name(f"resources/{re.sub(r'[^A-Za-z0-9_.-]+', '_', f'{study}_{label}')}.ssv", names)
    members = [(info, bind_system(data, ssv, path) if info.filename == SSD_NAME else data) for info, data in members]
    members.append((_new_member(ssv), ssv_text(f"{study} {label}", values).encode()))
    try:
        with atomic_path(out) as partial, zipfile.ZipFile(partial, "w") as archive:
            for info, data in members:
                archive.writestr(info, data)
    except OSError as e:
        raise CosimOptError(f"--out {out}: cannot write it: {e.strerror}; nothing was written") from None
    return ssv


def bind_system(ssd: bytes, source: str, path: Path) -> bytes:
    """The SSD with `<ssd:ParameterBinding source=.../>` last in its system's ParameterBindings
    (made, where there are none, at the place the schema gives them: after the system's
    Connectors and ElementGeometry); everything else, prefixes and comments too, as it was."""
    from lxml import etree  # type: ignore[import-untyped]  # fmpy's XML library, without stubs

    root = _parsed(ssd, f"{path}: its {SSD_NAME}")
    system = root.find(f"{{{SSD_NAMESPACE}}}System")
    if system is None:
        raise CosimOptError(f"{path}: its {SSD_NAME} has no ssd:System")
    bindings = system.find(f"{{{SSD_NAMESPACE}}}ParameterBindings")
    if bindings is None:
        before = [i for i, child in enumerate(system)
                  if child.tag in (f"{{{SSD_NAMESPACE}}}Connectors", f"{{{SSD_NAMESPACE}}}ElementGeometry")]
        index = before[-1] + 1 if before else 0
        bindings = etree.SubElement(system, f"{{{SSD_NAMESPACE}}}ParameterBindings")  # the ssd prefix in use
        system.insert(index, bindings)
        bindings.tail = system[index - 1].tail if index else system.text  # the indentation of what follows
    etree.SubElement(bindings, f"{{{SSD_NAMESPACE}}}ParameterBinding", source=source)
    return bytes(etree.tostring(root.getroottree(), xml_declaration=True, encoding="UTF-8"))


def _archive_members(path: Path) -> list[Member]:
    try:
        with zipfile.ZipFile(path) as archive:
            members = [(info, archive.read(info)) for info in archive.infolist()]
    except (zipfile.BadZipFile, OSError) as e:
        raise CosimOptError(f"{path} is not a readable SSP archive (a zip file): {e}") from None
    if SSD_NAME not in {info.filename for info, _ in members}:
        raise CosimOptError(f"{path} is no SSP archive: it has no {SSD_NAME} at its root")
    return members


def _ssd_members(path: Path) -> list[Member]:
    """An .ssd beside its files, as the members of an archive: the SSD and every file it names
    by a relative `source` (FMUs, parameter sets, mappings; a source resolved against its
    component lies inside that component's FMU)."""
    ssd = path.read_bytes()
    root = _parsed(ssd, str(path))
    members: dict[str, Member] = {SSD_NAME: (_new_member(SSD_NAME), ssd)}
    for element in root.iter():
        source = element.get("source") if isinstance(element.tag, str) else None
        if source is None or element.get("sourceBase") == "component" or source in members:
            continue
        relative = PurePosixPath(source)
        if urlparse(source).scheme or relative.is_absolute() or ".." in relative.parts:
            raise CosimOptError(f"{path}: source {source!r} is no path inside the SSD's folder, so it cannot go "
                                "into an .ssp archive; give it as a path relative to the SSD")
        file = path.parent / relative
        if not file.is_file():
            raise CosimOptError(f"{path}: source {source!r} is not in the SSD's folder ({file} is missing)")
        members[source] = (_new_member(source), file.read_bytes())
    return list(members.values())


def _parsed(data: bytes, what: str) -> Any:
    """The XML's root element (lxml: it keeps the document's prefixes and comments)."""
    from lxml import etree

    try:
        return etree.fromstring(data, etree.XMLParser(resolve_entities=False, no_network=True))
    except etree.XMLSyntaxError as e:
        raise CosimOptError(f"{what} is not XML: {e}") from None


def _new_member(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=(2019, 3, 5, 0, 0, 0))  # fixed: the same export, the same bytes
    info.compress_type = zipfile.ZIP_DEFLATED
    return info


def _free_name(name: str, taken: set[str]) -> str:
    """`name`, or `name` with _2, _3, ... before its suffix if the archive holds it already."""
    stem, suffix = name.rsplit(".", 1)
    number = 1
    while name in taken:
        number += 1
        name = f"{stem}_{number}.{suffix}"
    return name
