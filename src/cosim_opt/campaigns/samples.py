"""The run store's journal of a robust study's samples (execution.robust.SamplesJournal), table
`samples` of campaigns.schema: one row per (design, sample) simulated, keyed by the design's
exact bytes (cells.design_key) and the sample's index, with its status, error, wall time,
worker and values (objectives, constraints' values and violations, each load case's values, as
JSON). A design's statistics are its row in `evaluations`, written once its samples are all in.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from cosim_opt.campaigns.cells import design_key, floats_of, floats_text
from cosim_opt.campaigns.proposals import Read, Write
from cosim_opt.errors import CosimOptError
from cosim_opt.problem.records import Evaluation


class SampleRecords:
    """The samples table of one run store, read and written through the store's read and write."""

    def __init__(self, read: Read, write: Write, path: Path) -> None:
        self.read, self.write, self.path = read, write, path

    def add_samples(self, evaluations: list[Evaluation]) -> None:
        """Samples' Evaluations (each x the row [x..., s]), in one transaction."""
        self.write(lambda: [(
            "INSERT OR REPLACE INTO samples (x_key, sample, status, error, seconds, worker, f, g, c, cases, "
            "finished_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (design_key(e.x[:-1]), int(e.x[-1]), e.status, e.error, e.seconds, e.worker, floats_text(e.f), floats_text(e.g),
             floats_text(e.c), json.dumps(e.cases) if e.cases else None, time.time())) for e in evaluations])

    def known_samples(self, X: np.ndarray, samples: int) -> dict[tuple[int, int], Evaluation]:
        """(row of X, sample) -> the sample's stored Evaluation, for the samples < `samples` stored."""
        keys: dict[str, list[int]] = {}
        for i, x in enumerate(np.asarray(X, dtype=float)):
            keys.setdefault(design_key(x), []).append(i)
        found = {}
        wanted = list(keys)
        for start in range(0, len(wanted), 500):
            chunk = wanted[start:start + 500]
            rows = self.read(f"SELECT x_key, sample, status, error, seconds, worker, f, g, c, cases FROM samples "
                             f"WHERE x_key IN ({','.join('?' * len(chunk))}) AND sample < ?", [*chunk, samples])
            for key, sample, status, error, seconds, worker, f, g, c, cases in rows:
                for i in keys[key]:
                    try:
                        found[(i, int(sample))] = Evaluation(
                            np.append(np.asarray(X[i], dtype=float), float(sample)), floats_of(f), status, error,
                            float(seconds), worker or "", floats_of(g), floats_of(c), json.loads(cases) if cases else {})
                    except (TypeError, ValueError) as e:
                        raise CosimOptError(f"{self.path} is damaged: sample {sample} of a design ({e}); delete its row "
                                      f"(sqlite3 {self.path} \"DELETE FROM samples WHERE x_key = '{key}' AND "
                                      f"sample = {sample}\") and resume simulates it again") from None
        return found

    def all_samples(self) -> list[tuple[str, int, Evaluation]]:
        """(design key, sample, its Evaluation without x) of every sample stored, in design and sample order."""
        rows = self.read("SELECT x_key, sample, status, error, seconds, worker, f, g, c, cases FROM samples "
                         "ORDER BY x_key, sample", ())
        return [(key, int(sample), Evaluation(np.empty(0), floats_of(f), status, error, float(seconds), worker or "",
                                              floats_of(g), floats_of(c), json.loads(cases) if cases else {}))
                for key, sample, status, error, seconds, worker, f, g, c, cases in rows]
