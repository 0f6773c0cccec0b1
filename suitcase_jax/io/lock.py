"""One writer per output: an exclusive lock on ``OUT.lock`` held for a whole run.

`output_lock(out)` takes an exclusive, non-blocking ``fcntl.flock`` on ``OUT.lock`` (beside the
output) and holds it until the block ends; a second run on the same output, in this process
or another, is refused at once with a `UserError` (one line, naming the output and the process
holding it) whatever its flags, before it looks at ``OUT`` or ``OUT.partial``.  Every
sub-command that writes an output (``run``, ``boundary``, ``fractions``) takes it before any
other check of the output, and removes or replaces ``OUT.partial`` only while holding it.

The lock file is removed when the run ends, while the lock is still held; a process that
locked a lock file which was removed meanwhile (it opened the old one just before) sees that
the path no longer names the file it locked and tries again, so two holders of one output
cannot exist.  A killed run leaves the lock file behind, unlocked: the kernel drops a dead
process's locks, and the next run takes it.  flock is advisory: it holds between runs of this
package (on NFS only where the server supports it), not against other programs.

Within one thread the lock is re-entrant: a function that takes it while its caller already
holds it for the same output (e.g. `fractions.write_fractions` under ``suitcase-jax
fractions``) goes on under the caller's lock.
"""

from __future__ import annotations

import contextlib
import errno
import os
import threading
from collections.abc import Iterator
from pathlib import Path

from ..errors import UserError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no flock; runs are not serialised
    fcntl = None  # type: ignore[assignment]

_HELD: dict[tuple[str, int], int] = {}  # (lock path, thread) -> depth, in this process
_GUARD = threading.Lock()


def lock_path(out: str | os.PathLike) -> Path:
    p = Path(out)
    return p.with_name(p.name + ".lock")


def _holder(fd: int) -> str:
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
    except OSError:
        return ""
    return f" (process {text})" if text.isdigit() else ""


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


@contextlib.contextmanager
def output_lock(out: str | os.PathLike, what: str = "output") -> Iterator[Path]:
    """Hold the exclusive lock of the output ``out`` for the ``with`` block (see the module)."""
    lp = lock_path(out)
    key = (os.path.abspath(lp), threading.get_ident())
    with _GUARD:
        if key in _HELD:
            _HELD[key] += 1
            reentered = True
        else:
            reentered = False
    if reentered:
        try:
            yield lp
        finally:
            with _GUARD:
                _HELD[key] -= 1
        return
    if fcntl is None:  # pragma: no cover
        yield lp
        return
    fd = _acquire(lp, out, what)
    with _GUARD:
        _HELD[key] = 1
    try:
        yield lp
    finally:
        with _GUARD:
            _HELD.pop(key, None)
        try:
            if _same_file(fd, lp):
                os.unlink(lp)  # while still holding it (see the module)
        except OSError:
            pass
        os.close(fd)


def _acquire(lp: Path, out, what: str) -> int:
    shown = str(out)
    for _ in range(20):
        try:
            fd = os.open(lp, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        except OSError as exc:
            raise UserError(
                f"cannot lock {what} {shown!r}: cannot create {str(lp)!r} ({exc.strerror or exc})"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            who = _holder(fd)
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise UserError(
                    f"{what} {shown!r} is being written by another run{who} "
                    f"(it holds {str(lp)!r}); wait for it to end, or stop it "
                    "first"
                ) from None
            raise UserError(
                f"cannot lock {what} {shown!r} with {str(lp)!r}: {exc.strerror or exc}"
            ) from None
        if not _same_file(fd, lp):  # removed (and maybe made again) since we opened it
            os.close(fd)
            continue
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        except OSError:
            pass  # the pid is only for the message
        return fd
    raise UserError(f"cannot lock {what} {shown!r}: {str(lp)!r} keeps being replaced")
