"""Files the project reads and writes: one guarded way to do each (issues 13, 28).

Writing: `atomic_output` (and atomic_write_bytes / atomic_write_json on it) writes a
temporary file beside the target and renames it over the target, so nothing the user
produced is ever half-written and no temporary file outlives a failure. It writes only
where it was asked: an output that exists and is not a regular file (a folder, a device
such as /dev/null, a FIFO, a socket) is refused, never replaced by a file, and so is one
under an existing file. `folder_lock` never follows a symbolic link.

Reading: `read_input` reads a user-named file only if it is a regular file and at most
a given size, opened non-blocking, so a FIFO cannot hang a command and /dev/zero cannot
exhaust memory.

`os_error_line` turns an OSError (a full or read-only disk, no permission) into the
one line the command line prints: the path and what to do.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import json
import math
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

# Far above any file this project writes (a pool.json of the P = 512 pools is ~1 MB, a
# network file ~1 MB), far below what would exhaust memory when read whole.
MAX_INPUT_BYTES = 64 << 20


class OutputError(ValueError):
    """An output path that must not be written: not a regular file, or under a file."""


class InputError(ValueError):
    """An input that is not a regular file, or too large to be one of ours."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _nearest_existing(path: Path) -> tuple[Path, os.stat_result | None]:
    """path, or its nearest ancestor that exists, with its stat (links followed)."""
    for p in (path, *path.parents):
        try:
            return p, os.stat(p)
        except (FileNotFoundError, NotADirectoryError):
            continue
    return path, None


def check_output_file(path: str | os.PathLike, what: str = "output") -> Path:
    """path as a file a command may create or replace, else OutputError: not empty, not
    an existing folder, device, FIFO or socket (renaming a file over one would destroy
    it), and not under an existing file."""
    if not str(path):
        raise OutputError(f"{what}: the file name is empty; give the file to write")
    p = Path(path)
    found, st = _nearest_existing(p)
    if st is not None and found == p:
        if stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{what} {p} is a directory; give a file name inside it")
        if not stat.S_ISREG(st.st_mode):
            raise OutputError(
                f"{what} {p} exists and is not a regular file (a device, FIFO or socket); "
                "STAR replaces the files it writes, so give the name of a file"
            )
    elif st is not None and not stat.S_ISDIR(st.st_mode):
        raise OutputError(f"{what} {p}: {found} is a file, not a folder; give another path")
    return p


def check_output_dir(path: str | os.PathLike, what: str = "output folder") -> Path:
    """path as a folder a command may create or write into, else OutputError: not
    empty (that would be the current folder: say "." for it), not an existing file,
    and not under one."""
    if not str(path):
        raise OutputError(f"{what}: the folder name is empty; give a folder ('.' for this one)")
    p = Path(path)
    found, st = _nearest_existing(p)
    if st is not None and not stat.S_ISDIR(st.st_mode):
        where = "is a file" if found == p else f"is under the file {found}"
        raise OutputError(f"{what} {p} {where}, not a folder; give another path")
    return p


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, what: str = "output") -> Iterator[Path]:
    """Yield a temporary file's path beside `path` (check_output_file checked, parent
    folders made) for the block to write; then fsync it, give it the usual permissions
    (0666 less the umask, not mkstemp's private 0600) and rename it over path.

    A reader sees the old file or the new one, never a mix; if the block or the rename
    fails, the temporary file is removed and path is as it was. An OSError names path.
    """
    path = check_output_file(path, what)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise _naming(exc, path) from None
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as exc:
        _unlink_quietly(tmp)
        raise _naming(exc, path) from None
    except BaseException:
        _unlink_quietly(tmp)
        raise


def probe_writable(folder: str | os.PathLike) -> None:
    """OSError naming folder (read-only, no permission, ...) unless a file can be made
    in it, or in its nearest existing ancestor while it does not exist yet: a command
    checks this before its work, not after. Nothing is left behind."""
    where, _ = _nearest_existing(Path(folder))
    try:
        fd, tmp = tempfile.mkstemp(prefix=".star-probe.", suffix=".tmp", dir=where)
    except OSError as exc:
        raise _naming(exc, Path(folder)) from None
    os.close(fd)
    _unlink_quietly(tmp)


def _unlink_quietly(path: str) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)


def _naming(exc: OSError, path: Path) -> OSError:
    """exc as the same OSError subclass naming the output path, not its temporary file
    (an error without an errno is kept as it is)."""
    if exc.errno is None:
        return exc
    return type(exc)(exc.errno, exc.strerror, str(path))


def atomic_write_bytes(path: str | os.PathLike, data: bytes, what: str = "output") -> Path:
    """Write data to path through atomic_output (see there)."""
    with atomic_output(path, what) as tmp, open(tmp, "wb") as f:
        f.write(data)
    return Path(path)


def _finite(obj: Any) -> Any:
    """obj with every NaN / inf float replaced by None (JSON has no such numbers)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """atomic_write_bytes of obj as indented JSON; a NaN or infinite number is written as
    null, never as the NaN / Infinity that strict JSON readers refuse."""
    # one space per level: the P = 512 pools' pool.json is 12% smaller than at two
    text = json.dumps(_finite(obj), indent=1, allow_nan=False)
    return atomic_write_bytes(path, (text + "\n").encode())


def sha256_file(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes (read_input: a regular file of at most
    MAX_INPUT_BYTES)."""
    return hashlib.sha256(read_input(path)).hexdigest()


def read_input(
    path: str | os.PathLike,
    what: str = "file",
    max_bytes: int = MAX_INPUT_BYTES,
    *,
    follow_links: bool = True,
    error: type[Exception] = InputError,
) -> bytes:
    """The bytes of the regular file at path, at most max_bytes; else `error` naming
    path (FileNotFoundError if there is none). Opened non-blocking, then checked with
    fstat before anything is read, so a FIFO, a device or an oversized file is refused
    at once; with follow_links False a symbolic link is refused too."""
    flags = os.O_RDONLY | os.O_NONBLOCK | (0 if follow_links else os.O_NOFOLLOW)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {path} not found") from None
    except OSError as exc:
        why = "is a symbolic link" if exc.errno == errno.ELOOP else f"cannot be opened ({exc})"
        raise error(f"{what} {path} {why}; give a plain file") from None
    st = os.fstat(fd)  # before fdopen, which refuses a folder with a bare errno message
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise error(f"{what} {path} is not a regular file (a folder, FIFO or device)")
    with os.fdopen(fd, "rb") as f:
        if st.st_size > max_bytes:
            raise error(f"{what} {path} is larger than {max_bytes} bytes: not a {what}")
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:  # it grew after fstat
        raise error(f"{what} {path} is larger than {max_bytes} bytes: not a {what}")
    return data


def load_npy(path: str | os.PathLike, what: str = "array file") -> Any:
    """The array of a .npy file (read_input's checks; no pickles), else InputError."""
    import numpy as np

    try:
        return np.load(io.BytesIO(read_input(path, what)), allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        why = "it holds objects, not numbers" if "allow_pickle" in str(exc) else str(exc)
        raise InputError(f"{what} {path} is not a readable .npy array ({why})") from None


# errno -> what the user can do about it
_OS_HINTS = {
    errno.ENOSPC: "free some space or write elsewhere",
    errno.EDQUOT: "free some space or write elsewhere",
    errno.EROFS: "the file system is read-only: write to a folder of yours",
    errno.EACCES: "no permission: write to a folder of yours, or ask its owner",
    errno.EPERM: "no permission: write to a folder of yours, or ask its owner",
    errno.ENAMETOOLONG: "use a shorter name",
}


def os_error_line(exc: OSError) -> str:
    """One line for an OSError: the path, what went wrong, and what to do."""
    where = f"{exc.filename}: " if exc.filename else ""
    hint = _OS_HINTS.get(exc.errno or 0)
    return f"{where}{exc.strerror or exc}" + (f"; {hint}" if hint else "")


class FolderBusyError(RuntimeError):
    """Another process holds the folder's write lock."""


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, what: str = "folder") -> Iterator[None]:
    """Hold an exclusive OS lock (flock) on `folder`/.star-lock while the block runs.

    A second writer is refused at once with FolderBusyError naming the holder's pid;
    the lock goes with the process, so a killed writer never leaves the folder locked.
    """
    import fcntl

    path = Path(folder) / ".star-lock"
    # O_NOFOLLOW: a .star-lock planted as a link must not make us truncate its target;
    # O_NONBLOCK: a FIFO in its place must not hang the open
    flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK
    try:
        fd = os.open(path, flags, 0o666 & ~_umask())
    except OSError as exc:
        if exc.errno != errno.ELOOP:
            raise _naming(exc, path) from None
        fd = -1
    if fd < 0 or not stat.S_ISREG(os.fstat(fd).st_mode):
        if fd >= 0:
            os.close(fd)
        raise OutputError(
            f"the lock file {path} is not a plain file (a link, FIFO or device); remove it "
            f"and run again (STAR makes it as a plain file)"
        )
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            raise FolderBusyError(
                f"another process (pid {holder}) is writing the {what} {folder}; wait for it "
                "to finish or use another folder"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)
