"""Command line: `cosim-opt run --fmu halfcar.fmu`. A thin shell over the library."""
from __future__ import annotations

import argparse
import sys

from .errors import CosimOptError, StudyError
from .evaluate import Evaluator
from .study import paper_study


def _run(args: argparse.Namespace) -> int:
    study = paper_study()
    with Evaluator(study, args.fmu) as evaluator:
        values = evaluator.objectives(None)
    print(f"Reference design of study '{study.name}' ({args.fmu}):")
    for objective, value in zip(study.objectives, values):
        print(f"  {objective.name} = {value:.6g} {objective.unit}  ({objective.metric} of {objective.output})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cosim-opt", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the study (for now: evaluate the reference design)")
    run.add_argument("--fmu", required=True, help="path to the vehicle FMU")
    run.set_defaults(func=_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except StudyError as e:
        print("cosim-opt: the study does not fit:\n  " + "\n  ".join(e.problems), file=sys.stderr)
        return 2
    except CosimOptError as e:
        print(f"cosim-opt: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
