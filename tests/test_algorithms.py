"""The optimisers: the surrogate finds a known front from few evaluations, never proposes a
design twice, resumes to the same proposals; a run's result is the hypervolume-best subset
of every evaluation (every genetic algorithm's resume: test_algorithm_seam.py)."""
from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.cli import main
from cosim_opt.optimisers.pareto import hypervolume_subset, non_dominated
from cosim_opt.optimisers.algorithms import restore
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import paper_study
from cosim_opt.optimisers.settings import SurrogateSettings
from cosim_opt.optimisers.surrogate import Surrogate
from processes import kill_when, rows

TRUE_DTLZ2_HV = 1.1 ** 4 - np.pi ** 2 / 32  # the dominated volume above the unit sphere's orthant, ref 1.1


def dtlz2(x: np.ndarray, m: int = 4) -> np.ndarray:
    """Deb's DTLZ2, written out: the front is the unit sphere's positive orthant, at x[m-1:] = 0.5."""
    g = float(np.sum((x[m - 1:] - 0.5) ** 2))
    angles = x[:m - 1] * np.pi / 2
    f = np.empty(m)
    for i in range(m):
        f[i] = (1 + g) * np.prod(np.cos(angles[:m - 1 - i])) * (np.sin(angles[m - 1 - i]) if i else 1.0)
    return f


def hypervolume(F: np.ndarray, ref: float = 1.1) -> float:
    from moocore import hypervolume as exact
    return float(exact(F, ref=np.full(F.shape[1], ref)))


def drive(surrogate: Surrogate, function, budget: int, check=None) -> list[Evaluation]:
    """Ask and tell until the budget is spent; `check(batch, told_so_far)` sees every batch."""
    told: list[Evaluation] = []
    while len(told) < budget:
        X = surrogate.ask(budget - len(told))
        assert 0 < len(X) <= budget - len(told)
        if check is not None:
            check(X, told)
        batch = [Evaluation(x, *function(x)) for x in X]
        surrogate.tell(batch)
        told += batch
    return told


def ok(f):
    return f, "ok", None, 0.0


@pytest.fixture(scope="module")
def dtlz2_run() -> tuple[Surrogate, list[Evaluation], list[np.ndarray]]:
    surrogate = Surrogate(np.zeros(5), np.ones(5), 4, 0, seed=3,
                          settings=SurrogateSettings(batch_size=8, initial_designs=24))
    batches: list[np.ndarray] = []
    told = drive(surrogate, lambda x: ok(dtlz2(x)), 120, check=lambda X, _: batches.append(X.copy()))
    return surrogate, told, batches


@pytest.mark.slow  # fits Gaussian processes round after round: seconds
def test_the_surrogate_finds_the_dtlz2_front_from_120_evaluations(dtlz2_run):
    _, told, _ = dtlz2_run
    F = np.array([e.f for e in told])
    # covering the front: hypervolume against the exact value (measured 0.79; seeds 1, 2: 0.76, 0.73)
    assert hypervolume(F) > 0.72 * TRUE_DTLZ2_HV
    # the last proposals lie near it (the unit sphere; measured median distance 0.06)
    assert np.median(np.linalg.norm(F[-48:], axis=1) - 1) < 0.1
    # as many random designs reach much less (measured 0.55)
    random = np.array([dtlz2(x) for x in np.random.default_rng(3).random((120, 5))])
    assert hypervolume(F) > hypervolume(random) + 0.15 * TRUE_DTLZ2_HV
    # the model's error on the last batch (median |simulated - predicted| / |simulated|) is known
    assert dtlz2_run[0].model_error is not None and dtlz2_run[0].model_error < 0.2


@pytest.mark.slow  # fits Gaussian processes round after round: seconds
def test_a_batch_never_holds_a_design_twice_nor_one_already_evaluated(dtlz2_run):
    _, told, batches = dtlz2_run
    seen = np.empty((0, 5))
    for X in batches:
        within = [np.linalg.norm(a - b) for a, b in itertools.combinations(X, 2)]
        assert min(within) >= 1e-3
        if len(seen):
            assert np.linalg.norm(X[:, None, :] - seen[None, :, :], axis=2).min() >= 1e-3
        seen = np.vstack([seen, X])
    assert len(seen) == len(told) == 120


@pytest.mark.slow  # fits Gaussian processes round after round: seconds
def test_failed_designs_teach_nothing_and_are_not_proposed_again():
    # a hole in the box: every design with x0 < 0.3 fails
    def function(x):
        if x[0] < 0.3:
            return np.full(4, np.nan), "failed", "fmi2Error in fmi2DoStep", 0.0
        return ok(dtlz2(x))

    surrogate = Surrogate(np.zeros(5), np.ones(5), 4, 0, seed=1,
                          settings=SurrogateSettings(batch_size=6, initial_designs=16))
    told = drive(surrogate, function, 46)
    failed = np.array([e.x for e in told if not e.ok])
    assert len(failed) > 0
    X = np.array([e.x for e in told])
    assert len(np.unique(X, axis=0)) == len(X)
    assert all(np.isfinite(e.f).all() for e in surrogate.population)


@pytest.mark.slow  # fits Gaussian processes round after round: seconds
def test_the_surrogate_respects_constraints_in_what_it_keeps():
    # DTLZ2 with the constraint f0 >= 0.5 (g = 0.5 - f0 <= 0)
    def function(x):
        f = dtlz2(x)
        return f, "ok", None, 0.0, "", np.array([0.5 - f[0]]), np.array([f[0]])

    surrogate = Surrogate(np.zeros(5), np.ones(5), 4, 1, seed=2,
                          settings=SurrogateSettings(batch_size=8, initial_designs=24))
    told = drive(surrogate, function, 64)
    kept = surrogate.population
    assert kept and all(e.f[0] >= 0.5 for e in kept)
    assert np.mean([e.feasible for e in told[24:]]) > np.mean([e.feasible for e in told[:24]])


@pytest.mark.slow  # fits Gaussian processes round after round: seconds
def test_a_surrogate_saved_between_rounds_proposes_what_the_uninterrupted_one_does():
    first = Surrogate(np.zeros(5), np.ones(5), 4, 0, seed=4, settings=SurrogateSettings(batch_size=8,
                                                                                          initial_designs=16))
    told = drive(first, lambda x: ok(dtlz2(x)), 40)
    resumed = restore(first.state(), paper_study())  # what the store keeps
    resumed.resumed(list(reversed(told)))  # from the store, in another order
    assert np.array_equal(resumed.ask(), first.ask())


def test_the_hypervolume_subset_is_the_greedy_one_and_keeps_every_objectives_best():
    rng = np.random.default_rng(7)
    P = rng.random((400, 3))
    F = P / np.linalg.norm(P, axis=1, keepdims=True)  # all non-dominated
    chosen = hypervolume_subset(F, 12)
    assert len(chosen) == 12 and set(np.argmin(F, axis=0)) <= set(chosen)
    # plain greedy, written here: the extremes, then each step the largest hypervolume
    Z = (F - F.min(axis=0)) / (F.max(axis=0) - F.min(axis=0))
    greedy = list(dict.fromkeys(np.argmin(F, axis=0).tolist()))
    while len(greedy) < 12:
        gains = [hypervolume(Z[greedy + [i]]) if i not in greedy else -1 for i in range(len(Z))]
        greedy.append(int(np.argmax(gains)))
    assert sorted(greedy) == chosen.tolist()
    assert hypervolume(Z[chosen]) > max(hypervolume(Z[rng.choice(400, 12, replace=False)]) for _ in range(50))
    assert hypervolume_subset(F[:10], 12).tolist() == list(range(10))


# -- through the command line -----------------------------------------------------------------------
SURROGATE = ["--algorithm", "surrogate", "--max-evaluations", "72", "--batch-size", "8", "--seed", "3",
             "--workers", "2"]


@pytest.fixture(scope="module")
def surrogate_run(halfcar_fmu, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("surrogate") / "whole"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), *SURROGATE]) == 0
    return out


@pytest.mark.slow
def test_a_surrogate_run_spends_its_budget_with_a_record_every_batch_and_stores_the_model_error(surrogate_run,
                                                                                               capsys):
    assert rows(surrogate_run, "SELECT COUNT(*), COUNT(DISTINCT x_key) FROM evaluations") == [(72, 72)]
    generations = rows(surrogate_run, "SELECT number, evaluations, model_error FROM generations ORDER BY number")
    # asynchronous on worker processes: a generation record every 8 evaluations told
    assert [n for _, n, _ in generations] == list(range(8, 73, 8))
    errors = [e for *_, e in generations]
    # the first 24 to arrive are of the Sobol start (at most 4 designs are in flight): nothing predicted them
    assert errors[:3] == [None] * 3 and all(e is not None for e in errors[-4:])
    assert all(0 <= e < 0.1 for e in errors if e is not None)
    front = np.genfromtxt(surrogate_run / "pareto.csv", delimiter=",", names=True)
    assert 0 < len(front) <= 72
    assert (surrogate_run / "report.html").stat().st_size > 0
    assert main(["runs", str(surrogate_run.parent)]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if str(surrogate_run) in x)
    assert " surrogate " in line and " 72 " in line


@pytest.mark.slow
def test_a_killed_surrogate_run_resumes_replaying_what_it_proposed_without_simulating_twice(halfcar_fmu, tmp_path):
    out = tmp_path / "killed"
    # kill it in the middle of a batch, designs in flight
    kill_when(["run", "--fmu", str(halfcar_fmu), "--out", str(out), *SURROGATE], out,
              "SELECT COUNT(*) FROM evaluations WHERE generation = 6", 3)
    stored = rows(out, "SELECT x_key FROM evaluations ORDER BY id")
    proposed = rows(out, "SELECT number, told, pending, designs FROM proposals ORDER BY number")
    assert 40 < len(stored) < 72, "the kill came too late to test anything"
    assert main(["resume", str(out), "--workers", "1"]) == 0
    assert rows(out, "SELECT COUNT(*), COUNT(DISTINCT x_key) FROM evaluations") == [(72, 72)]
    assert rows(out, "SELECT x_key FROM evaluations ORDER BY id")[:len(stored)] == stored  # none simulated twice
    # the proposals made before the kill replayed as recorded (each checked against its record), then more
    after = rows(out, "SELECT number, told, pending, designs FROM proposals ORDER BY number")
    assert after[:len(proposed)] == proposed and len(after) > len(proposed)


@pytest.mark.slow
def test_the_study_chooses_the_algorithm_and_the_command_line_overrides_it(halfcar_fmu, tmp_path, capsys):
    study = tmp_path / "s.toml"
    from cosim_opt.problem.study_file import write_study
    import dataclasses
    from cosim_opt.problem.study import Optimiser
    write_study(dataclasses.replace(paper_study(), optimiser=Optimiser("smsemoa", 250)), study)
    out = tmp_path / "sms"
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study), "--out", str(out), "--seed", "2",
                 "--workers", "0"]) == 0
    settings = json.loads(dict(rows(out, "SELECT key, value FROM meta"))["settings"])
    assert settings["algorithm"] == "smsemoa" and settings["max_evaluations"] == 250
    assert rows(out, "SELECT COUNT(*) FROM evaluations") == [(240,)]  # two generations: a third would pass 250
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study), "--out", str(tmp_path / "x"),
                 "--algorithm", "nsga2", "--max-evaluations", "100"]) == 2
    assert "less than one generation of nsga2" in capsys.readouterr().err
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "z"), "--batch-size", "8"]) == 2
    assert "batch_size and confidence are the surrogate's" in capsys.readouterr().err
    study.write_text(study.read_text().replace('algorithm = "smsemoa"', 'algorithm = "nsga-2"'))
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study), "--out", str(tmp_path / "y")]) == 2
    assert "algorithm = 'nsga-2' (did you mean 'nsga2'" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()


@pytest.mark.slow  # fits Gaussian processes round after round: seconds
def test_a_lower_confidence_bound_changes_the_proposals_and_keeps_them_apart():
    def proposals(confidence: float) -> np.ndarray:
        surrogate = Surrogate(np.zeros(5), np.ones(5), 4, 0, seed=5, settings=SurrogateSettings(
            batch_size=8, initial_designs=16, confidence=confidence))
        told = drive(surrogate, lambda x: ok(dtlz2(x)), 16)
        X = surrogate.ask()
        assert np.linalg.norm(X[:, None, :] - np.array([e.x for e in told])[None, :, :], axis=2).min() >= 1e-3
        return X

    mean, bound = proposals(0.0), proposals(2.0)
    assert mean.shape == bound.shape == (8, 5) and not np.allclose(mean, bound)


def test_a_batch_is_the_greedy_hypervolume_improvement_each_pick_believed():
    from cosim_opt.optimisers.surrogate import _select
    rng = np.random.default_rng(11)
    front = rng.random((30, 3))
    front = front[non_dominated(front)]
    U = rng.random((60, 4))
    F = rng.random((60, 3)) * 0.9
    picks = _select(U, F, np.empty((0, 4)), front, 5, 1e-3)
    # written here: normalise by the evaluated front, then each step the largest exact gain
    ideal, span = front.min(axis=0), front.max(axis=0) - front.min(axis=0)
    R, C = (front - ideal) / span, (F - ideal) / span
    expected = []
    for _ in range(5):
        gains = [hypervolume(np.vstack([R, c])) - hypervolume(R) for c in C]
        best = int(np.argmax(gains))
        expected.append(best)
        R, C[best] = np.vstack([R, C[best]]), np.inf
    assert [int(np.flatnonzero((U == p).all(axis=1))[0]) for p in picks] == expected


@pytest.mark.slow  # fits Gaussian processes round after round: seconds
def test_the_models_posterior_is_scikit_learns():
    from sklearn.gaussian_process import GaussianProcessRegressor
    from cosim_opt.optimisers.surrogate import _Models, _fit_kernels
    rng = np.random.default_rng(2)
    U = rng.random((60, 5))
    Y = np.array([dtlz2(u) for u in U]) * [1.0, 10.0, 0.1, 3.0]
    kernels = _fit_kernels(U, Y, None, seed=0)
    models = _Models(U, Y, kernels)
    X = rng.random((25, 5))
    mean, std = models.predict(X, with_std=True)
    for j, kernel in enumerate(kernels):
        gp = GaussianProcessRegressor(kernel=kernel, optimizer=None, normalize_y=True).fit(U, Y[:, j])
        m, s = gp.predict(X, return_std=True)
        assert np.allclose(mean[:, j], m, rtol=1e-7, atol=1e-9 * np.abs(Y[:, j]).max())
        assert np.allclose(std[:, j], s, rtol=1e-5, atol=1e-9 * np.abs(Y[:, j]).max())
    assert np.array_equal(models.predict(X)[0], mean)


@pytest.mark.slow
def test_the_default_batch_is_two_designs_per_worker_and_is_recorded(halfcar_fmu, tmp_path):
    out = tmp_path / "three"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), "--algorithm", "surrogate",
                 "--max-evaluations", "44", "--workers", "3"]) == 0
    settings = json.loads(dict(rows(out, "SELECT key, value FROM meta"))["settings"])
    assert settings["batch_size"] == 6
    # asynchronous on local workers: a generation record every batch of evaluations, the last at the budget
    assert [n for (n,) in rows(out, "SELECT evaluations FROM generations ORDER BY number")] == [*range(6, 44, 6), 44]


@pytest.mark.slow
def test_a_constrained_surrogate_run_keeps_only_designs_within_every_limit(halfcar_fmu, tmp_path):
    import csv
    ride = Path(__file__).resolve().parents[1] / "examples" / "ride_and_handling.toml"
    out = tmp_path / "ride"
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(ride), "--out", str(out), "--algorithm",
                 "surrogate", "--max-evaluations", "56", "--batch-size", "8", "--workers", "2"]) == 0
    g = [json.loads(x) for (x,) in rows(out, "SELECT g FROM evaluations WHERE status = 'ok'")]
    assert sum(max(v) > 0 for v in g) > 0, "the constraints never bit: the test shows nothing"
    with open(out / "pareto.csv", newline="") as f:
        kept = list(csv.DictReader(f))
    assert kept
    for r in kept:
        assert float(r["rattle_front"]) <= 0.075 and float(r["rattle_rear"]) <= 0.075
        assert float(r["contact_front"]) >= 600.0 and float(r["contact_rear"]) >= 600.0
