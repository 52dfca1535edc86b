"""`python -m mission_planner` (and the `mission-planner` script): the CLI, with Ctrl-C at any moment, the
imports at start-up included, ending as `interrupted` on stderr and exit status 130, never a traceback."""

import sys


def _interrupted() -> None:
    try:
        sys.stderr.write("interrupted\n")
        sys.stderr.flush()
    except Exception:  # a closed or full stderr: the status still says it
        pass
    sys.exit(130)


def run() -> None:
    """Import the CLI (click, the commands' modules: most of a short command's time) and run it."""
    try:
        from mission_planner.cli import main
    except KeyboardInterrupt:
        _interrupted()
    try:
        main()
    except KeyboardInterrupt:  # before or after the root group's own handler (parsing, click's exit)
        _interrupted()


if __name__ == "__main__":
    run()
