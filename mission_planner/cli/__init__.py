"""`mission-planner` command line: one click group, one module per stage of the data flow.

Each module in this package defines click commands and lists them in `COMMANDS`; heavy imports
(rasterio, matplotlib, pymavlink) happen inside the commands so that `--help` stays fast.
"""

from __future__ import annotations

import contextlib
import errno
import importlib
import os
import sys

import click

from mission_planner import __version__
from mission_planner.errors import EXIT_INTERRUPTED, EXIT_STATUSES, MissionPlannerError

# Modules that contribute commands, in the order of the data flow.
COMMAND_MODULES = ["dem", "plan", "check", "export", "mavlink", "fly", "validate", "bench"]


def one_line(text: str) -> str:
    """`text` as one line: newlines and other control characters (a file name can hold them) escaped."""
    return "".join(ch if ch == "\t" or ch.isprintable() else ascii(ch)[1:-1] for ch in str(text).strip())


def usage_error_line(exc: click.ClickException) -> str:
    """A click usage error (bad option value, missing argument, unknown command) as one `error:` line:
    the message, then the usage and the --help hint that click prints on lines of their own."""
    line = f"error: {one_line(' '.join(exc.format_message().split()))}"
    ctx = getattr(exc, "ctx", None)
    if ctx is not None:
        hint = []
        with contextlib.suppress(Exception):
            hint.append(" ".join(ctx.get_usage().split()))
        if ctx.command.get_help_option(ctx) is not None:
            hint.append(f"try '{ctx.command_path} {max(ctx.command.get_help_option_names(ctx), key=len)}'")
        if hint:
            line += f" ({'; '.join(hint)})"
    return line


def _usage_failure(exc: click.ClickException):
    if isinstance(exc, click.exceptions.NoArgsIsHelpError):  # a bare command: click prints its help
        raise exc
    click.echo(usage_error_line(exc), err=True)
    sys.exit(exc.exit_code)


def _stdout_broken(exc: OSError) -> bool:
    """Whether `exc` came from writing standard output (a full disk, a closed pipe): click.echo to stdout
    failed. Standard output is then pointed at the null device so that the interpreter's last flush does
    not print a traceback of its own."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    if tb is None:
        return False
    stream = tb.tb_frame.f_locals.get("file") if tb.tb_frame.f_code.co_name in ("echo", "flush", "write") else None
    try:
        is_stdout = stream is not None and (stream is sys.stdout or stream.fileno() == 1)
    except Exception:
        is_stdout = False
    if not is_stdout:
        return False
    with contextlib.suppress(Exception):
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)
    return True


def _output_failure(exc: OSError):
    if not _stdout_broken(exc):
        raise exc
    if exc.errno == errno.EPIPE:  # the reader went away (`| head`): not a mistake, nothing to say
        sys.exit(1)
    click.echo(f"error: cannot write to standard output: {exc.strerror or exc}", err=True)
    sys.exit(2)


class _Group(click.Group):
    """Turns a user error anywhere below into one line on stderr and its exit status (2): errors of
    the tool (MissionPlannerError) and click's usage errors alike, which click itself prints as a usage
    line, a hint line, a blank line and an `Error:` line."""

    def make_context(self, info_name, args, parent=None, **extra):
        try:  # the group's own options and arguments (`mission-planner --bogus`)
            return super().make_context(info_name, args, parent=parent, **extra)
        except click.ClickException as exc:
            _usage_failure(exc)
        except OSError as exc:  # --help, --version into a full disk
            _output_failure(exc)
        except KeyboardInterrupt:  # Ctrl-C while the command line is read (click would say "Aborted!", exit 1)
            click.echo("interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except MissionPlannerError as exc:
            click.echo(f"error: {one_line(exc)}", err=True)
            sys.exit(exc.exit_code)
        except click.ClickException as exc:  # a subcommand's options and arguments, or raised in its body
            _usage_failure(exc)
        except OSError as exc:
            _output_failure(exc)
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)


EXIT_STATUS_HELP = "\b\nExit status:\n" + "\n".join(f"  {code:>3}  {text}" for code, text in EXIT_STATUSES.items())


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]}, epilog=EXIT_STATUS_HELP)
@click.version_option(__version__, prog_name="mission-planner")
@click.option("--offline", is_flag=True, help="Never download DEM tiles: a scenario with dem = "
              "\"copernicus:auto\" uses the tile cache and names the tiles missing from it "
              "(also $MISSION_PLANNER_OFFLINE=1).")
def main(offline: bool) -> None:
    """Terrain- and threat-aware route planning for fixed-wing UAVs (PX4, ArduPilot).

    Typical flow: `plan` a scenario into a QGroundControl .plan, `check` and `profile` it,
    `export` to other formats, `upload` it over MAVLink, `fly` it in SITL, `validate` the log.
    Terrain for anywhere: `dem fetch` (or [terrain] dem = "copernicus:auto" in the scenario).
    """
    if offline:
        import os

        from mission_planner.terrain.fetch import OFFLINE_ENV

        os.environ[OFFLINE_ENV] = "1"


for _name in COMMAND_MODULES:  # a name missing here is an ImportError at start-up, never a silently lost command
    _module = importlib.import_module(f"mission_planner.cli.{_name}")
    for _command in _module.COMMANDS:
        main.add_command(_command)
