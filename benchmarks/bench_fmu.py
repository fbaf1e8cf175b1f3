"""halfcar.fmu against the do-nothing floor: one 4.5 s paper simulation, 0.01 s steps, via fmpy.

    python benchmarks/bench_fmu.py [--repeats 40]

Two loops, each run over both FMUs, all four interleaved in one process:
  - fmpy's public API (FMU2Slave.setReal / doStep / getReal, instance reused and reset);
  - cosim_opt's Evaluator (the compiled loop, master.c: FMI calls by address, inputs set only
    when they change).
The floor is the same loop over a do-nothing FMU of the same interface.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from common import build_floor_fmu, build_fmu, interleaved_medians

from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study import paper_study


def fmpy_api_loop(evaluator: Evaluator):
    """The textbook fmpy loop over the evaluator's already-opened instance."""
    fmu = evaluator.runner.instance
    runner = evaluator.runner
    inputs, _ = evaluator.road_inputs(evaluator.parameters(None))
    in_vr = runner.references(inputs)
    rows = list(zip(*[v.tolist() for v in inputs.values()]))
    out_vr = runner.references(evaluator.objective_outputs)
    t = evaluator.grid.times.tolist()

    def run():
        fmu.reset()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal(in_vr, rows[0])
        fmu.exitInitializationMode()
        samples = [fmu.getReal(out_vr)]
        for k in range(len(t) - 1):
            fmu.setReal(in_vr, rows[k])
            fmu.doStep(t[k], 0.01)
            samples.append(fmu.getReal(out_vr))
        return samples

    return run


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=40)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        halfcar = build_fmu.build(Path(tmp) / "halfcar.fmu")
        floor = build_floor_fmu(Path(tmp) / "floor.fmu")
        study = paper_study()
        with Evaluator.open(study, halfcar) as model, Evaluator.open(study, floor) as nothing:
            m = interleaved_medians({
                "api/halfcar": fmpy_api_loop(model), "api/floor": fmpy_api_loop(nothing),
                "lean/halfcar": lambda: model.objectives(None), "lean/floor": lambda: nothing.objectives(None),
            }, args.repeats)
    print(f"one paper simulation (450 steps of 0.01 s), median of {args.repeats}:")
    for loop, name in (("api", "fmpy public API loop"), ("lean", "cosim-opt evaluator loop")):
        ratio = m[f"{loop}/halfcar"] / m[f"{loop}/floor"]
        print(f"  {name:<26} halfcar {m[f'{loop}/halfcar'] * 1e3:6.2f} ms   "
              f"floor {m[f'{loop}/floor'] * 1e3:6.2f} ms   ratio {ratio:4.2f}x")
    per_step = (m["lean/halfcar"] - m["lean/floor"]) / 450 * 1e6
    print(f"  the model's own cost: about {per_step:.1f} us per communication step")


if __name__ == "__main__":
    main()
