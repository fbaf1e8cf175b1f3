"""An FMU's model description is read once per process: the command's checks, the evaluator's
runner and the loop's description all take the one read (fmi.model.describe_fmu), and a file
rewritten since is read again."""
from __future__ import annotations

import os

import fmpy

from cosim_opt import cli
from cosim_opt.fmi import model


def counting(monkeypatch) -> list[str]:
    reads: list[str] = []
    read = fmpy.read_model_description

    def counted(filename, *args, **kwargs):
        reads.append(str(filename))
        return read(filename, *args, **kwargs)
    monkeypatch.setattr(fmpy, "read_model_description", counted)
    monkeypatch.setattr(model, "_DESCRIPTIONS", {}, raising=False)  # none from an earlier test
    return reads


def test_a_run_reads_its_fmus_description_once(halfcar_fmu, tmp_path, monkeypatch):
    reads = counting(monkeypatch)
    assert cli.main(["run", "--fmu", str(halfcar_fmu), "--generations", "1", "--pop-size", "8", "--workers", "0",
                     "--out", str(tmp_path / "run")]) == 0
    assert reads == [str(halfcar_fmu)]


def test_a_rewritten_fmu_is_read_again(halfcar_fmu, tmp_path, monkeypatch):
    reads = counting(monkeypatch)
    copy = tmp_path / "halfcar.fmu"
    copy.write_bytes(halfcar_fmu.read_bytes())
    first = model.describe_fmu(copy)
    assert model.describe_fmu(copy) is first and len(reads) == 1
    os.utime(copy, ns=(0, copy.stat().st_mtime_ns + 10**9))
    assert model.describe_fmu(copy) is not first and len(reads) == 2
