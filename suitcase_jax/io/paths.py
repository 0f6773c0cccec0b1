"""Output paths checked before any work: a bad path is an `UserError` naming it, nothing written.

`check_output_path` refuses an empty path, a path that is a directory, a path under a regular
file, and a place where no file can be created (probed by creating and removing a temporary file,
so that it also holds for root and read-only file systems).  Missing folders are allowed when
the caller creates them (``make_parents``), else refused.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..errors import UserError


def check_output_path(path: str | os.PathLike | None, what: str = "output", *,
                      make_parents: bool = False) -> Path:
    """Return ``path`` as a Path if a file can be written there; else raise `UserError`."""
    if path is None or not str(path).strip():
        raise UserError(f"{what} path {'' if path is None else str(path)!r} is empty: give a "
                        "file name")
    p = Path(path)
    shown = str(path)
    if p.is_dir():
        raise UserError(f"{what} path {shown!r} is a directory: give a file name inside it")
    parent = p.parent
    ancestor = parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        if ancestor.is_symlink():  # a dangling link: not a folder that can be made
            break
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise UserError(f"{what} path {shown!r} is under {str(ancestor)!r}, which is a file, "
                        "not a folder")
    if not ancestor.exists():
        raise UserError(f"{what} path {shown!r}: its folder {str(ancestor)!r} cannot be made")
    if ancestor != parent and not make_parents:
        raise UserError(f"{what} folder {str(parent)!r} does not exist (for {shown!r})")
    try:  # the only reliable test (root, read-only mounts, ACLs): create a file and remove it
        fd, probe = tempfile.mkstemp(prefix=".suitcase_probe_", dir=ancestor)
    except OSError as exc:
        where = "its folder" if ancestor == parent else "the folder it would be made in"
        raise UserError(f"cannot write {what} {shown!r}: {where} {str(ancestor)!r} is not "
                        f"writable ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)
    return p


def check_image_path(path, what: str) -> Path:
    """`check_output_path` plus a file extension that matplotlib can write."""
    p = check_output_path(path, what)
    from matplotlib.backend_bases import FigureCanvasBase

    kinds = FigureCanvasBase.get_supported_filetypes()
    ext = p.suffix[1:].lower()
    if ext not in kinds:
        raise UserError(f"{what} {str(path)!r}: unknown image type {ext or '(no extension)'!r}; "
                        f"use one of {', '.join(sorted(kinds))}")
    return p


ANIMATION_TYPES = {"gif": "Pillow", "mp4": "ffmpeg"}


def check_animation_path(path, what: str) -> Path:
    """`check_output_path` plus an animation type that can be written here: ``.gif`` (Pillow,
    always), ``.mp4`` only where matplotlib finds ffmpeg (else refused, naming .gif)."""
    p = check_output_path(path, what)
    ext = p.suffix[1:].lower()
    if ext not in ANIMATION_TYPES:
        raise UserError(f"{what} {str(path)!r}: unknown animation type "
                        f"{ext or '(no extension)'!r}; use .gif (Pillow) or .mp4 (needs ffmpeg)")
    if ext == "mp4":
        from matplotlib import animation

        if not animation.writers.is_available("ffmpeg"):
            raise UserError(f"{what} {str(path)!r}: writing .mp4 needs ffmpeg, which matplotlib "
                            "does not find (rcParams['animation.ffmpeg_path'] or PATH); write a "
                            ".gif instead")
    return p
