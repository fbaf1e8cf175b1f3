"""The semi-active half car's Pareto front beside the passive one, on the same budget.

    python build_fmu.py
    python examples/semi_active_vs_passive.py [--generations 60] [--pop-size 120] [--seed 1] [--workers 2]
                                               [--out DIR] [--results docs/results] [--passive-dampers LOW HIGH]

Runs NSGA-II twice through the public API with the same population, generations and seed (the
same number of simulations): (a) the paper's passive study (examples/paper.toml: springs,
dampers, tyres) on halfcar.fmu, (b) the semi-active study (examples/semi_active.toml: springs
and skyhook/groundhook gains, tyres fixed) on semi_active.ssp, both minimising J1..J4. The run
directories go to DIR/passive and DIR/semi_active (DIR: a new temporary folder unless --out);
a run directory that already holds a finished run is read again instead of re-run.

Then it compares the two results (each run's best pop_size designs of all its evaluations)
and prints, and writes to RESULTS/semi_active.md and RESULTS/semi_active.png:
each front's per-objective minimum and the semi-active's change; the hypervolume of both in one
normalisation (each objective scaled between the best and the worst value over both fronts'
designs, reference point 1.1 in every objective, moocore.hypervolume); the fraction of each
front dominated by the other; and, for the passive front's trade-off design (the report's
pick E: smallest ||Jbar||_2, Jbar normalised over the passive front), the best semi-active
design that dominates it (smallest sum of J_i / J_i(E)) or, if none dominates it, the nearest
in the common normalisation.

--passive-dampers 300 4000 gives the passive dampers the semi-active damper's range (the paper
bounds them to [500, 2000]): it separates what the controller gains from what the wider range does.
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import moocore  # noqa: E402
import numpy as np  # noqa: E402

from cosim_opt import Evaluator, Settings, Study, load_study  # noqa: E402
from cosim_opt.campaigns.optimisation import resume, start  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DATE = "2026-12-16"
OBJECTIVES = ("J1", "J2", "J3", "J4")
UNITS = ("m/s²", "m/s²", "m", "m")


@dataclass(frozen=True)
class Case:
    """One side of the comparison: its study, model and run directory's name."""

    name: str
    label: str
    study: Path
    model: Path


CASES = (Case("passive", "passive (springs, dampers, tyres)", ROOT / "examples" / "paper.toml", ROOT / "halfcar.fmu"),
         Case("semi_active", "semi-active (springs, controller gains)", ROOT / "examples" / "semi_active.toml",
              ROOT / "semi_active.ssp"))


@dataclass(frozen=True)
class Run:
    """A finished run's result: designs X, objectives F, its reference design, wall time."""

    case: Case
    run_dir: Path
    names: list[str]
    X: np.ndarray
    F: np.ndarray
    reference_x: np.ndarray
    reference_f: np.ndarray
    wall_s: float | None  # of start(); None when a finished run was read again
    optimisation_s: float  # the run's own record (history.csv)
    generations: int
    simulations: int
    hypervolumes: list[float]  # the run's own per-generation hypervolume (history.csv)


def with_dampers(study: Study, low: float, high: float) -> Study:
    """The passive study with both dampers (bf, br) bounded to [low, high]."""
    variables = tuple(dataclasses.replace(d, low=low, high=high) if d.parameter in ("bf", "br") else d
                      for d in study.design_variables)
    return dataclasses.replace(study, design_variables=variables)


def run_case(case: Case, study: Study, settings: Settings, out: Path, workers: int) -> Run:
    """Run the study (or read its finished run again) and evaluate its reference design."""
    run_dir = out / case.name
    t0 = time.perf_counter()
    if (run_dir / "pareto.csv").exists():
        outcome = resume(run_dir, fmu=case.model, study=study)  # finished: rewrites the outputs only
    else:
        outcome = start(study, case.model, settings, run_dir, workers=workers)
    wall_s = time.perf_counter() - t0 if outcome.result.simulated else None
    history = outcome.result.history
    with Evaluator.open(study, case.model) as problem:
        reference_x = problem.reference_design
        reference_f = problem.evaluate(reference_x).f
    front = outcome.result.front
    return Run(case, outcome.run_dir, [d.parameter for d in study.design_variables],
               np.array([e.x for e in front]), np.array([e.f for e in front]), reference_x, reference_f,
               wall_s, history[-1].seconds if history else 0.0, len(history), history[-1].evaluations if history else 0,
               [g.hypervolume for g in history])


def dominates(a: np.ndarray, b: np.ndarray) -> bool:
    """Pareto dominance, minimising: no worse in every objective, better in one."""
    return bool(np.all(a <= b) and np.any(a < b))


def dominated_fraction(F: np.ndarray, by: np.ndarray) -> float:
    """The fraction of F's designs dominated by at least one of `by`'s."""
    return float(np.mean([any(dominates(b, f) for b in by) for f in F]))


def trade_off_index(F: np.ndarray) -> int:
    """The report's pick E: smallest ||Jbar||_2, Jbar = (J - min) / (max - min) over the front."""
    span = F.max(axis=0) - F.min(axis=0)
    Jbar = (F - F.min(axis=0)) / np.where(span > 0, span, 1.0)
    return int(np.argmin(np.linalg.norm(Jbar, axis=1)))


@dataclass(frozen=True)
class Comparison:
    minima: tuple[np.ndarray, np.ndarray]
    hypervolumes: tuple[float, float]
    passive_dominated: float  # by the semi-active front
    semi_dominated: float  # by the passive front
    trade_off: int  # index in the passive front
    match: int  # index in the semi-active front
    match_dominates: bool
    n_dominating: int


def compare(passive: np.ndarray, semi: np.ndarray) -> Comparison:
    union = np.vstack([passive, semi])
    ideal, nadir = union.min(axis=0), union.max(axis=0)

    def scaled(F: np.ndarray) -> np.ndarray:
        return (F - ideal) / (nadir - ideal)

    reference = np.full(passive.shape[1], 1.1)
    e = trade_off_index(passive)
    dominating = [i for i, f in enumerate(semi) if dominates(f, passive[e])]
    if dominating:
        match = min(dominating, key=lambda i: float(np.sum(semi[i] / passive[e])))
    else:
        match = int(np.argmin(np.linalg.norm(scaled(semi) - scaled(passive[e:e + 1]), axis=1)))
    return Comparison((passive.min(axis=0), semi.min(axis=0)),
                      (float(moocore.hypervolume(scaled(passive), ref=reference)),
                       float(moocore.hypervolume(scaled(semi), ref=reference))),
                      dominated_fraction(passive, semi), dominated_fraction(semi, passive),
                      e, match, bool(dominating), len(dominating))


def change(new: float, old: float) -> str:
    return f"{100.0 * (new - old) / old:+.1f} %"


def markdown(passive: Run, semi: Run, c: Comparison, settings: Settings, workers: int) -> str:
    budget = settings.pop_size * (settings.generations or 0)
    lines = [f"Budget: NSGA-II, population {settings.pop_size}, {settings.generations} generations, "
             f"seed {settings.seed} ({budget:,} designs each), {workers} worker processes; measured {DATE}.", "",
             "| | passive | semi-active | change |", "|---|---|---|---|"]
    for k, (name, unit) in enumerate(zip(OBJECTIVES, UNITS)):
        p, s = c.minima[0][k], c.minima[1][k]
        lines.append(f"| best {name} [{unit}] | {p:.4g} | {s:.4g} | {change(s, p)} |")
    lines.append(f"| hypervolume (common normalisation, ref. 1.1) | {c.hypervolumes[0]:.4f} | "
                 f"{c.hypervolumes[1]:.4f} | {change(c.hypervolumes[1], c.hypervolumes[0])} |")
    lines.append(f"| designs in the front | {len(passive.F)} | {len(semi.F)} | |")
    lines.append(f"| of its front dominated by the other's | {100 * c.passive_dominated:.0f} % | "
                 f"{100 * c.semi_dominated:.0f} % | |")
    lines.append(f"| optimisation time | {passive.optimisation_s:.0f} s | {semi.optimisation_s:.0f} s | |")
    lines += ["", f"The passive trade-off design E (smallest ‖J̄‖₂ over the passive front) and "
              + (f"the best of the {c.n_dominating} semi-active designs that dominate it (smallest Σ J_i / J_i(E)):"
                 if c.match_dominates else
                 "the nearest semi-active design (none dominates it; distance in the common normalisation):"),
              "", "| design | " + " | ".join(f"{n} [{u}]" for n, u in zip(OBJECTIVES, UNITS)) + " | variables |",
              "|---|" + "---|" * (len(OBJECTIVES) + 1)]
    e, m = passive.F[c.trade_off], semi.F[c.match]
    for label, run, f, x in (("passive E", passive, e, passive.X[c.trade_off]),
                             ("semi-active", semi, m, semi.X[c.match])):
        variables = ", ".join(f"{n} {v:.0f}" for n, v in zip(run.names, x))
        lines.append(f"| {label} | " + " | ".join(f"{v:.4g}" for v in f) + f" | {variables} |")
    lines.append("| change | " + " | ".join(change(a, b) for a, b in zip(m, e)) + " | |")
    for label, run in (("passive reference", passive), ("semi-active reference", semi)):
        variables = ", ".join(f"{n} {v:.0f}" for n, v in zip(run.names, run.reference_x))
        lines.append(f"| {label} | " + " | ".join(f"{v:.4g}" for v in run.reference_f) + f" | {variables} |")
    return "\n".join(lines) + "\n"


def figure(path: Path, passive: Run, semi: Run, c: Comparison, settings: Settings) -> None:
    fig, axes = plt.subplots(2, 3, figsize=(15, 9.5))
    for ax, (i, j) in zip(axes.flat, itertools.combinations(range(len(OBJECTIVES)), 2)):
        for run, colour in ((passive, "tab:blue"), (semi, "tab:orange")):
            ax.scatter(run.F[:, i], run.F[:, j], s=14, alpha=0.7, color=colour, label=run.case.label)
            ax.scatter(*run.reference_f[[i, j]], marker="*", s=220, color=colour, edgecolor="black",
                       zorder=5, label=f"{run.case.label.split(' (')[0]} reference design")
        ax.scatter(*passive.F[c.trade_off, [i, j]], marker="D", s=70, facecolor="none", edgecolor="navy",
                   linewidth=2, zorder=6, label="passive trade-off E")
        ax.scatter(*semi.F[c.match, [i, j]], marker="D", s=70, facecolor="none", edgecolor="darkred",
                   linewidth=2, zorder=6, label="semi-active design matched to E")
        ax.set_xlabel(f"{OBJECTIVES[i]} [{UNITS[i]}]")
        ax.set_ylabel(f"{OBJECTIVES[j]} [{UNITS[j]}]")
        ax.grid(alpha=0.3)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False)
    budget = settings.pop_size * (settings.generations or 0)
    fig.suptitle(f"Half car, passive vs semi-active dampers: Pareto fronts (J1 J2 body accelerations, "
                 f"J3 J4 suspension deflections)\nNSGA-II, population {settings.pop_size} x "
                 f"{settings.generations} generations = {budget:,} simulations each, seed {settings.seed}; {DATE}")
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--generations", type=int, default=60)
    parser.add_argument("--pop-size", type=int, default=120)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, help="folder for the two run directories (default: a new temporary one)")
    parser.add_argument("--results", type=Path, default=ROOT / "docs" / "results",
                        help="where semi_active.md and semi_active.png go")
    parser.add_argument("--passive-dampers", type=float, nargs=2, metavar=("LOW", "HIGH"),
                        help="bounds of the passive dampers bf, br (default: the paper's 500 2000)")
    args = parser.parse_args()
    settings = Settings(pop_size=args.pop_size, generations=args.generations, seed=args.seed)
    out = args.out or Path(tempfile.mkdtemp(prefix="semi_active_vs_passive_"))
    studies = [load_study(case.study) for case in CASES]
    if args.passive_dampers:
        studies[0] = with_dampers(studies[0], *args.passive_dampers)
    passive, semi = (run_case(case, study, settings, out, args.workers) for case, study in zip(CASES, studies))
    for run in (passive, semi):
        last = {g: run.hypervolumes[g - 1] for g in (run.generations - 10, run.generations - 5, run.generations)
                if g >= 1}
        print(f"{run.case.name}: {run.run_dir}, {run.generations} generations, {run.simulations} designs, "
              f"optimisation {run.optimisation_s:.0f} s, wall {'-' if run.wall_s is None else f'{run.wall_s:.0f}'} s; its own hypervolume by generation: "
              + ", ".join(f"{g}: {hv:.4f}" for g, hv in last.items()))
    comparison = compare(passive.F, semi.F)
    text = markdown(passive, semi, comparison, settings, args.workers)
    print(text)
    args.results.mkdir(parents=True, exist_ok=True)
    (args.results / "semi_active.md").write_text(text, encoding="utf-8")
    figure(args.results / "semi_active.png", passive, semi, comparison, settings)
    print(f"wrote {args.results / 'semi_active.md'} and {args.results / 'semi_active.png'}")


if __name__ == "__main__":
    main()
