"""Paths checked before any work: a bad path is an `UserError` naming it, nothing written.

`check_output_path` refuses an empty path, a path with a NUL character, a path that is a
directory, a path under a regular file, and a place where no file can be created (probed by
creating and removing a temporary file, so that it also holds for root and read-only file
systems).  Missing folders are allowed when the caller creates them (``make_parents``), else
refused.  `check_input_file` refuses a missing file, a NUL in the name, and anything that is
not a regular file (a folder, a FIFO, a device: opening a FIFO would wait for a writer).
`os_cause` is the one-line cause of an `OSError` (errno name and text, also from h5py's long
messages).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..errors import UserError


def check_output_path(
    path: str | os.PathLike | None, what: str = "output", *, make_parents: bool = False
) -> Path:
    """Return ``path`` as a Path if a file can be written there; else raise `UserError`."""
    if path is None or not str(path).strip():
        raise UserError(
            f"{what} path {'' if path is None else str(path)!r} is empty: give a file name"
        )
    p = Path(path)
    shown = str(path)
    check_no_nul(shown, what)
    if p.is_dir():
        raise UserError(f"{what} path {shown!r} is a directory: give a file name inside it")
    parent = p.parent
    ancestor = parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        if ancestor.is_symlink():  # a dangling link: not a folder that can be made
            break
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise UserError(
            f"{what} path {shown!r} is under {str(ancestor)!r}, which is a file, not a folder"
        )
    if not ancestor.exists():
        raise UserError(f"{what} path {shown!r}: its folder {str(ancestor)!r} cannot be made")
    if ancestor != parent and not make_parents:
        raise UserError(f"{what} folder {str(parent)!r} does not exist (for {shown!r})")
    try:  # the only reliable test (root, read-only mounts, ACLs): create a file and remove it
        fd, probe = tempfile.mkstemp(prefix=".suitcase_probe_", dir=ancestor)
    except OSError as exc:
        where = "its folder" if ancestor == parent else "the folder it would be made in"
        raise UserError(
            f"cannot write {what} {shown!r}: {where} {str(ancestor)!r} is not "
            f"writable ({exc.strerror or exc})"
        ) from None
    os.close(fd)
    os.unlink(probe)
    return p


def check_no_nul(text: str, what: str) -> None:
    """A NUL in a path would cut the name short in C (HDF5 would write to the part before it)."""
    if "\0" in text:
        raise UserError(f"{what} path {text!r} contains a NUL character")


def check_input_file(path: str | os.PathLike, what: str = "file") -> Path:
    """``path`` as a Path if it names an existing regular file; else a `UserError`."""
    import stat

    shown = os.fspath(path)
    if not isinstance(shown, str):
        shown = os.fsdecode(shown)
    check_no_nul(shown, what)
    try:
        st = os.stat(shown)
    except FileNotFoundError:
        raise UserError(f"{what} {shown!r} does not exist") from None
    except OSError as exc:
        raise UserError(f"cannot read {what} {shown!r}: {os_cause(exc)}") from None
    if stat.S_ISDIR(st.st_mode):
        raise UserError(f"{what} {shown!r} is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        kind = (
            "a FIFO (named pipe)"
            if stat.S_ISFIFO(st.st_mode)
            else "a socket"
            if stat.S_ISSOCK(st.st_mode)
            else "a device"
        )
        raise UserError(f"{what} {shown!r} is {kind}, not a regular file")
    return Path(shown)


def errno_of(exc: BaseException) -> int | None:
    """The errno of an OSError, or the one inside h5py's message (``errno = 28``)."""
    import re

    code = getattr(exc, "errno", None)
    if not isinstance(code, int) or code <= 0:
        m = re.search(r"errno = (\d+)", str(exc))
        code = int(m.group(1)) if m else None
    return code if isinstance(code, int) and code > 0 else None


def os_cause(exc: BaseException) -> str:
    """The cause of an OSError in one line: ``No space left on device (ENOSPC)``.  h5py's
    messages carry the errno inside a long text (``errno = 28, error message = ...``)."""
    import errno as _errno

    code = errno_of(exc)
    if code is not None:
        name = _errno.errorcode.get(code, str(code))
        return f"{os.strerror(code)} ({name})"
    text = " ".join(str(exc).split())
    return text[:300] + ("..." if len(text) > 300 else "")


def check_image_path(path, what: str) -> Path:
    """`check_output_path` plus a file extension that matplotlib can write."""
    p = check_output_path(path, what)
    from matplotlib.backend_bases import FigureCanvasBase

    kinds = FigureCanvasBase.get_supported_filetypes()
    ext = p.suffix[1:].lower()
    if ext not in kinds:
        raise UserError(
            f"{what} {str(path)!r}: unknown image type {ext or '(no extension)'!r}; "
            f"use one of {', '.join(sorted(kinds))}"
        )
    return p


ANIMATION_TYPES = {"gif": "Pillow", "mp4": "ffmpeg"}


def check_animation_path(path, what: str) -> Path:
    """`check_output_path` plus an animation type that can be written here: ``.gif`` (Pillow,
    always), ``.mp4`` only where matplotlib finds ffmpeg (else refused, naming .gif)."""
    p = check_output_path(path, what)
    ext = p.suffix[1:].lower()
    if ext not in ANIMATION_TYPES:
        raise UserError(
            f"{what} {str(path)!r}: unknown animation type "
            f"{ext or '(no extension)'!r}; use .gif (Pillow) or .mp4 (needs ffmpeg)"
        )
    if ext == "mp4":
        from matplotlib import animation

        if not animation.writers.is_available("ffmpeg"):
            raise UserError(
                f"{what} {str(path)!r}: writing .mp4 needs ffmpeg, which matplotlib "
                "does not find (rcParams['animation.ffmpeg_path'] or PATH); write a "
                ".gif instead"
            )
    return p
