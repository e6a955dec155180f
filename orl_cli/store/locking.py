"""Advisory locks between orl processes that share a result store (POSIX record locks).

One lock file per store, ``DIR/.orl.lock``. Byte 0 guards the manifest (its read, change
and write). Every task has a byte of its own, at an offset hashed from (experiment, run id,
task key): the process that holds it computes and writes that task, and only it may delete
the task's temporary files. The kernel drops a process's locks when it dies (SIGKILL
included), so a crashed run never blocks the next one, and a lock is never stale.

POSIX record locks belong to a process, not to a file descriptor, and closing *any*
descriptor of the file drops them all; so each process opens a store's lock file once
(``LockFile.of``), counts what it holds, and closes the file only when it holds nothing.
Threads of one process share its locks: ``manifest`` also takes a thread lock.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import os
import threading
from pathlib import Path

from orl_cli.errors import OrlError

LOCK_NAME = ".orl.lock"
MANIFEST_BYTE = 0


class LockFile:
    """A store's lock file, opened once per process while it holds (or waits for) a lock."""

    _open: dict[str, LockFile] = {}
    _guard = threading.Lock()  # over every LockFile's counts and the registry

    def __init__(self, key: str, fd: int):
        self.key, self.fd = key, fd
        self.held: dict[int, int] = {}  # offset -> how many holders in this process
        self.waiting = 0  # acquires under way (the file must stay open for them)

    @classmethod
    def _of(cls, root: Path) -> LockFile:
        """The lock file of store ``root``, opened if needed (call with ``_guard`` held)."""
        path = Path(root) / LOCK_NAME
        key = os.path.realpath(path)
        lf = cls._open.get(key)
        if lf is None:
            flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | os.O_CLOEXEC
            try:
                fd = os.open(path, flags, 0o666)
            except OSError as exc:
                if exc.errno == errno.ELOOP:
                    raise OrlError(
                        f"{path} is a symbolic link: orl follows no link inside a result "
                        "store; remove it"
                    ) from None
                raise
            lf = cls._open[key] = cls(key, fd)
        return lf

    def _close_if_idle(self) -> None:
        if not self.held and not self.waiting:  # closing now drops no lock of ours
            os.close(self.fd)
            LockFile._open.pop(self.key, None)


def acquire(root: Path, offset: int, block: bool) -> bool:
    """Lock byte ``offset`` of store ``root``'s lock file for this process; False if another
    process holds it and ``block`` is off. Re-entrant within a process (counted)."""
    with LockFile._guard:
        lf = LockFile._of(root)
        if lf.held.get(offset):
            lf.held[offset] += 1
            return True
        lf.waiting += 1
    got = False
    try:
        cmd = fcntl.LOCK_EX if block else fcntl.LOCK_EX | fcntl.LOCK_NB
        try:
            fcntl.lockf(lf.fd, cmd, 1, offset)
            got = True
        except OSError as exc:
            if exc.errno not in (errno.EACCES, errno.EAGAIN):
                raise
    finally:
        with LockFile._guard:
            lf.waiting -= 1
            if got:
                lf.held[offset] = lf.held.get(offset, 0) + 1
            else:
                lf._close_if_idle()
    return got


def release(root: Path, offset: int) -> None:
    """Undo one ``acquire``; the byte is unlocked when this process's last holder lets go."""
    with LockFile._guard:
        lf = LockFile._open.get(os.path.realpath(Path(root) / LOCK_NAME))
        if lf is None or not lf.held.get(offset):
            return
        lf.held[offset] -= 1
        if lf.held[offset]:
            return
        del lf.held[offset]
        fcntl.lockf(lf.fd, fcntl.LOCK_UN, 1, offset)
        lf._close_if_idle()


_manifest_threads = threading.Lock()  # POSIX locks do not exclude threads of one process


@contextlib.contextmanager
def manifest_lock(root: Path):
    """Hold store ``root``'s manifest lock, waiting for other processes (and threads)."""
    with _manifest_threads:
        acquire(root, MANIFEST_BYTE, block=True)
        try:
            yield
        finally:
            release(root, MANIFEST_BYTE)


def task_offset(experiment: str, run_id: str, key) -> int:
    """The lock byte of one task (a key of integers): a hash, far above the manifest's byte 0."""
    name = f"{experiment}/{run_id}/" + "-".join(str(int(x)) for x in key)
    digest = hashlib.blake2b(name.encode(), digest_size=7)
    return 1 + int.from_bytes(digest.digest(), "big")
