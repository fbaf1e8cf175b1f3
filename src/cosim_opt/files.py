"""Files: content hashes, writes that are all or nothing, and stdout kept for a command's own output."""
from __future__ import annotations

import contextlib
import hashlib
import os
import sys
from pathlib import Path
from typing import Iterator


def sha256_of(path: str | Path) -> str:
    """The file's SHA-256, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside `path` to write to; renamed over `path` only if the block
    ends without error, so a reader (or a kill) never sees a half-written file."""
    path = Path(path)
    partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        yield partial
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def remove_stale_partials(folder: str | Path) -> list[Path]:
    """Remove the partial files that killed writers left in folder (those of a live process stay),
    and say which were removed."""
    removed = []
    for partial in Path(folder).glob(".*.*.partial"):
        pid = partial.name.rsplit(".", 2)[-2]
        # this process writes none of them yet: one of its pid is a leftover of an earlier process
        if pid.isdigit() and (int(pid) == os.getpid() or not process_alive(int(pid))):
            partial.unlink(missing_ok=True)
            removed.append(partial)
    return removed


def process_alive(pid: int) -> bool:
    """Is a process of that pid running (another user's counts)?"""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return True


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write path whole or not at all."""
    with atomic_path(path) as partial:
        if isinstance(data, str):
            partial.write_text(data, encoding="utf-8")
        else:
            partial.write_bytes(data)


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """What anything writes to stdout meanwhile goes to stderr: a user's function's print, an
    FMU's printf (file descriptor 1 and C's buffer of it too), a child process's output."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        import ctypes
        try:
            ctypes.CDLL(None).fflush(None)  # what C code printed, before its descriptor is stdout again
        except (OSError, AttributeError, TypeError):  # no C library to ask (Windows)
            pass
        os.dup2(saved, 1)
        os.close(saved)
