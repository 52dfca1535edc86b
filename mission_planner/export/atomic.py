"""Atomic file writes: a temporary file in the same folder, fsync, then `os.replace`.

An interrupted or failed write leaves the previous file (or none) in place, never a truncated one.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
import stat
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows: stale temporary files are recognised by their age instead
    fcntl = None  # type: ignore[assignment]

from mission_planner.errors import MissionFileError


def _fsync_dir(folder: Path) -> None:
    """Flush the rename itself to disk where the platform allows opening a folder."""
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


NAME_MAX = 255  # bytes in one path component on the file systems the tool is used on (ext4, APFS, NTFS)
_TMP_SUFFIX = ".tmp"
_TMP_RANDOM = r"[a-z0-9_]{8}"  # what tempfile.mkstemp puts between prefix and suffix
STALE_TMP_AGE_S = 3600.0  # without file locks: a temporary file this old is taken as left by a killed write


@dataclass(frozen=True)
class OutputTarget:
    """Where a write goes: `path` (symlinks followed) and how: "replace" a regular file (or none) by
    renaming a temporary file over it, or write "through" to a character device or FIFO."""

    path: Path
    how: str
    mode: int


def _tmp_prefix(name: str) -> str:
    """`.NAME.` for the temporary files of target NAME; a digest where NAME is too long to carry."""
    prefix = f".{name}."
    if len((prefix + "x" * 8 + _TMP_SUFFIX).encode("utf-8", "surrogateescape")) > NAME_MAX:
        prefix = f".{hashlib.sha1(name.encode('utf-8', 'surrogateescape')).hexdigest()[:20]}."
    return prefix


_DESCRIPTOR_PATH = re.compile(r"/(dev/(stdout|stderr|fd/\d+)|proc/(self|thread-self|\d+)/fd/\d+)")


def _is_special_path(path: Path) -> bool:
    """/dev/stdout, /dev/fd/N, /proc/self/fd/N: names of an open descriptor (which may be a regular file the
    shell redirected to), written through and never renamed over."""
    return bool(_DESCRIPTOR_PATH.fullmatch(os.path.abspath(path)))


def _own_descriptor(path: Path) -> int | None:
    """N where `path` names this process's descriptor N (/dev/stdout, /dev/fd/N, /proc/self/fd/N)."""
    text = os.path.abspath(path)
    named = {"/dev/stdin": 0, "/dev/stdout": 1, "/dev/stderr": 2}
    if text in named:
        return named[text]
    m = re.fullmatch(r"/(?:dev|proc/self|proc/thread-self)/fd/(\d+)", text) or \
        re.fullmatch(rf"/proc/{os.getpid()}/fd/(\d+)", text)
    return int(m[1]) if m else None


def check_output_path(path: str | os.PathLike, make_folders: bool = False) -> OutputTarget:
    """Where `path` can be written, checked before any work: MissionFileError naming the path when its
    folder is missing or not writable, it names a folder (or ends in /), its name is too long, it is a
    symlink loop, or it exists as something that is neither a regular file nor a device/FIFO to write through."""
    text = os.fspath(path)
    if not text:
        raise MissionFileError("output: empty file name")
    if text.endswith(("/", os.sep)) or (os.altsep and text.endswith(os.altsep)):
        raise MissionFileError(f"{text}: cannot write: names a folder (trailing {text[-1]}); give a file name")
    path = Path(text)
    name_bytes = len(path.name.encode("utf-8", "surrogateescape"))
    if name_bytes > NAME_MAX:
        raise MissionFileError(f"{path.name[:40]}…: cannot write: the file name is {name_bytes} bytes, more than "
                               f"the {NAME_MAX} a file system allows")
    try:
        st = path.stat()
    except FileNotFoundError:
        st = None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise MissionFileError(f"{path}: cannot write: a symlink loop") from None
        if exc.errno == errno.ENAMETOOLONG:
            raise MissionFileError(f"{path}: cannot write: the path is too long") from None
        if exc.errno != errno.ENOENT:
            raise MissionFileError(f"{path}: cannot write: {exc.strerror or exc}") from None
        st = None
    if st is None and path.is_symlink():  # a dangling link: write its target, keep the link
        target = Path(os.path.realpath(path))
    elif st is not None and stat.S_ISREG(st.st_mode) and not _is_special_path(path):
        target = Path(os.path.realpath(path)) if path.is_symlink() else path
    else:
        target = path
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise MissionFileError(f"{path}: cannot write: it is a folder")
        if stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode) or (stat.S_ISREG(st.st_mode)
                                                                       and _is_special_path(path)):
            return OutputTarget(path, "through", 0)
        if not stat.S_ISREG(st.st_mode):
            kind = "a block device" if stat.S_ISBLK(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode) \
                else "not a regular file"
            raise MissionFileError(f"{path}: cannot write: it is {kind}; name a regular file")
    folder = target.parent if str(target.parent) else Path(".")
    if make_folders:  # the caller creates the missing folders: the nearest existing one must take them
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
        if folder.exists() and not folder.is_dir():
            raise MissionFileError(f"{path}: cannot write: {folder} is not a folder")
    if not folder.is_dir():
        raise MissionFileError(f"{path}: cannot write: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise MissionFileError(f"{path}: cannot write: folder {folder} is not writable")
    if st is not None:
        mode = st.st_mode & 0o7777
    else:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    return OutputTarget(target, "replace", mode)


def _lock(fd: int) -> bool:
    """An exclusive lock on `fd` without waiting (True), False when another process holds it; True where
    the platform has no flock."""
    if fcntl is None:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove `.NAME.xxxxxxxx.tmp` files of target `path` left by an earlier write that was killed (one
    still being written holds a lock on its file and is kept). Returns those removed."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    prefix = _tmp_prefix(path.name)
    pattern = re.compile(re.escape(prefix) + _TMP_RANDOM + re.escape(_TMP_SUFFIX))
    removed = []
    try:
        names = [n for n in os.listdir(folder) if n.startswith(prefix) and pattern.fullmatch(n)]
    except OSError:
        return removed
    for name in names:
        candidate = folder / name
        try:
            fd = os.open(candidate, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
        except OSError:
            continue
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                continue
            if fcntl is None:
                if time.time() - st.st_mtime < STALE_TMP_AGE_S:
                    continue
            elif not _lock(fd):
                continue
            os.unlink(candidate)
            removed.append(candidate)
        except OSError:
            continue
        finally:
            os.close(fd)
    return removed


def _write_through(target: OutputTarget, data: bytes) -> Path:
    """Write to a character device, FIFO or named descriptor as it is: appended, never truncated or renamed."""
    own = _own_descriptor(target.path)
    try:
        if own is not None:  # this process's stdout/stderr: its own file position, after what it printed
            import sys

            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(Exception):
                    stream.flush()
            fd = os.dup(own)
        else:
            fd = os.open(target.path, os.O_WRONLY | os.O_APPEND)
    except OSError as exc:
        raise MissionFileError(f"{target.path}: cannot write: {exc.strerror or exc}") from None
    try:
        view = memoryview(data)
        while view:
            written = os.write(fd, view)
            view = view[written:]
    except OSError as exc:
        raise MissionFileError(f"{target.path}: cannot write: {exc.strerror or exc}") from None
    finally:
        with contextlib.suppress(OSError):
            os.close(fd)
    return target.path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically; the new file gets the old one's mode (or 0o666 − umask).

    Only a regular file (or none) is replaced, through a symlink where `path` is one; a character device
    or FIFO (/dev/null, /dev/stdout, a pipe) is written through. Stale temporary files of the same
    target left by a killed earlier write are removed first."""
    given = Path(path)
    target = check_output_path(path)
    if target.how == "through":
        _write_through(target, data)
        return given
    path = target.path
    folder = path.parent if str(path.parent) else Path(".")
    remove_stale_temporaries(path)
    tmp_name = None
    fd = -1
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=_tmp_prefix(path.name), suffix=_TMP_SUFFIX, dir=folder)
        _lock(fd)  # held until the rename: a concurrent writer's clean-up leaves this file alone
        view = memoryview(data)
        while view:
            written = os.write(fd, view)
            view = view[written:]
        os.fsync(fd)
        os.chmod(tmp_name, target.mode)
        os.replace(tmp_name, path)
        tmp_name = None
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot write: {exc.strerror or exc}") from exc
    finally:
        if fd >= 0:
            with contextlib.suppress(OSError):
                os.close(fd)
        if tmp_name is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp_name)
    _fsync_dir(folder)
    return given


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write `text` as UTF-8 (newlines as given, no translation) to `path` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


MAX_INPUT_BYTES = 256 * 1024 * 1024  # a mission file, report or key: far above any real one
MAX_LOG_BYTES = 1024 * 1024 * 1024  # a flight log (.BIN of hours of flight at high rates)
MAX_SCENARIO_BYTES = 16 * 1024 * 1024  # a scenario is a few kB of TOML


def _mib(n: int) -> str:
    return f"{n / (1024 * 1024):.0f} MiB"


def stat_or_none(path: str | os.PathLike) -> os.stat_result | None:
    """os.stat of `path` (symlinks followed), or None where there is nothing the system can look up: missing,
    a name too long, a component that is not a folder, no permission, an embedded NUL. `Path.exists` and
    `is_file` raise on some of those (ENAMETOOLONG, on Python 3.11), so a user's path is looked up here."""
    try:
        return os.stat(path)
    except (OSError, ValueError):
        return None


def check_input_file(path: str | os.PathLike, max_bytes: int = MAX_INPUT_BYTES, what: str = "file",
                     error=MissionFileError) -> os.stat_result:
    """The stat of input `path`, a regular file of at most `max_bytes` (symlinks followed): `error` naming
    the file when it is missing, a folder, a symlink loop, a device, FIFO or socket (/dev/zero,
    /dev/urandom, a named pipe: use `-` for standard input where the command takes it), or too large."""
    path = Path(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ENOENT:
            raise error(f"{path}: cannot read: no such {what}") from None
        if exc.errno == errno.ELOOP:
            raise error(f"{path}: cannot read: a symlink loop") from None
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    return _check_input_stat(path, st, max_bytes, what, error)


def _check_input_stat(path: Path, st: os.stat_result, max_bytes: int, what: str, error) -> os.stat_result:
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{path}: is a folder, not a {what}")
    if not stat.S_ISREG(st.st_mode):
        kind = ("a character device" if stat.S_ISCHR(st.st_mode) else "a named pipe (FIFO)" if stat.S_ISFIFO(
            st.st_mode) else "a block device" if stat.S_ISBLK(st.st_mode) else "a socket" if stat.S_ISSOCK(
            st.st_mode) else "not a regular file")
        hint = "; give `-` to read standard input" if what == "mission file" else ""
        raise error(f"{path}: is {kind}, not a regular {what}{hint}")
    if st.st_size > max_bytes:
        raise error(f"{path}: is {_mib(st.st_size)}, more than the {_mib(max_bytes)} a {what} may be")
    return st


def read_input_bytes(path: str | os.PathLike, max_bytes: int = MAX_INPUT_BYTES, what: str = "file",
                     error=MissionFileError) -> bytes:
    """The bytes of input `path` (`-`: standard input), at most `max_bytes`, checked as `check_input_file`
    does on the file actually opened (a FIFO is never waited on)."""
    if os.fspath(path) == "-":
        import sys

        data = sys.stdin.buffer.read(max_bytes + 1)
        if len(data) > max_bytes:
            raise error(f"standard input: more than the {_mib(max_bytes)} a {what} may be")
        return data
    path = Path(path)
    check_input_file(path, max_bytes, what, error)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        _check_input_stat(path, os.fstat(fd), max_bytes, what, error)  # the file opened, not a swapped one
        chunks, size = [], 0
        while size <= max_bytes:
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if size > max_bytes:  # grew while read
        raise error(f"{path}: more than the {_mib(max_bytes)} a {what} may be")
    return b"".join(chunks)


def read_text(path: str | os.PathLike, what: str = "") -> str:
    """A file's UTF-8 text (a BOM is dropped; `-` reads standard input); MissionFileError naming the file
    when it cannot be read, is not a regular file or is larger than MAX_INPUT_BYTES."""
    raw = read_input_bytes(path, MAX_INPUT_BYTES, "mission file")
    name = "standard input" if os.fspath(path) == "-" else str(Path(path))
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MissionFileError(f"{name}: not UTF-8 text (byte {exc.start}){what}") from None
