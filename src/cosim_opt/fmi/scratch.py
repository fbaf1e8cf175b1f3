"""Where FMUs are unpacked: one folder per process, <temp>/cosim-opt-<pid>, removed with its
last FMU or at exit; the folders of processes that died without cleaning up (a kill, SIGKILL
included) are found by their dead pid and removed when the next process makes its own."""
from __future__ import annotations

import atexit
import os
import re
import shutil
import tempfile
import time
import zipfile
from pathlib import Path

from cosim_opt.errors import FmuError
from cosim_opt.files import process_alive

_FOLDER = re.compile(r"cosim-opt-(\d+)$")
_mine: Path | None = None
_ending = False  # set by remove_own_folder_at_end: nothing is unpacked any more


def remove_stale_folders() -> None:
    """Delete the unpacking folders of processes that no longer run."""
    root = Path(tempfile.gettempdir())
    try:
        entries = list(root.iterdir())
    except OSError:
        return
    for entry in entries:
        match = _FOLDER.match(entry.name)
        if match and int(match.group(1)) != os.getpid() and not process_alive(int(match.group(1))):
            shutil.rmtree(entry, ignore_errors=True)


def remove_own_folder() -> None:
    """Delete this process's unpacking folder now (at exit it goes anyway; os._exit skips that)."""
    global _mine
    if _mine is not None and _mine.name == _own_folder().name:  # not a forked child's copy
        shutil.rmtree(_mine, ignore_errors=True)
        _mine = None


def remove_own_folder_at_end() -> None:
    """For a process about to end with os._exit from another thread than the one that unpacks
    (atexit skipped): from now on nothing is unpacked (unpack stops before its next file), and
    its folder is removed; again once the file being written when it stopped is done."""
    global _ending
    _ending = True
    for _ in range(2):
        shutil.rmtree(_own_folder(), ignore_errors=True)
        time.sleep(0.05)


def _own_folder() -> Path:
    return Path(tempfile.gettempdir()) / f"cosim-opt-{os.getpid()}"


def _refuse_if_ending() -> None:
    if _ending:
        raise FmuError("this process is ending (its parent is gone): it unpacks no FMU")


def process_folder() -> Path:
    """This process's unpacking folder, made on first use (after removing stale ones)."""
    global _mine
    _refuse_if_ending()
    folder = _own_folder()
    if _mine != folder:  # the first use in this process
        remove_stale_folders()
        shutil.rmtree(folder, ignore_errors=True)  # a dead process's, whose pid this one reuses
        if _mine is None:
            atexit.register(remove_own_folder)
        _mine = folder
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def unpack(path: Path, into: Path | None = None) -> Path:
    """Extract the FMU (already checked by model.check_archive) into a new folder of `into`
    (default: this process's folder); a file that cannot be written is named, with what to do."""
    try:
        folder = Path(tempfile.mkdtemp(prefix=f"{path.stem}-", dir=into or process_folder()))
    except FileNotFoundError:  # the process folder went with its last FMU (discard) just now
        folder = Path(tempfile.mkdtemp(prefix=f"{path.stem}-", dir=into or process_folder()))
    with zipfile.ZipFile(path) as archive:
        for member in archive.infolist():
            _refuse_if_ending()
            try:
                archive.extract(member, folder)
            except OSError as e:
                shutil.rmtree(folder, ignore_errors=True)
                if e.errno == 27:  # EFBIG: the process's file-size limit (RLIMIT_FSIZE)
                    advice = (f"the file-size limit of this process (ulimit -f) is below its {member.file_size} "
                              "bytes: raise it (ulimit -f unlimited)")
                elif e.errno == 28:  # ENOSPC
                    advice = "the disk is full: free space there, or set TMPDIR to a folder on another disk"
                else:
                    advice = "set TMPDIR to a writable folder"
                raise FmuError(f"cannot unpack {path.name}: writing {member.filename} into {folder.parent} "
                               f"failed ({e.strerror or e}); {advice}") from None
    return folder


def discard(folder: Path) -> None:
    """Delete an unpacked FMU, and this process's folder with it once that is empty."""
    shutil.rmtree(folder, ignore_errors=True)
    if folder.parent.name == _own_folder().name:
        try:
            folder.parent.rmdir()
        except OSError:
            pass  # another FMU is still unpacked there
