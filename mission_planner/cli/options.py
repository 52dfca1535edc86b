"""Option types shared by the commands."""

from __future__ import annotations

import math

import click


class FiniteRange(click.FloatRange):
    """A float in [min, max] that is a real number: NaN and ±inf are refused (click's FloatRange lets
    NaN through, since every comparison with it is false)."""

    name = "finite float range"

    def convert(self, value, param, ctx):
        rv = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return super().convert(rv, param, ctx)


class OutputFile(click.Path):
    """A file the command will write, checked when the command line is read, before any work (a plan,
    a connection): its folder exists and is writable, it is not a folder nor ends in `/`, its name fits
    the file system; a character device or FIFO (/dev/null, /dev/stdout) is written through."""

    name = "output file"

    def __init__(self, make_folders: bool = False, **kwargs):
        kwargs.setdefault("dir_okay", False)
        super().__init__(**kwargs)
        self.make_folders = make_folders  # the command creates missing folders of the path

    def convert(self, value, param, ctx):
        import os

        from mission_planner.errors import MissionFileError
        from mission_planner.export.atomic import check_output_path

        text = os.fspath(value)
        try:
            check_output_path(text, self.make_folders)  # before click's Path, which would drop a trailing slash
        except MissionFileError as exc:
            self.fail(str(exc), param, ctx)
        return super().convert(value, param, ctx)


class OutputFolder(click.Path):
    """A folder the command will write into (created when missing), checked when the command line is read:
    it is a folder (or missing, and the nearest existing folder above it is one) and a file or folder can
    actually be created there: a probe, removed at once, since the permission bits do not bind root and
    /proc, /sys or a read-only mount refuse what they appear to allow."""

    name = "output folder"

    def __init__(self, **kwargs):
        kwargs.setdefault("file_okay", False)
        super().__init__(**kwargs)

    def convert(self, value, param, ctx):
        import os
        import tempfile
        from pathlib import Path

        path = Path(os.fspath(value))
        folder = path
        while not folder.exists() and folder != folder.parent:
            if folder.is_symlink():
                self.fail(f"{path}: cannot write: {folder} is a dangling symlink", param, ctx)
            folder = folder.parent
        if not folder.is_dir():
            self.fail(f"{path}: cannot write: {folder} is not a folder", param, ctx)
        try:
            if folder == path:
                probe = tempfile.NamedTemporaryFile(dir=folder, prefix=".probe.")
                probe.close()
            else:
                os.rmdir(tempfile.mkdtemp(dir=folder, prefix=".probe."))
        except OSError as exc:
            what = "write in" if folder == path else "create a folder in"
            self.fail(f"{path}: cannot {what} {folder}: {exc.strerror or exc}", param, ctx)
        return super().convert(value, param, ctx)
