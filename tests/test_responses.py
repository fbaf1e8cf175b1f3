"""The report's time responses: simulated once (on the run's runner), stored, equal to a new
simulation to the bit; a second report simulates nothing; a store it cannot write stays as it was."""
from __future__ import annotations

from contextlib import closing

import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.campaigns.optimisation import front_responses
from cosim_opt.campaigns.cells import design_key
from cosim_opt.campaigns.store import SCHEMA_VERSION, RunStore
from cosim_opt.cli import main
from cosim_opt.execution.local import SerialRunner
from cosim_opt.execution.protocol import OnResponses
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study import paper_study
from fakes import FakeModel, tunable

GOLDEN_STORES = Path(__file__).resolve().parent / "golden" / "stores"
PARAMETERS = ("kf1", "kr1", "bf", "br", "kf2", "kr2", "a", "b")


def wavy(times: np.ndarray, parameters: dict[str, float], outputs: list[str]) -> np.ndarray:
    """Each output a sine of time whose frequency and amplitude are the design's, so that every
    design and output has its own samples."""
    t = times[:, None]
    phase = np.arange(len(outputs))[None, :]
    return parameters["bf"] * np.sin(t * parameters["kf1"] / 1000.0 + phase) + parameters["kr2"] * t


def fake_evaluator() -> Evaluator:
    # the evaluator's own code over a model without an FMU
    return Evaluator(paper_study(), FakeModel(tunable(PARAMETERS, "1000.0"), wavy))


class CountingRunner(SerialRunner):
    """The serial runner, remembering every design it simulates for its time responses;
    `lose` of them come back as lost (what a worker's timeout gives)."""

    def __init__(self, evaluator: Evaluator, lose: int = 0) -> None:
        super().__init__(evaluator.study, "unused.fmu", evaluator)
        self.simulated: list[np.ndarray] = []
        self.lose = lose

    def responses(self, X: np.ndarray, on_result: OnResponses) -> None:
        self.simulated.extend(X)

        def maybe_lost(i: int, responses: object) -> None:
            on_result(i, None if i < self.lose else responses)  # type: ignore[arg-type]

        super().responses(X, maybe_lost)


def designs(n: int, seed: int) -> np.ndarray:
    study = paper_study()
    lower = np.array([d.low for d in study.design_variables])
    upper = np.array([d.high for d in study.design_variables])
    return lower + np.random.default_rng(seed).random((n, len(lower))) * (upper - lower)


def assert_equal_to_new_simulations(explorer: dict, X: np.ndarray) -> None:
    """Every response equals, to the bit, the evaluator's own response of the same design."""
    evaluator = fake_evaluator()
    for case, r in explorer["cases"].items():
        for i, x in enumerate(X):
            shown = r["designs"][i] if i < len(X) - 1 else r["reference"]
            again = evaluator.response(x, r["outputs"], case).outputs
            assert list(shown) == r["outputs"] == list(again)
            for name in r["outputs"]:
                assert np.array_equal(shown[name], again[name])


def stored_keys(run_dir: Path) -> set[str]:
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        return {key for (key,) in db.execute("SELECT x_key FROM responses")}


def test_stored_responses_equal_new_simulations_and_a_second_report_simulates_nothing(tmp_path):
    evaluator, X = fake_evaluator(), designs(6, seed=1)
    store = RunStore(tmp_path, create=True)
    first = CountingRunner(evaluator)
    assert_equal_to_new_simulations(front_responses(store, first, evaluator, X), X)
    assert len(first.simulated) == len(X)
    second = CountingRunner(evaluator)
    assert_equal_to_new_simulations(front_responses(store, second, evaluator, X), X)
    assert second.simulated == []
    assert stored_keys(tmp_path) == {design_key(x) for x in X}


def test_the_store_keeps_the_last_fronts_responses_only(tmp_path):
    evaluator, X = fake_evaluator(), designs(6, seed=2)
    store = RunStore(tmp_path, create=True)
    front_responses(store, CountingRunner(evaluator), evaluator, X)
    moved = np.vstack([X[:3], designs(2, seed=3), X[-1]])  # the front moved on; the same reference
    runner = CountingRunner(evaluator)
    assert_equal_to_new_simulations(front_responses(store, runner, evaluator, moved), moved)
    assert len(runner.simulated) == 2
    assert stored_keys(tmp_path) == {design_key(x) for x in moved}


def test_a_store_opened_to_read_simulates_what_it_lacks_and_is_not_written(tmp_path):
    evaluator, X = fake_evaluator(), designs(4, seed=4)
    store = RunStore(tmp_path, create=True)
    front_responses(store, CountingRunner(evaluator), evaluator, X[:2])
    store.close()
    before = (tmp_path / "run.sqlite").read_bytes()
    reader = RunStore(tmp_path)
    runner = CountingRunner(evaluator)
    assert_equal_to_new_simulations(front_responses(reader, runner, evaluator, X), X)
    reader.close()
    assert [design_key(x) for x in runner.simulated] == [design_key(x) for x in X[2:]]
    assert (tmp_path / "run.sqlite").read_bytes() == before
    assert stored_keys(tmp_path) == {design_key(x) for x in X[:2]}


def test_a_response_lost_on_a_worker_is_simulated_again_here(tmp_path):
    evaluator, X = fake_evaluator(), designs(3, seed=5)
    store = RunStore(tmp_path, create=True)
    assert_equal_to_new_simulations(front_responses(store, CountingRunner(evaluator, lose=2), evaluator, X), X)
    assert stored_keys(tmp_path) == {design_key(x) for x in X}  # the lost ones too: a report simulates none


def test_a_damaged_or_foreign_stored_response_counts_as_missing(tmp_path):
    evaluator, X = fake_evaluator(), designs(3, seed=6)
    store = RunStore(tmp_path, create=True)
    front_responses(store, CountingRunner(evaluator), evaluator, X)
    store.db.execute("UPDATE responses SET samples = x'00ff' WHERE x_key = ?", (design_key(X[0]),))
    store.db.execute("UPDATE responses SET outputs = '[\"other\"]' WHERE x_key = ?", (design_key(X[1]),))
    runner = CountingRunner(evaluator)
    assert_equal_to_new_simulations(front_responses(store, runner, evaluator, X), X)
    assert [design_key(x) for x in runner.simulated] == [design_key(x) for x in X[:2]]


def test_an_older_store_reads_without_responses_and_migrates_when_opened_to_write(tmp_path):
    run_dir = tmp_path / "old"
    shutil.copytree(GOLDEN_STORES / "finished", run_dir)
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        assert int(db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()[0]) < SCHEMA_VERSION
    before = (run_dir / "run.sqlite").read_bytes()
    reader = RunStore(run_dir)
    assert reader.responses(designs(2, seed=7), {"default": ["acc_front"]}) == {}
    reader.close()
    assert (run_dir / "run.sqlite").read_bytes() == before
    RunStore(run_dir, write=True).close()
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        assert db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone() == (str(SCHEMA_VERSION),)
        assert db.execute("SELECT COUNT(*) FROM responses").fetchone() == (0,)


@pytest.mark.slow
def test_a_runs_workers_store_the_half_cars_responses_and_report_and_resume_simulate_none(
        halfcar_fmu, tmp_path, monkeypatch):
    out = tmp_path / "run"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), "--pop-size", "12", "--generations", "2",
                 "--seed", "3", "--workers", "2"]) == 0
    store = RunStore(out)
    with closing(sqlite3.connect(out / "run.sqlite")) as db, db:
        front = np.array([np.frombuffer(bytes.fromhex(key), dtype="<f8") for (key,) in
                          db.execute("SELECT DISTINCT x_key FROM responses")])
    with Evaluator.open(paper_study(), halfcar_fmu) as evaluator:
        outputs = {case.name: evaluator.outputs_of(case.name) for case in evaluator.cases}
        stored = store.responses(front, outputs)
        front_size = json.loads((out / "provenance.json").read_text())["front_size"]
        assert len(stored) == len(front) == front_size + 1  # the front and the reference
        for i, x in enumerate(front):  # simulated in a worker process, equal to this process's to the bit
            for case, names in outputs.items():
                again = evaluator.response(x, names, case).outputs
                assert np.array_equal(stored[i][case], np.array([again[n] for n in names]))
    store.close()
    simulated: list[np.ndarray] = []
    real = SerialRunner.responses
    monkeypatch.setattr(SerialRunner, "responses",
                        lambda self, X, on_result: (simulated.extend(X), real(self, X, on_result)))
    assert main(["report", str(out)]) == 0
    assert main(["resume", str(out)]) == 0
    assert simulated == []
    assert (out / "report.html").is_file()
