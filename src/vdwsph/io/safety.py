"""Guards around run files and checkpoints: one writer per run file, no silent replacement.

- :class:`RunLock`: an exclusive ``flock`` on a lock file beside the run file
  (``run.h5.lock``, holding the writer's process id), so that a second writer
  of the same run file is refused with the process id of the first.  The lock
  is the kernel's: it ends with the process however it ends, so a lock file
  left by a killed run does not block the next one.
- :func:`is_run_file` / :func:`is_checkpoint`: whether an existing file is one
  that vdwsph wrote (only those are ever replaced).
- :func:`remove_leftovers`: the temporary files a run killed while writing a
  checkpoint (or repairing a run file) leaves behind.

The errors are :class:`RunFileError` (a run file or checkpoint that must not be
used as asked: ``sph-run`` exit status 2) and its subclasses.
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import socket
from pathlib import Path

import h5py

__all__ = ["RunFileError", "CheckpointError", "LockedError", "RunLock", "lock_path",
           "lock_holder", "is_run_file", "is_checkpoint", "remove_leftovers", "new_file_mode",
           "ensure_space", "SPACE_MARGIN", "truncation"]


class RunFileError(ValueError):
    """A run file or checkpoint that cannot be used as asked (the message says why)."""


class CheckpointError(RunFileError):
    """A checkpoint that is damaged, truncated or not a checkpoint at all."""


class LockedError(RunFileError):
    """The run file is being written by another process."""


def lock_path(run_path: str | os.PathLike[str]) -> Path:
    """The lock file of a run file: ``<run file>.lock`` beside it."""
    p = Path(run_path)
    return p.with_name(p.name + ".lock")


def _holder_text(fd: int) -> str:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 200).decode(errors="replace").strip()
    except OSError:
        text = ""
    return text or "an unknown process"


class RunLock:
    """Exclusive lock of one run file, held by this process until :meth:`release`.

    Locks taken through separate :class:`RunLock` objects exclude each other
    also within one process (``flock`` locks belong to the open file), so two
    threads cannot write one run file either.
    """

    def __init__(self, run_path: str | os.PathLike[str]) -> None:
        self.run_path = Path(run_path)
        self.path = lock_path(run_path)
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def acquire(self) -> RunLock:
        """Take the lock or raise :class:`LockedError` naming the process that holds it."""
        if self._fd is not None:
            return self
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as err:
                holder = _holder_text(fd)
                os.close(fd)
                if err.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise
                raise LockedError(
                    f"{self.run_path} is being written by {holder} (lock file {self.path}); "
                    "wait for that run to end or stop it, or choose another output file"
                ) from None
            # The previous holder removes the lock file on release: if it did so between
            # our open and flock, we hold a lock on a file nobody else sees; take it anew.
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"process {os.getpid()} on {socket.gethostname()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        """Remove the lock file and drop the lock (nothing if not held)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            self.path.unlink(missing_ok=True)
        finally:
            os.close(fd)

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def lock_holder(run_path: str | os.PathLike[str]) -> str | None:
    """Who holds the lock of ``run_path`` now (its lock file text), or None if nobody."""
    path = lock_path(run_path)
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return _holder_text(fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _open_read(path: Path) -> h5py.File:
    try:
        return h5py.File(path, "r", libver="latest", swmr=True)
    except OSError:
        return h5py.File(path, "r")


def truncation(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` is a cut-off HDF5 file (shorter than its superblock says), or None.

    Such a file must not be copied or continued: HDF5 may loop for ever on it.
    """
    try:
        h5py.File(path, "r").close()
    except OSError as err:
        text = str(err)
        if "truncated file" in text:
            found = re.search(r"eof = (\d+).*stored_eof = (\d+)", text)
            sizes = (f" ({found.group(1)} bytes on disk, {found.group(2)} written)"
                     if found else "")
            return f"{path}: the file is truncated{sizes}"
    return None


def is_run_file(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is an HDF5 run file that vdwsph wrote (creator attribute)."""
    path = Path(path)
    if not path.is_file():
        return False
    try:
        with _open_read(path) as f:
            return f.attrs.get("creator") == "vdwsph" and "particles" in f
    except (OSError, KeyError):
        return False


def is_checkpoint(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is an HDF5 file that vdwsph wrote as a checkpoint (format attribute)."""
    path = Path(path)
    if not path.is_file():
        return False
    try:
        with h5py.File(path, "r") as f:
            return str(f.attrs.get("format", "")).startswith("vdwsph-checkpoint")
    except (OSError, KeyError):
        return False


def remove_leftovers(*paths: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files of interrupted writes of ``paths``; returns those removed.

    Only call while holding the run's lock: a running writer's temporary file
    looks the same.
    """
    removed = []
    for p in map(Path, paths):
        for pattern in (f".{p.name}.*.tmp", f"{p.name}*.tmp"):
            for tmp in p.parent.glob(pattern):
                try:
                    tmp.unlink()
                    removed.append(tmp)
                except OSError:
                    pass
    return removed


def new_file_mode(replacing: str | os.PathLike[str] | None = None) -> int:
    """Permission bits for a file about to replace ``replacing``: its own if it exists,
    otherwise 0666 less the process umask (what ``open`` would give)."""
    if replacing is not None:
        try:
            return os.stat(replacing).st_mode & 0o7777
        except OSError:
            pass
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


SPACE_MARGIN = 256 * 1024
"""Bytes kept free beyond a write, for the HDF5 metadata written when the file is closed."""


def ensure_space(path: str | os.PathLike[str], nbytes: int, current: int | None = None) -> None:
    """Raise ``OSError`` (ENOSPC or EFBIG) *before* writing ``nbytes`` more to ``path`` if the
    disk or the process's file-size limit (``ulimit -f``) would not take them.

    HDF5 copes badly with a write that fails half-way (the file may not close
    again), so a run checks first and stops with the file intact.  ``current``
    is the file's size now (default: looked up).
    """
    import resource

    path = Path(path)
    need = int(nbytes) + SPACE_MARGIN
    if current is None:
        try:
            current = path.stat().st_size
        except OSError:
            current = 0
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    if soft != resource.RLIM_INFINITY and current + need > soft:
        raise OSError(errno.EFBIG, f"{os.strerror(errno.EFBIG)} (the file size limit, "
                      f"ulimit -f, is {soft} bytes)", str(path))
    try:
        st = os.statvfs(path.parent if not path.is_dir() else path)
    except OSError:
        return
    if st.f_bavail * st.f_frsize < need:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
