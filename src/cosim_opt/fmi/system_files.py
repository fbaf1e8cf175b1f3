"""A system's files: an .ssp archive unpacked (refusing members that would land outside its
folder), a bare .ssd packed in memory with its parameter files for fmpy's reader, and each
component's FMU found inside the archive (or the .ssd's folder) and nowhere else: a source
that leaves it (`../x.fmu`, an absolute path, a URI) is refused before anything is opened,
so that no native code from elsewhere is loaded and a run's record covers what it ran."""
from __future__ import annotations

import io
import posixpath
import tempfile
import zipfile
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from cosim_opt.errors import FmuError, SystemDescriptionError
from cosim_opt.fmi.model import unsafe_members
from cosim_opt.fmi.scratch import process_folder

SSD_NAME = "SystemStructure.ssd"


def ssd_archive(path: Path) -> Any:
    """What fmpy's read_ssd opens: the .ssp itself, or an in-memory archive of a bare .ssd
    with the parameter files beside it (bindings name them relative to the SSD)."""
    if path.suffix.lower() == ".ssp":
        return str(path)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        z.write(path, SSD_NAME)
        for extra in path.parent.rglob("*"):
            if extra.suffix.lower() in (".ssv", ".ssm") and extra.is_file():
                z.write(extra, extra.relative_to(path.parent).as_posix())
    buffer.seek(0)
    return buffer


def unpack_ssp(path: Path, workdir: Path | None) -> Path:
    """Extract an .ssp archive (refusing members that would land outside its folder)."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            unsafe = unsafe_members(names)
            if unsafe:
                raise FmuError(f"{path} holds paths that escape its folder, refused: {', '.join(unsafe[:5])}")
            if SSD_NAME not in names:
                raise FmuError(f"{path} is no SSP archive: it has no {SSD_NAME} at its root")
            folder = Path(tempfile.mkdtemp(prefix=f"{path.stem}-", dir=workdir or process_folder()))
            archive.extractall(folder)
    except (zipfile.BadZipFile, OSError) as e:
        raise FmuError(f"{path} is not a readable SSP archive (a zip file): {e}") from None
    return folder


def component_source(element: Any, root: Path, path: Path) -> Path:
    """The file of a component's FMU: a relative path inside the archive (or the .ssd's
    folder); anything that leaves it is refused before it is opened."""
    where = "archive" if path.suffix.lower() == ".ssp" else f"folder of {path.name}"
    source = element.source or ""
    if not source:
        raise SystemDescriptionError([f"{path.name}: component {element.name} names no FMU (its source is empty)"])
    inside = posixpath.normpath(source.replace("\\", "/"))
    if urlparse(source).scheme or inside.startswith(("/", "../")) or inside == ".." or unsafe_members([inside]):
        raise SystemDescriptionError([
            f"{path.name}: component {element.name}'s source {source!r} lies outside the {where}: every FMU of "
            f"a system must be in it (a relative path such as resources/{posixpath.basename(inside)}), "
            "so that no code from elsewhere is loaded and the run records what it ran; put the FMU into the "
            f"{where} and name it there"])
    file = root / inside
    if not file.is_file():
        raise SystemDescriptionError([f"{path.name}: component {element.name}'s FMU {source!r} is not in the {where}"])
    return file
