"""The hard edges of opening FMUs and of stopping runs (issue 22): a damaged binary, a model
description of another kind, a file-size limit while unpacking, SIGTERM and SIGKILL; each
ends in one clear line, a resumable run and an empty temporary folder."""
from __future__ import annotations

import os
import resource
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import pytest

from cosim_opt.cli import main
from cosim_opt.execution.local import ORPHAN_GRACE_S
from cosim_opt.errors import FmuError
from cosim_opt.fmi import scratch
from cosim_opt.fmi.model import describe_fmu
from cosim_opt.fmi.runner import FmuRunner

FMUS = Path(__file__).resolve().parent / "fmus"
sys.path.insert(0, str(Path(__file__).resolve().parent))
from processes import kill_when, rows  # noqa: E402


def rezip(source: Path, dest: Path, change: dict[str, bytes | None]) -> Path:
    """A copy of an FMU with some members replaced (bytes) or left out (None)."""
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(dest, "w") as new:
        for info in old.infolist():
            data = change.get(info.filename, old.read(info))
            if data is not None:
                new.writestr(info, data)
    return dest


def cosim_opt(*args: str, tmpdir: Path, cwd: Path, **kwargs: object) -> subprocess.CompletedProcess:
    """The command line in a process of its own, with its own temporary folder."""
    tmpdir.mkdir(exist_ok=True)
    env = {**os.environ, "TMPDIR": str(tmpdir), "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run([sys.executable, "-m", "cosim_opt.cli", *args], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=300, **kwargs)  # type: ignore[call-overload]


# -- fast --------------------------------------------------------------------------------------
@pytest.mark.parametrize("xml, message", [
    ('<ssd:SystemStructureDescription xmlns:ssd="x" version="1.0"/>', "root element <{x}SystemStructureDescription>"),
    ("<fmiModelDescription modelName='m'/>", "does not say its FMI version"),
    ("<fmiModelDescription", "not well-formed XML"),
])
def test_a_model_description_of_another_kind_gets_a_clear_message(tmp_path, xml, message, capsys):
    fmu = tmp_path / "other.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", xml)
    with pytest.raises(FmuError, match=message):
        describe_fmu(fmu)
    assert main(["inspect", "--fmu", str(fmu)]) == 1
    err = capsys.readouterr().err
    assert message.split("<")[0] in err and "NoneType" not in err and err.count("\n") == 1


def test_the_unpacking_folders_of_dead_processes_are_removed_and_live_ones_kept(tmp_path, monkeypatch):
    pid_max = Path("/proc/sys/kernel/pid_max")
    if not pid_max.exists():
        pytest.skip("needs Linux's pid_max (a pid no process can have)")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    dead = tmp_path / f"cosim-opt-{int(pid_max.read_text())}"  # pids stay below pid_max
    live = tmp_path / f"cosim-opt-{os.getppid()}"
    for folder in (dead, live, tmp_path / "cosim-opt"):  # the last: the compiled loop's, no pid
        (folder / "x").mkdir(parents=True)
    mine = scratch.process_folder()
    assert mine == tmp_path / f"cosim-opt-{os.getpid()}" and mine.is_dir()
    assert not dead.exists() and live.exists() and (tmp_path / "cosim-opt").exists()


# -- slow: processes -----------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("command", ["simulate", "run"])
def test_a_truncated_fmu_binary_is_reported_not_a_bus_error(native_fmu, tmp_path, command):
    library = "binaries/linux64/native.so"
    whole = zipfile.ZipFile(native_fmu).read(library)
    fmu = rezip(native_fmu, tmp_path / "truncated.fmu", {library: whole[:6000]})
    extra = ["--out", str(tmp_path / "out")] + (["--workers", "0", "--generations", "1"] if command == "run" else [])
    done = cosim_opt(command, "--fmu", str(fmu), "--study", str(FMUS / "native.toml"), *extra,
                     tmpdir=tmp_path / "tmp", cwd=tmp_path)
    assert done.returncode == 1, (done.returncode, done.stderr)
    assert "truncated.fmu: the FMU's library crashed while loading (signal 7, SIGBUS)" in done.stderr
    assert done.stderr.count("\n") == 1
    assert list((tmp_path / "tmp").iterdir()) == []


@pytest.mark.slow
def test_a_pythonfmu_fmu_without_its_slave_script_is_reported(ishigami_fmu, tmp_path):
    fmu = rezip(ishigami_fmu, tmp_path / "noslave.fmu", {"resources/ishigami_slave.py": None})
    done = cosim_opt("simulate", "--fmu", str(fmu), "--study", str(FMUS / "ishigami.toml"), "--out",
                     str(tmp_path / "out"), tmpdir=tmp_path / "tmp", cwd=tmp_path)
    assert done.returncode == 1 and "noslave.fmu: the FMU's library crashed while loading (signal" in done.stderr
    assert list((tmp_path / "tmp").iterdir()) == []


@pytest.mark.slow
def test_a_file_size_limit_while_unpacking_names_the_file_and_the_fix(native_fmu, tmp_path):
    def limit() -> None:  # the model description (2.3 kB) fits, the binary (17 kB) does not
        resource.setrlimit(resource.RLIMIT_FSIZE, (8000, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))

    done = cosim_opt("simulate", "--fmu", str(native_fmu), "--study", str(FMUS / "native.toml"), "--out",
                     str(tmp_path / "out"), tmpdir=tmp_path / "tmp", cwd=tmp_path, preexec_fn=limit)
    assert done.returncode == 1, done.stderr
    assert "writing binaries/linux64/native.so" in done.stderr and "File too large" in done.stderr
    assert "ulimit -f" in done.stderr
    assert list((tmp_path / "tmp").iterdir()) == []


def start_run(native_fmu: Path, tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "run"
    (tmp_path / "tmp").mkdir()
    env = {**os.environ, "TMPDIR": str(tmp_path / "tmp")}
    process = subprocess.Popen([sys.executable, "-m", "cosim_opt.cli", "run", "--fmu", str(native_fmu), "--study",
                                str(FMUS / "native.toml"), "--out", str(out), "--pop-size", "16",
                                "--generations", "200", "--workers", "2"], env=env, cwd=tmp_path,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if (out / "run.sqlite").exists() and rows(out, "SELECT COUNT(*) FROM evaluations")[0][0] >= 8:
                break
        except sqlite3.OperationalError:
            pass  # being created
        time.sleep(0.02)
    return process, out


@pytest.mark.slow
def test_sigterm_ends_a_run_as_an_interrupt_resumable_quiet_and_clean(native_fmu, tmp_path):
    process, out = start_run(native_fmu, tmp_path)
    process.send_signal(signal.SIGTERM)
    try:
        _, err = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()  # a run that ignored SIGTERM must not outlive its test
        process.communicate()
        raise
    assert process.returncode == 143, err
    assert "cosim-opt: terminated (SIGTERM)" in err and "Traceback" not in err and "BrokenPipe" not in err
    assert rows(out, "SELECT value FROM meta WHERE key = 'state'") == [('"interrupted"',)]  # JSON
    # the workers end on their own once their parent is gone, each removing its unpacked FMU:
    # within their grace (local.ORPHAN_GRACE_S) of seeing it gone, not necessarily before the
    # parent's own exit; a worker still starting (spawned: importing numpy and the package) sees
    # it only once started, which on a loaded machine took more than 3 s more (1 run in a full suite)
    deadline = time.monotonic() + ORPHAN_GRACE_S + 15.0
    while list((tmp_path / "tmp").iterdir()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list((tmp_path / "tmp").iterdir()) == []


@pytest.mark.slow
def test_what_a_sigkill_leaves_in_the_temporary_folder_goes_at_the_next_start(native_fmu, tmp_path, monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    out = tmp_path / "run"
    kill_when(["run", "--fmu", str(native_fmu), "--study", str(FMUS / "native.toml"), "--out", str(out),
               "--pop-size", "16", "--generations", "200", "--workers", "2"], out,
              "SELECT COUNT(*) FROM evaluations", 8)
    left = [p.name for p in (tmp_path / "tmp").iterdir() if p.name.startswith("cosim-opt-")]
    assert len(left) >= 2  # the killed workers' (and the main process's) unpacked FMUs
    for pid in (int(name.rsplit("-", 1)[1]) for name in left):  # orphans: init reaps them soon
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and Path(f"/proc/{pid}").exists():
            time.sleep(0.05)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    FmuRunner(native_fmu).close()  # the next start, which unpacks the FMU, then lets it go
    assert [p.name for p in (tmp_path / "tmp").iterdir() if p.name.startswith("cosim-opt-")] == []
