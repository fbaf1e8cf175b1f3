"""The run store's record of the asynchronous surrogate's proposals (optimisers.asynchronous),
table `proposals` of campaigns.schema: per proposal, how many evaluations it had been
told (the first of the evaluations table, by id: the order they arrived in), the designs
pending then, the designs it proposed, and the optimiser's state after the last proposal it
was saved at (the only state kept). A resume replays the proposals made since that state
from these records, so it proposes what the interrupted run did.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from cosim_opt.errors import CosimOptError
from cosim_opt.optimisers.protocol import Proposal

# the store's own reading and writing (campaigns.store.RunStore: one transaction per write, one
# message for a damaged or unwritable store), which it hands to the records below
Statements = Callable[[], list[tuple[str, Sequence[Any]]]]
Read = Callable[[str, Sequence[Any]], list[Any]]
Write = Callable[[Statements], None]


class Proposals:
    """The proposals table of one run store, read and written through the store's read and write."""

    def __init__(self, read: Read, write: Write, path: Path) -> None:
        self.read, self.write, self.path = read, write, path

    def add(self, proposal: Proposal, state: bytes | None) -> None:
        """One proposal as it was made, and the optimiser's state after it unless None."""
        rows = [json.dumps(np.asarray(X, dtype=float).tolist()) for X in (proposal.pending, proposal.designs)]
        # one state is kept: a new one clears the one before
        clear = [] if state is None else [("UPDATE proposals SET state = NULL WHERE state IS NOT NULL", ())]
        self.write(lambda: [*clear, ("INSERT OR REPLACE INTO proposals VALUES (?, ?, ?, ?, ?)",
                                     (proposal.number, proposal.told, *rows, state))])

    def all(self) -> list[Proposal]:
        """Every proposal stored, in order."""
        rows = self.read("SELECT number, told, pending, designs FROM proposals ORDER BY number", ())
        try:
            return [Proposal(int(number), int(told), _matrix(pending), _matrix(designs))
                    for number, told, pending, designs in rows]
        except (TypeError, ValueError) as e:
            raise CosimOptError(f"{self.path} is damaged: a proposal record ({e}); the run's proposals "
                                "cannot be replayed, so the run cannot be resumed (cosim-opt report still "
                                "reads its evaluations)") from None

    def last_state(self) -> tuple[int, bytes] | None:
        """(proposal number, the optimiser's state after it) of the last state saved."""
        rows = self.read("SELECT number, state FROM proposals WHERE state IS NOT NULL "
                         "ORDER BY number DESC LIMIT 1", ())
        return (int(rows[0][0]), bytes(rows[0][1])) if rows else None


def _matrix(text: str) -> np.ndarray:
    rows = json.loads(text)
    if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
        raise ValueError(f"{text[:40]!r} is not a list of designs")
    return np.array(rows, dtype=float).reshape(len(rows), -1) if rows else np.empty((0, 0))
