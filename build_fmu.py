"""Build halfcar.fmu and fullcar.fmu (FMI 2.0 co-simulation) from fmu_src/ with PythonFMU and validate them;
and next to halfcar.fmu the split half car's systems halfcar_split.ssp and semi_active.ssp (C FMUs, gcc).

    python build_fmu.py [--dest halfcar.fmu] [--fullcar-dest fullcar.fmu]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fmu_src.split.build import BuildError, build_systems

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "fmu_src"
# slave module -> the project files it needs (module names differ: PythonFMU#228)
HALFCAR = (SOURCE / "halfcar.py", [SOURCE / "halfcar_dynamics.py", SOURCE / "requirements.txt"])
FULLCAR = (SOURCE / "fullcar.py", [SOURCE / "fullcar_dynamics.py", SOURCE / "requirements.txt"])


def build(dest: Path) -> Path:
    """Build the half car's FMU into dest, validate it with fmpy, return its path."""
    return build_python_fmu(*HALFCAR, dest)


def build_fullcar(dest: Path) -> Path:
    """Build the full car's FMU into dest, validate it with fmpy, return its path."""
    return build_python_fmu(*FULLCAR, dest)


def build_python_fmu(slave: Path, project_files: list[Path], dest: Path) -> Path:
    """Build the PythonFMU slave into dest, validate it with fmpy, return its path."""
    try:
        from pythonfmu import FmuBuilder  # type: ignore[import-untyped]
    except ImportError:
        raise BuildError(
            "pythonfmu is not installed in this Python "
            f"({sys.executable}); install the project first: pip install -e ."
        ) from None
    try:
        from fmpy.validation import validate_fmu
    except ImportError:
        raise BuildError("fmpy is not installed, so the FMU cannot be validated: pip install -e .") from None
    if not FmuBuilder.has_binary():
        raise BuildError("pythonfmu ships no FMU binary for this platform")
    missing = [str(p) for p in [slave, *project_files] if not p.is_file()]
    if missing:
        raise BuildError(f"FMU source files are missing: {', '.join(missing)}")

    dest.parent.mkdir(parents=True, exist_ok=True)
    partial = dest.with_name(dest.name + ".partial.fmu")
    try:
        FmuBuilder.build_FMU(slave, dest=partial, project_files=project_files)
        problems = validate_fmu(str(partial))
        if problems:
            raise BuildError("the built FMU failed fmpy's validation:\n  " + "\n  ".join(problems))
        partial.replace(dest)  # a failed build never leaves a broken FMU behind
    finally:
        partial.unlink(missing_ok=True)
    return dest


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dest", type=Path, default=HERE / "halfcar.fmu", help="where to write the half car's FMU")
    parser.add_argument("--fullcar-dest", type=Path, default=HERE / "fullcar.fmu",
                        help="where to write the full car's FMU")
    args = parser.parse_args(argv)
    for builder, dest in ((build, args.dest), (build_fullcar, args.fullcar_dest)):
        try:
            path = builder(dest)
        except BuildError as e:
            print(f"build_fmu: error: {e}", file=sys.stderr)
            return 1
        print(f"built and validated {path}")
    try:
        systems = build_systems(args.dest.parent)
    except BuildError as e:
        print(f"build_fmu: error: {e}", file=sys.stderr)
        return 1
    for path in systems:
        print(f"built and validated {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
