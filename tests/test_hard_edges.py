"""Hard edges: one process per run directory, every input checked before anything is
written, paths that mean the same from any folder, and no traceback for a user's mistake
or an environment problem."""
from __future__ import annotations

from contextlib import closing

import json
import os
import resource
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAPER = "\n".join(line.split("#")[0].rstrip() for line in (ROOT / "examples" / "paper.toml").read_text().splitlines())
SMALL = ["--pop-size", "8", "--generations", "2", "--seed", "4", "--workers", "0"]


def cosim_opt(*args: str, **kwargs) -> subprocess.CompletedProcess:
    """The command line in a process of its own."""
    return subprocess.run([sys.executable, "-m", "cosim_opt.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=300, **kwargs)


def count(run_dir: Path, sql: str):
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        return db.execute(sql).fetchone()[0]


@pytest.fixture(scope="module")
def finished(halfcar_fmu, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("edges") / "done"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), *SMALL]) == 0
    return out


@pytest.fixture
def copy(finished, tmp_path) -> Path:
    target = tmp_path / "copy"
    shutil.copytree(finished, target)
    return target


def with_study(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# 1. one process per run directory ---------------------------------------------------------
def hold_lock(run_dir: Path) -> subprocess.Popen:
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from cosim_opt.campaigns.rundir import RunLock; RunLock(sys.argv[1], 'resume'); "
        "print('locked', flush=True); time.sleep(120)"), str(run_dir)], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    return holder


def test_a_run_directory_is_owned_by_one_process_and_a_kill_frees_it(copy):
    holder = hold_lock(copy)
    try:
        for command in (["resume", copy], ["report", copy]):
            t0 = time.monotonic()
            done = cosim_opt(*command)
            assert done.returncode == 1 and time.monotonic() - t0 < 60, done.stderr
            assert f"is in use by cosim-opt resume, pid {holder.pid}" in done.stderr
            assert "Traceback" not in done.stderr
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
        holder.stdout.close()
    done = cosim_opt("report", copy)  # the lock died with its process: nothing stale
    assert done.returncode == 0, done.stderr


def start_run(halfcar_fmu, out: Path, *command: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cosim_opt.cli", *command], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_for_evaluations(out: Path, more_than: int) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if (out / "run.sqlite").exists() and count(out, "SELECT COUNT(*) FROM evaluations") > more_than:
                return
        except sqlite3.OperationalError:
            pass
        time.sleep(0.02)
    raise AssertionError("the run did not get going")


def test_a_second_command_on_a_running_run_is_refused_and_two_resumes_never_both_run(halfcar_fmu, tmp_path):
    out = tmp_path / "r"
    run = start_run(halfcar_fmu, out, "run", "--fmu", str(halfcar_fmu), "--out", str(out), "--pop-size", "40",
                    "--generations", "60", "--workers", "0")
    try:
        wait_for_evaluations(out, 40)
        for command in ("resume", "report"):
            refused = cosim_opt(command, out)
            assert refused.returncode == 1 and f"is in use by cosim-opt run, pid {run.pid}" in refused.stderr
    finally:
        os.killpg(run.pid, signal.SIGKILL)
        run.wait()
        run.stderr.close()
    first = start_run(halfcar_fmu, out, "resume", str(out), "--workers", "0")
    try:
        stored = count(out, "SELECT COUNT(*) FROM evaluations")
        wait_for_evaluations(out, stored)
        second = cosim_opt("resume", out, "--workers", "0")
        assert second.returncode == 1 and f"is in use by cosim-opt resume, pid {first.pid}" in second.stderr
    finally:
        assert first.wait(timeout=300) == 0, first.stderr.read()
        first.stderr.close()
    assert count(out, "SELECT COUNT(*) FROM evaluations") == 40 * 60
    assert count(out, "SELECT COUNT(DISTINCT x_key) FROM evaluations") == 40 * 60


def test_a_pid_left_in_the_store_does_not_keep_a_run_from_resuming(copy):
    with closing(sqlite3.connect(copy / "run.sqlite")) as db, db:  # "running", by a process that exists (this one)
        db.execute("""UPDATE meta SET value = '"running"' WHERE key = 'state'""")
        db.execute("INSERT OR REPLACE INTO meta VALUES ('pid', ?)", (json.dumps(os.getpid()),))
    assert main(["resume", str(copy)]) == 0


# 2. paths mean the same from any working directory -----------------------------------------
def test_a_relative_road_file_is_recorded_absolute_and_works_from_anywhere(halfcar_fmu, tmp_path, monkeypatch):
    project = tmp_path / "project"
    project.mkdir()
    t = np.arange(0, 5.001, 0.01)
    np.savetxt(project / "road.csv", np.column_stack([t, 0.05 * np.sin(2 * np.pi * t)]), delimiter=",")
    text = PAPER.replace('kind = "double_bump"', 'kind = "csv"\ncsv_path = "road.csv"')
    with_study(project, text)
    monkeypatch.chdir(project)
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", "study.toml", "--out", "run", *SMALL]) == 0
    recorded = (project / "run" / "study.toml").read_text()
    assert f'csv_path = "{project / "road.csv"}"' in recorded
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    before = (project / "run" / "pareto.csv").read_bytes()
    assert main(["report", str(project / "run")]) == 0
    assert (project / "run" / "pareto.csv").read_bytes() == before
    assert count(project / "run", "SELECT COUNT(*) FROM evaluations WHERE status != 'ok'") == 0
    # a changed road file is refused by resume and report
    (project / "road.csv").write_text((project / "road.csv").read_text().replace("0.000000000000000000e+00,", "0.0,", 1)
                                      + "5.1,0\n")
    assert main(["resume", str(project / "run")]) == 1
    assert main(["report", str(project / "run")]) == 1


def test_report_and_resume_refuse_an_fmu_that_changed_at_its_recorded_path(halfcar_fmu, tmp_path, capsys):
    fmu = tmp_path / "car.fmu"
    shutil.copy(halfcar_fmu, fmu)
    out = tmp_path / "run"
    assert main(["run", "--fmu", str(fmu), "--out", str(out), *SMALL]) == 0
    sys.path.insert(0, str(ROOT))
    import build_fmu
    build_fmu.build(fmu)  # rebuilt in place: another GUID, another sha256
    capsys.readouterr()
    assert main(["report", str(out)]) == 1
    assert "is not the FMU this run used" in capsys.readouterr().err
    assert main(["report", str(out), "--fmu", str(halfcar_fmu)]) == 0  # the same bytes elsewhere


# 3. everything that can be checked is checked before anything is written ------------------
BAD_ROADS = {
    "missing CSV": ('kind = "csv"\ncsv_path = "nothing.csv"', None, "does not exist"),
    "empty CSV": ('kind = "csv"\ncsv_path = "road.csv"', "", "needs at least 2 rows"),
    "one column": ('kind = "csv"\ncsv_path = "road.csv"', "0\n1\n2\n", "expected 2 columns"),
    "NaN in CSV": ('kind = "csv"\ncsv_path = "road.csv"', "0,0\n1,nan\n5,0\n", "NaN or infinite"),
    "not increasing": ('kind = "csv"\ncsv_path = "road.csv"', "0,0\n2,0\n1,0\n5,0\n", "increase strictly"),
    "too short": ('kind = "csv"\ncsv_path = "road.csv"', "0,0\n1,0\n", "needs 0..4.5 s"),
    "empty ISO class": ('kind = "iso8608"\niso_class = ""', None, "ISO 8608 classes"),
    "two ISO classes": ('kind = "iso8608"\niso_class = "CD"', None, "ISO 8608 classes"),
    "ISO length 0": ('kind = "iso8608"\nlength_m = 0.0', None, "length_m = 0.0"),
    "NaN amplitude": ('kind = "double_bump"\namplitude_m = nan', None, "amplitude_m = nan"),
}


@pytest.mark.parametrize("case", BAD_ROADS)
def test_a_bad_road_is_refused_before_anything_is_written(halfcar_fmu, tmp_path, capsys, case):
    road, csv_text, message = BAD_ROADS[case]
    if csv_text is not None:
        (tmp_path / "road.csv").write_text(csv_text)
    study = with_study(tmp_path, PAPER.replace('kind = "double_bump"\namplitude_m = 0.08', road))
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("extra, message", [
    ("[fixed_parameters]\nM = nan\n", "fixed parameter M = nan must be a finite number"),
    ("[fixed_parameters]\nM = -580.0\n", "fixed parameter M = -580.0 is below its declared min 0.0"),
    ("[road.x]\n", "unknown key 'x'"),
])
def test_bad_fixed_parameters_are_refused_before_anything_is_written(halfcar_fmu, tmp_path, capsys, extra, message):
    study = with_study(tmp_path, PAPER + "\n" + extra)
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study), "--out", str(tmp_path / "o")]) == 2
    assert message in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_every_wrong_type_and_bad_number_is_reported_at_once(halfcar_fmu, tmp_path, capsys):
    text = PAPER.replace("stop_time_s = 4.5", 'stop_time_s = "long"').replace("step_s = 0.01", 'step_s = "small"', 1)
    study = with_study(tmp_path, text)
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study)]) == 2
    err = capsys.readouterr().err
    assert "stop_time_s: expected a number, got 'long'" in err and "step_s: expected a number, got 'small'" in err
    study = with_study(tmp_path, PAPER.replace('wheelbase_parameters = ["a", "b"]', "wheelbase_m = inf"))
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study)]) == 2
    assert "wheelbase_m = inf must be a finite number" in capsys.readouterr().err


def test_a_simulation_grid_too_large_for_memory_is_refused(halfcar_fmu, tmp_path, capsys):
    study = with_study(tmp_path, PAPER.replace("stop_time_s = 4.5", "stop_time_s = 1e9"))
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--study", str(study), "--out", str(tmp_path / "o")]) == 2
    assert "GiB of arrays" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_a_negative_seed_and_too_many_workers_are_refused_at_once(halfcar_fmu, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "o"), "--seed", "-1"])
    assert e.value.code == 2 and "must be an integer >= 0" in capsys.readouterr().err
    t0 = time.monotonic()
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "o"), "--workers", "1000"]) == 2
    assert "1000 workers on a machine with" in capsys.readouterr().err and time.monotonic() - t0 < 30
    assert not (tmp_path / "o").exists()


def test_a_study_name_must_be_a_plain_file_name(halfcar_fmu, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    study = with_study(tmp_path, PAPER.replace('name = "paper"', 'name = "x/../../../escaped"'))
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study)]) == 2
    assert "must be a plain file name" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists() and not (tmp_path.parent.parent / "escaped").exists()


# a run whose every design fails stops at once and says why ----------------------------------
def test_a_generation_of_failures_stops_the_run_and_prints_the_reasons(halfcar_fmu, tmp_path, capsys):
    study = with_study(tmp_path, PAPER + "\n[fixed_parameters]\nM = 0.0\n")  # passes min 0, the FMU refuses
    out = tmp_path / "o"
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study), "--out", str(out),
                 "--pop-size", "8", "--workers", "0"]) == 1
    err = capsys.readouterr().err
    assert "every one of the 8 designs of generation 1 failed" in err
    assert "8 x failed" in err and "parameter M = 0.0" in err and "Traceback" not in err
    assert count(out, "SELECT COUNT(*) FROM evaluations") == 8


# 5. no traceback: damaged stores, bad output folders, closed pipes ---------------------------
def test_report_of_a_run_with_no_finished_generation_says_so(halfcar_fmu, tmp_path, capsys):
    from cosim_opt.campaigns.store import RunStore
    from cosim_opt.problem.study import paper_study
    (tmp_path / "young").mkdir()
    store = RunStore(tmp_path / "young", create=True)  # started, killed before its first generation
    store.set_meta(study=paper_study().to_dict(), fmu=str(halfcar_fmu), fmu_sha256="0" * 64)
    store.close()
    assert main(["report", str(tmp_path / "young")]) == 1
    assert "no finished generation" in capsys.readouterr().err


def test_an_empty_or_damaged_store_is_one_message_and_stays_untouched(copy, tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "run.sqlite").write_bytes(b"")
    for command in ("report", "resume"):
        assert main([command, str(empty)]) == 1
        assert "is not a readable run store" in capsys.readouterr().err
    assert (empty / "run.sqlite").stat().st_size == 0  # nothing written into it
    data = bytearray((copy / "run.sqlite").read_bytes())
    data[100:8192] = os.urandom(8092)
    (copy / "run.sqlite").write_bytes(bytes(data))
    for name in ("run.sqlite-wal", "run.sqlite-shm"):
        (copy / name).unlink(missing_ok=True)
    assert main(["report", str(copy)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") <= 2


def test_runs_lists_every_readable_run_and_names_the_unreadable(finished, tmp_path, capsys):
    shutil.copytree(finished, tmp_path / "good")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "run.sqlite").write_bytes(b"this is no database" * 100)
    assert main(["runs", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert str(tmp_path / "good") in out and "finished" in out
    assert f"unreadable: {tmp_path / 'bad'}" in out


@pytest.mark.parametrize("out", ["/proc/cosim-opt-run", "{tmp}/a_file/sub", "{tmp}/" + "x" * 300])
def test_an_output_directory_that_cannot_be_made_is_one_message(halfcar_fmu, tmp_path, capsys, out):
    (tmp_path / "a_file").write_text("x")
    code = main(["run", "--fmu", str(halfcar_fmu), "--out", out.format(tmp=tmp_path), *SMALL])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err and "--out" in err


def test_a_file_size_limit_while_reporting_is_a_message_and_the_run_resumes(halfcar_fmu, tmp_path):
    out = tmp_path / "limited"

    def limit():  # enough for the store and its journal (with the front's responses), not for
        resource.setrlimit(resource.RLIMIT_FSIZE, (1_000_000, 1_000_000))  # report.html: figures embedded

    done = subprocess.run([sys.executable, "-m", "cosim_opt.cli", "run", "--fmu", str(halfcar_fmu),
                           "--out", str(out), *SMALL], preexec_fn=limit, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1 and "File too large" in done.stderr and "Traceback" not in done.stderr
    assert not (out / "report.html").exists() and not list(out.glob(".*.partial"))
    assert count(out, """SELECT value FROM meta WHERE key = 'state'""") != '"finished"'
    assert main(["resume", str(out)]) == 0
    assert (out / "report.html").stat().st_size > 1_000_000
    assert json.loads((out / "provenance.json").read_text())["state"] == "finished"


def test_a_closed_pipe_ends_quietly(halfcar_fmu, finished):
    for command in (f"inspect --fmu {halfcar_fmu}", f"runs {finished.parent}"):
        done = subprocess.run(f"{sys.executable} -m cosim_opt.cli {command} | head -c 1", shell=True,
                              capture_output=True, text=True, timeout=120)
        assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr, done.stderr


# 6. a kill while starting leaves a directory to start again ---------------------------------
def test_a_run_killed_while_starting_can_be_started_again_in_its_directory(halfcar_fmu, tmp_path, capsys):
    from cosim_opt.campaigns.store import RunStore
    out = tmp_path / "stillborn"
    out.mkdir()
    RunStore(out, create=True).close()  # killed right after the store was created
    assert main(["resume", str(out)]) == 1
    assert "stopped while starting" in capsys.readouterr().err
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), *SMALL]) == 0
    assert count(out, "SELECT COUNT(*) FROM evaluations") == 16


# 9. the rest: outputs whole or not at all, no leftovers, the skeleton's path ------------------
def test_a_run_stopped_while_reporting_is_not_finished_and_resumes(halfcar_fmu, tmp_path, monkeypatch, capsys):
    from cosim_opt.outputs import report
    real = report.write_figures

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "write_figures", killed)
    out = tmp_path / "o"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), *SMALL]) == 130
    assert main(["runs", str(tmp_path)]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if str(out) in x)
    assert "finished" not in line
    monkeypatch.setattr(report, "write_figures", real)
    assert main(["resume", str(out)]) == 0
    assert len((out / "pareto.csv").read_text().splitlines()) > 1


def test_an_atomic_write_leaves_the_old_file_when_it_fails(tmp_path):
    from cosim_opt.files import atomic_path, write_atomic
    target = tmp_path / "pareto.csv"
    write_atomic(target, "old\n")
    with pytest.raises(OSError):
        with atomic_path(target) as partial:
            partial.write_text("half")
            raise OSError("disk full")
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["pareto.csv"]


def test_killed_and_timed_out_workers_leave_no_fmu_copy_behind(faulty_fmu, tmp_path, monkeypatch):
    import tempfile
    from cosim_opt.execution.local import ProcessRunner
    from cosim_opt.problem.study_file import load_study
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # the spawned workers' temporary folder too
    monkeypatch.setattr(tempfile, "tempdir", None)
    runner = ProcessRunner(load_study(ROOT / "tests" / "fmus" / "faulty.toml"), faulty_fmu, 2, timeout_s=1.0)
    try:
        results = {}
        runner.evaluate(np.array([[0.5, 0.05], [0.5, 0.5]]), lambda i, e: results.__setitem__(i, e))
        assert results[0].status == "timeout" and runner.replaced >= 1
    finally:
        runner.close()
    assert [p.name for p in tmp_path.iterdir() if not p.name.startswith("pymp-")] == []


def test_the_skeleton_names_its_fmu_by_an_absolute_path(halfcar_fmu, tmp_path, monkeypatch, capsys):
    shutil.copy(halfcar_fmu, tmp_path / "car.fmu")
    monkeypatch.chdir(tmp_path)
    assert main(["inspect", "--fmu", "car.fmu", "--skeleton"]) == 0
    (tmp_path / "studies").mkdir()
    path = with_study(tmp_path / "studies", capsys.readouterr().out, "car.toml")
    from cosim_opt.problem.study_file import load_study
    assert Path(load_study(path).fmu) == tmp_path / "car.fmu"
