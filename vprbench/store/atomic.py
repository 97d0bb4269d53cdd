"""Every file vprbench writes goes through here: atomic, collision-free, and clear about failures.

* :func:`atomic_write` — write to a unique temporary name in the target's folder, ``fsync``,
  then ``os.replace``: a reader (or a crash, or ``kill -9``) never sees half a file, and two
  processes writing the same entry never collide (the last complete write wins).
* :func:`derived_files` — inside it, :func:`atomic_write` still writes to a temporary name and
  renames, but fsyncs each folder written to once, at the end, instead of every file: for files
  regenerable from others (the report's pages, tables and figures; docs/architecture.md invariant 9).
* :class:`OutputError` — a write that cannot happen (read-only folder, a file where a folder
  should be, a full disk) becomes one line naming the path and the fix; the partial temporary
  file is removed.
* :func:`sha256_file` / :func:`sha256_bytes` — the one hashing helper.
* :func:`locked` — an inter-process lock (``filelock``) so that two runs sharing a cache do an
  expensive step (training, describing) once: the second waits and then reuses the result.
"""
from __future__ import annotations

import errno
import hashlib
import os
import secrets
import shutil
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import IO, Iterable, Iterator

from vprbench.errors import VprbenchError

#: Free space below which a run refuses to start (the run folder itself is small).
MIN_FREE_BYTES = 50 * 2**20


class OutputError(VprbenchError):
    """A file or folder vprbench must write cannot be written."""


def describe_os_error(exc: OSError, folder: Path | None = None) -> str:
    """A few words for an OS error. NumPy reports a short write without ``errno`` ("N requested
    and M written"): then the free space of ``folder`` tells whether the disk filled up."""
    if exc.errno is None:
        inner = exc.__cause__ or exc.__context__
        if isinstance(inner, OSError) and inner.errno is not None:
            return describe_os_error(inner)
        try:
            full = folder is not None and shutil.disk_usage(folder).free < 2**20
        except OSError:
            full = False
        if full or "No space left" in str(exc):
            return "the disk is full"
    if exc.errno == errno.ENOSPC:
        return "the disk is full"
    if exc.errno in (errno.EROFS,):
        return "the file system is read-only"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return "permission denied"
    if exc.errno in (errno.ENOTDIR, errno.EEXIST):
        return "a file stands where a folder should be"
    return exc.strerror or type(exc).__name__


#: The folders written to inside :func:`derived_files` (``None`` outside it: every file is fsynced).
_DEFERRED: ContextVar[set[Path] | None] = ContextVar("deferred_sync", default=None)


@contextmanager
def atomic_write(path: Path, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success it replaces ``path`` atomically.

    The file is fsynced before the rename, except inside :func:`derived_files` (then its folder is
    fsynced when that block ends).

    Raises:
        OutputError: the folder cannot be created or the file cannot be written (the
            temporary file is removed, ``path`` is left as it was).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        deferred = _DEFERRED.get()
        with open(tmp, mode) as fh:
            yield fh
            fh.flush()
            if deferred is None:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
        if deferred is not None:
            deferred.add(path.parent)
    except OSError as exc:
        _remove(tmp)
        raise write_error(path, exc) from None
    except BaseException:
        _remove(tmp)
        raise


@contextmanager
def derived_files() -> Iterator[set[Path]]:
    """Write regenerable files fast: inside the block, :func:`atomic_write` keeps the temporary name
    and the rename (a reader, or a crash of the process, sees the old file or the new one, never part
    of one) but skips the ``fsync`` of each file; when the block ends (also by an exception) each
    folder written to is fsynced once, which makes the renames durable. After a power cut before
    that, a file may be left empty or short where the file system does not write a replaced file's
    data before its rename (ext4's default ``auto_da_alloc`` and btrfs do): only for files that the
    same command writes again (docs/architecture.md invariant 9). Yields the set of folders written."""
    folders: set[Path] = set()
    token = _DEFERRED.set(folders)
    try:
        yield folders
    finally:
        _DEFERRED.reset(token)
        for folder in sorted(folders):
            sync_folder(folder)


def written_elsewhere(paths: Iterable[Path]) -> None:
    """Files that processes forked inside a :func:`derived_files` block wrote as it does (their copy
    of the block deferred the fsync): their folders are fsynced when this process's block ends.
    Outside a block nothing is deferred, and those processes fsynced each file themselves."""
    deferred = _DEFERRED.get()
    if deferred is not None:
        deferred.update(Path(p).parent for p in paths)


def sync_folder(folder: Path) -> None:
    """``fsync`` a folder (its entries: the files renamed into it); where the platform cannot open
    a folder (Windows) or the file system refuses, nothing."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_error(path: Path, exc: OSError) -> OutputError:
    """The one line for a failed write of ``path``: why, and that a rerun keeps the finished work."""
    return OutputError(f"cannot write {path}: {describe_os_error(exc, Path(path).parent)}; free space or choose a "
                       "writable folder, then rerun the same command (finished work is kept)")


def atomic_write_text(path: Path, text: str) -> None:
    with atomic_write(path, "w") as fh:
        fh.write(text)


def _remove(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    """SHA-256 of a file's content (hex)."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


@contextmanager
def locked(path: Path, *, timeout: float = -1) -> Iterator[None]:
    """Hold an inter-process lock on ``path`` (a ``.lock`` file beside it) while the block runs.

    Where the lock file cannot be created (a read-only cache), the block runs unlocked.
    """
    from filelock import FileLock

    lock_path = Path(path).with_name(Path(path).name + ".lock")
    try:
        lock_path.parent.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(lock_path), timeout=timeout)
        lock.acquire()
    except OSError:
        yield
        return
    try:
        yield
    finally:
        lock.release()


def _probe(folder: Path) -> None:
    """Create ``folder`` if missing and a file in it (removed again); raises ``OSError`` where it cannot."""
    folder.mkdir(parents=True, exist_ok=True)
    probe = folder / f".vprbench-write-test-{os.getpid()}-{secrets.token_hex(3)}"
    probe.write_bytes(b"")
    probe.unlink()


def check_writable_folder(folder: Path, what: str, flag: str) -> None:
    """Refuse, before work starts, a folder that cannot hold the run's files.

    Raises:
        OutputError: it is a file, cannot be created, is not writable, or has almost no space.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{what} {folder} is a file, not a folder; pass another {flag}")
    try:
        _probe(folder)
    except OSError as exc:
        raise OutputError(f"{what} {folder} cannot be written ({describe_os_error(exc)}); pass a writable {flag}") from None
    free = shutil.disk_usage(folder).free
    if free < MIN_FREE_BYTES:
        raise OutputError(f"{what} {folder} has only {free / 2**20:.1f} MiB free; free some space or pass another {flag}")


def folder_is_writable(folder: Path) -> bool:
    """True if files can be created in ``folder`` (created if missing)."""
    try:
        _probe(Path(folder))
        return True
    except OSError:
        return False


def file_digests(paths: list[Path], memo_dir: Path | None = None) -> list[str]:
    """SHA-256 of each file's content, reusing earlier hashes where the file is provably unchanged.

    A file counts as unchanged when its size, modification time, *change* time and inode all
    match the memo (``memo_dir/<hash of folder>.json``): replacing a file — even with one of
    the same name, size and a restored mtime (``cp -p``, ``rsync -t``) — changes its change time
    and inode, so it is hashed again. Without ``memo_dir`` every file is hashed.
    """
    import json

    paths = [Path(p) for p in paths]
    by_folder: dict[Path, list[int]] = {}
    for i, p in enumerate(paths):
        by_folder.setdefault(p.parent.resolve(), []).append(i)
    out = [""] * len(paths)
    for folder, indices in by_folder.items():
        memo_path = memo_dir / f"{sha256_bytes(str(folder).encode())[:24]}.json" if memo_dir else None
        memo: dict = {}
        if memo_path is not None and memo_path.is_file():
            try:
                memo = json.loads(memo_path.read_text())
            except (OSError, ValueError):
                memo = {}
        changed = False
        for i in indices:
            st = paths[i].stat()
            sig = [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]
            hit = memo.get(paths[i].name)
            if hit and hit[:4] == sig:
                out[i] = hit[4]
            else:
                out[i] = sha256_file(paths[i])
                memo[paths[i].name] = [*sig, out[i]]
                changed = True
        if changed and memo_path is not None and folder_is_writable(memo_path.parent):
            try:
                atomic_write_text(memo_path, json.dumps(memo))
            except OutputError:
                pass  # the memo only saves time
    return out
