"""The run store's time responses (table `responses` of campaigns.schema): the report's
responses of the last front's designs and of the reference design, per load case, as the
JSON list of the FMU variables and the zlib of their float64 samples ('<f8'), one row of the
time grid per output, in that order. A design is named by its key (campaigns.store.design_key).
"""
from __future__ import annotations

import json
import zlib

import numpy as np

from cosim_opt.campaigns.proposals import Read, Write


class Responses:
    """The responses table of one run store, read and written through the store's read and write."""

    def __init__(self, read: Read, write: Write) -> None:
        self.read, self.write = read, write

    def add(self, key: str, responses: dict[str, np.ndarray], outputs: dict[str, list[str]]) -> None:
        """A design's time responses: load case -> one row of samples per name in outputs[case]."""
        self.write(lambda: [
            ("INSERT OR REPLACE INTO responses VALUES (?, ?, ?, ?)",
             (key, case, json.dumps(outputs[case]), zlib.compress(np.asarray(rows, "<f8").tobytes(), 6)))
            for case, rows in responses.items()])

    def of(self, keys: list[str], outputs: dict[str, list[str]]) -> dict[int, dict[str, np.ndarray]]:
        """Index of keys -> its stored time responses in every load case of outputs (a design
        that lacks one, or holds other outputs or a damaged cell, is not found: simulate it again)."""
        rows: dict[tuple[str, str], tuple[str, bytes]] = {}
        wanted = list(dict.fromkeys(keys))
        for start in range(0, len(wanted), 500):
            chunk = wanted[start:start + 500]
            for key, case, names, blob in self.read(
                    f"SELECT x_key, load_case, outputs, samples FROM responses "
                    f"WHERE x_key IN ({','.join('?' * len(chunk))})", chunk):
                rows[(key, case)] = (names, blob)
        found = {}
        for i, key in enumerate(keys):
            design = {}
            for case, names in outputs.items():
                samples = _samples(rows.get((key, case)), names)
                if samples is None:
                    break
                design[case] = samples
            else:
                found[i] = design
        return found

    def keep(self, keys: list[str]) -> None:
        """Drop the time responses of every design but these (the front has moved on): the table
        holds one front's."""
        self.write(lambda: [(f"DELETE FROM responses WHERE x_key NOT IN ({','.join('?' * len(keys))})",
                             keys)])


def _samples(row: tuple[str, bytes] | None, names: list[str]) -> np.ndarray | None:
    """One stored response's samples (rows: names), None if absent, of other outputs or damaged."""
    if row is None or row[0] != json.dumps(names):
        return None
    try:
        values = np.frombuffer(zlib.decompress(row[1]), dtype="<f8")
    except (zlib.error, TypeError, ValueError):
        return None
    if not names:
        return np.zeros((0, 0)) if values.size == 0 else None
    if values.size % len(names):
        return None
    return values.reshape(len(names), -1).astype(float)
