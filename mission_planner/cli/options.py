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
