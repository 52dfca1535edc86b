"""Atomic file writes: a temporary file in the same folder, fsync, then `os.replace`.

An interrupted or failed write leaves the previous file (or none) in place, never a truncated one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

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


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically; the new file gets the old one's mode (or 0o666 − umask)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise MissionFileError(f"{path}: cannot write: folder {folder} does not exist")
    if path.is_dir():
        raise MissionFileError(f"{path}: cannot write: it is a folder")
    try:
        mode = path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    tmp_name = None
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp_name, mode)
        os.replace(tmp_name, path)
        tmp_name = None
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot write: {exc.strerror or exc}") from exc
    finally:
        if tmp_name is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp_name)
    _fsync_dir(folder)
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write `text` as UTF-8 (newlines as given, no translation) to `path` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def read_text(path: str | os.PathLike, what: str = "") -> str:
    """A file's UTF-8 text (a BOM is dropped); MissionFileError naming the file when it cannot be read."""
    from mission_planner.errors import MissionFileError

    path = Path(path)
    try:
        raw = path.read_bytes()
    except IsADirectoryError:
        raise MissionFileError(f"{path}: is a folder, not a mission file") from None
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MissionFileError(f"{path}: not UTF-8 text (byte {exc.start}){what}") from None
