"""The command lines run in-process (click's CliRunner, argparse's main), shaped like
``subprocess.run``'s result so that the tests read the same either way.

A real ``python -m gcs_planner`` pays about 1.5 s of imports before it parses an argument;
the argument, exit-status and one-line-error tests need none of that. The entry points
themselves (``python -m gcs_planner``, ``python -m sitl_mock``, the console scripts) stay
covered by a few real-subprocess smoke tests (tests/test_cli_plan.py, test_export.py,
test_upload_fleet.py, test_flight.py, tests/sitl_mock/test_cli.py).

An exception that escapes the command is re-raised here, not turned into exit status 1:
a real process would print a traceback, which every one-line-error test refuses.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from click.testing import CliRunner

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Run:
    """What a finished command left: its exit status and its two output streams."""

    returncode: int
    stdout: str
    stderr: str


def gcs_plan(*args: str, env: Mapping[str, str] | None = None) -> Run:
    """``gcs-plan ARGS`` in this process, from the repository root, with ENV added to the
    environment for the call."""
    from gcs_planner.cli import main

    with contextlib.chdir(ROOT):
        result = CliRunner().invoke(main, list(args), env=dict(env or {}), prog_name="gcs-plan",
                                    catch_exceptions=True)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return Run(result.exit_code, result.stdout, result.stderr)


def sitl_mock(*args: str) -> Run:
    """``sitl-mock ARGS`` in this process (its ``main(argv)``), from the repository root."""
    from sitl_mock.cli import main

    out, err = io.StringIO(), io.StringIO()
    status: int | str | None
    with contextlib.chdir(ROOT), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(list(args))
        except SystemExit as exit_:
            status = exit_.code
    code = status if isinstance(status, int) else (0 if status is None else 1)
    return Run(code, out.getvalue(), err.getvalue())

