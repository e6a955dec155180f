"""Files written atomically: a temporary file beside the target, fsynced, then ``os.replace``.

Readers never see a partial file, and an interrupted write leaves the old file or the new one.
Used by every room that writes a user's file (datasets, models, policies, stores, figures).
"""

from __future__ import annotations

import contextlib
import functools
import os
import tempfile
from pathlib import Path


@functools.cache
def umask() -> int:
    """The process umask, read once; /proc first, since os.umask can only read it by setting it."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    # no /proc: set and restore at once; once, at the first write, in the main process
    old = os.umask(0o022)
    os.umask(old)
    return old


TEMP_EXTRA = len(".") + len(".") + 8 + len(".tmp")  # mkstemp's ".NAME.XXXXXXXX.tmp"
NAME_MAX = 255  # bytes of one file name on Linux file systems, unless pathconf says otherwise


def name_max(directory: Path) -> int:
    try:
        return int(os.pathconf(directory, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return NAME_MAX


def temp_prefix(path: Path) -> str:
    """``.NAME.`` for a temporary name beside ``path``, NAME cut (at a character) so that the
    temporary name is no longer than a file name may be: a legal 255-byte name stays legal."""
    room = name_max(path.parent) - TEMP_EXTRA
    raw = os.fsencode(path.name)
    if len(raw) > room:
        raw = raw[: max(room, 1)]
        while len(raw) > 1:
            try:
                raw.decode("utf-8")
                break
            except UnicodeDecodeError:
                raw = raw[:-1]
    return f".{os.fsdecode(raw)}."


def check_writable(path: Path, what: str = "") -> Path:
    """Refuse (one line) a file whose directory cannot take it (missing, read-only file
    system, no permission) before any work: nothing is created to find out."""
    from orl_cli.errors import OrlError

    path = Path(path)
    parent = path.parent
    label = f"{what} {path}" if what else str(path)
    if not parent.is_dir():
        raise OrlError(f"cannot write {label}: directory {parent} does not exist")
    if path.is_dir():
        raise OrlError(f"cannot write {label}: it is a directory; give a file name")
    if path.exists() and not path.is_file():
        raise OrlError(f"cannot write {label}: it is not a regular file; choose another name")
    size = len(os.fsencode(path.name))
    if size > name_max(parent):
        raise OrlError(
            f"cannot write {label}: the name has {size} bytes, more than a file name takes "
            f"({name_max(parent)}); give a shorter one"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        reason = "read-only file system" if _read_only(parent) else "permission denied"
        raise OrlError(f"cannot write {label}: {reason} in {parent}; choose another place")
    return path


def _read_only(directory: Path) -> bool:
    try:
        return bool(os.statvfs(directory).f_flag & os.ST_RDONLY)
    except (OSError, AttributeError):
        return False


def mkstemp_beside(path: Path) -> tuple[int, str]:
    """A temporary file next to ``path`` (for os.replace) with the mode open() would give it.

    mkstemp creates files 0600; results, reports and figures are meant to be shared like any
    other file, so the umask decides, as for a plain open().
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=temp_prefix(path), suffix=".tmp")
    # a filesystem that refuses chmod keeps 0600: safe, and no reason to fail the write
    with contextlib.suppress(OSError):
        os.chmod(tmp, 0o666 & ~umask())
    return fd, tmp


def fsync_dir(directory: Path) -> None:
    """Make a rename or an unlink in ``directory`` durable (as SQLite and git do)."""
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return  # a filesystem without directory handles: nothing more to do
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems refuse fsync on directories; the file's own fsync stands
    finally:
        os.close(fd)


def replace_durably(fd: int, tmp: str, path: Path, sync_dir: bool = True) -> None:
    """fsync the temporary file, rename it over ``path``, fsync the directory: an OS crash
    then leaves the old file or the new one under the real name, never an empty one (and,
    with ``sync_dir``, the rename itself survives it)."""
    os.fsync(fd)
    os.replace(tmp, path)
    if sync_dir:
        fsync_dir(path.parent)


def write_text_atomic(path: Path, text: str) -> None:
    """Write a text file through a temporary file beside it and os.replace (OSError on
    failure, with no temporary file left behind)."""
    path = Path(path)
    fd, tmp = mkstemp_beside(path)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            replace_durably(fh.fileno(), tmp, path)
    finally:  # gone after a successful replace; after a failure it must not be left behind
        Path(tmp).unlink(missing_ok=True)
