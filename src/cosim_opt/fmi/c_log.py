"""An FMU instance's log kept in C (master.c's fmi2_log / fmi3_log, given to the FMU at
instantiation as its logger): an FMU that logs every call, whatever categories it is told,
costs a count in C per message and no Python; its warnings and errors are formatted there
into a ring of the newest, which Python reads only when a design fails. Its OK messages are
counted, not kept: with logging off they are noise (--fmu-logging keeps fmpy's Python logger,
for the whole log)."""
from __future__ import annotations

import ctypes
from collections.abc import Iterator, Sequence
from typing import Any, overload

from cosim_opt.fmi.compiled import compiled_loop
from cosim_opt.fmi.plan import STATUS, status_label

KEPT = 64  # master.c's LOG_KEPT
WIDTH = 512  # master.c's LOG_WIDTH: a longer message is cut, ending in "..."


class CLog(Sequence[str]):
    """The messages held, oldest first, as "[ERROR] text" (read from C when looked at); free()
    it after the instance that logs into it."""

    def __init__(self, library: Any) -> None:
        self._library = library
        self.address: int = library.log_new()
        if not self.address:
            raise MemoryError("no memory for an FMU's log")
        self.fmi2_logger = ctypes.cast(library.fmi2_log, ctypes.c_void_p).value
        self.fmi3_logger = ctypes.cast(library.fmi3_log, ctypes.c_void_p).value

    def clear(self) -> None:
        self._library.log_clear(self.address)

    def counts(self) -> dict[str, int]:
        """Every message since the last clear() by status label ('OK', 'WARNING', ..., '?')."""
        found = {status_label(s): self._library.log_count(self.address, s) for s in range(len(STATUS) + 1)}
        return {label: n for label, n in found.items() if n}

    def messages(self) -> list[str]:
        kept = int(self._library.log_kept(self.address))
        text = ctypes.create_string_buffer(WIDTH)
        held = []
        for i in range(min(kept, KEPT)):
            status = self._library.log_message(self.address, i, text, WIDTH)
            held.append(f"[{status_label(status)}] {text.value.decode('utf-8', 'replace')}")
        if kept > KEPT:
            held.insert(0, f"[...] {kept - KEPT} earlier warnings and errors not kept")
        return held

    def __len__(self) -> int:
        kept = int(self._library.log_kept(self.address))
        return min(kept, KEPT) + (kept > KEPT)

    @overload
    def __getitem__(self, i: int) -> str: ...
    @overload
    def __getitem__(self, i: slice) -> list[str]: ...

    def __getitem__(self, i: int | slice) -> str | list[str]:
        return self.messages()[i]

    def __iter__(self) -> Iterator[str]:
        return iter(self.messages())

    def free(self) -> None:
        if self.address:
            self._library.log_free(self.address)
            self.address = 0


def c_log() -> CLog | None:
    """A new log in C, or None where master.c cannot be built (the FMU then logs into Python)."""
    library, _ = compiled_loop()
    return None if library is None else CLog(library)
