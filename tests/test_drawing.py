"""Figures drawn only when what they show changed: the keys in a folder's .figures.json, and the
drawing processes (their figures are those drawn here, and none to be had means drawn here)."""
from __future__ import annotations

from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cosim_opt.outputs import drawing
from cosim_opt.outputs.drawing import Plot, draw_all


@pytest.fixture
def drawn(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """draw replaced by a writer of the plot's arguments: the files it drew, in order."""
    files: list[str] = []

    def fake(folder: Path, plot: Plot) -> None:
        files.append(plot.file)
        (folder / plot.file).write_bytes(repr(plot.args).encode())

    monkeypatch.setattr(drawing, "draw", fake)
    return files


def plots(scale: float = 1.0) -> list[Plot]:
    return [Plot("a.png", "convergence", (np.arange(3.0) * scale, "a")),
            Plot("b.png", "convergence", (np.arange(4.0), "b"))]


def test_figures_whose_data_did_not_change_are_not_drawn_again(tmp_path: Path, drawn: list[str]) -> None:
    assert draw_all(tmp_path, plots(), workers=1) == ["a.png", "b.png"]
    before = {p: (tmp_path / p).read_bytes() for p in ("a.png", "b.png")}
    assert draw_all(tmp_path, plots(), workers=1) == ["a.png", "b.png"]
    assert drawn == ["a.png", "b.png"]
    assert {p: (tmp_path / p).read_bytes() for p in before} == before


def test_changed_data_draws_that_figure_again(tmp_path: Path, drawn: list[str]) -> None:
    draw_all(tmp_path, plots(), workers=1)
    draw_all(tmp_path, plots(scale=2.0), workers=1)
    assert drawn == ["a.png", "b.png", "a.png"]
    assert (tmp_path / "a.png").read_bytes() == repr(plots(scale=2.0)[0].args).encode()
    draw_all(tmp_path, plots(), workers=1)  # and back: the key is of the data, not of a count
    assert drawn[3:] == ["a.png"]


def test_a_figure_file_changed_or_removed_is_drawn_again(tmp_path: Path, drawn: list[str]) -> None:
    draw_all(tmp_path, plots(), workers=1)
    (tmp_path / "a.png").write_bytes(b"edited")
    (tmp_path / "b.png").unlink()
    draw_all(tmp_path, plots(), workers=1)
    assert drawn == ["a.png", "b.png", "a.png", "b.png"]
    assert (tmp_path / "a.png").read_bytes() == repr(plots()[0].args).encode()


def test_an_unreadable_key_file_draws_every_figure(tmp_path: Path, drawn: list[str]) -> None:
    draw_all(tmp_path, plots(), workers=1)
    (tmp_path / drawing.KEYS).write_text("{not json")
    draw_all(tmp_path, plots(), workers=1)
    assert drawn == ["a.png", "b.png", "a.png", "b.png"]


def test_no_process_to_be_had_draws_the_figures_here(tmp_path: Path, drawn: list[str],
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    class NoProcesses:
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            pass

        def __enter__(self) -> "NoProcesses":
            return self

        def __exit__(self, *exc: object) -> None:
            pass

        def submit(self, *args: Any) -> None:
            raise OSError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(drawing, "ProcessPoolExecutor", NoProcesses)
    draw_all(tmp_path, plots(), workers=2)
    assert drawn == ["a.png", "b.png"]


@pytest.mark.slow
def test_figures_drawn_on_processes_are_those_drawn_here(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    labels = {"A": 0, "B": 2}
    real = [Plot("convergence.png", "convergence", (np.arange(5), np.linspace(0, 1, 5), np.arange(5) + 3, "c")),
            Plot("levels.png", "level_diagrams", ([("x", np.linspace(0, 1, 6)), ("y", np.linspace(2, 1, 6))],
                                                 np.linspace(0.2, 1.4, 6), labels, "l")),
            Plot("coordinates.png", "parallel_coordinates", ([("x", np.arange(6.0)), ("y", np.ones(6))], labels, "p"))]
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    draw_all(here, real, workers=1)
    futures: list[Future[None]] = []

    class Watched(ProcessPoolExecutor):
        def submit(self, *args: Any, **kwargs: Any) -> Future[Any]:
            futures.append(super().submit(*args, **kwargs))
            return futures[-1]

    monkeypatch.setattr(drawing, "ProcessPoolExecutor", Watched)
    draw_all(there, real, workers=2)
    assert len(futures) == len(real) and all(f.exception() is None for f in futures)  # drawn there
    for plot in real:
        assert (here / plot.file).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (here / plot.file).read_bytes() == (there / plot.file).read_bytes(), plot.file
