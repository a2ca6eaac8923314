"""The ``gcs-plan`` command line: parse, call the library, render.

Errors from the library arrive as exceptions that carry what the user needs
(``ScenarioError``, ``UnreachableError``, ``InfeasibleError``, ``LinkError``); this is the
one place they become a single line on stderr and an exit status: 2 for bad input,
1 for a failure on the link.
"""

from __future__ import annotations

import functools
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from .errors import PlanningError

EXIT_LINK = 1
EXIT_INPUT = 2

SCENARIO_ARG = click.argument("scenario", required=False, type=click.Path(dir_okay=False, path_type=Path))


def fail(message: str, status: int) -> None:
    """Print one line on stderr and exit."""
    click.echo(f"gcs-plan: error: {message}", err=True)
    sys.exit(status)


def user_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn the library's input errors into one line and exit status 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except PlanningError as err:
            fail(str(err), EXIT_INPUT)

    return wrapper


def check_output_file(path: Path) -> None:
    """Refuse, before any work is done, an output file that could not be written."""
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise click.UsageError(f"{path}: folder {parent} does not exist")
    if path.is_dir():
        raise click.UsageError(f"{path}: is a directory")


class _Group(click.Group):
    def main(self, *args: Any, **kwargs: Any) -> Any:  # one-line usage errors, exit 2
        try:
            return super().main(*args, standalone_mode=False, **kwargs)
        except click.exceptions.Exit as e:
            sys.exit(e.exit_code)
        except click.Abort:
            fail("aborted", 130)
        except click.ClickException as e:
            fail(e.format_message().replace("\n", " "), EXIT_INPUT)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="gcs-planner")
def main() -> None:
    """Plan and fly cooperative simultaneous-arrival missions for fixed-wing UAV teams."""


# ------------------------------------------------------------------------- plan


@main.command()
@SCENARIO_ARG
@click.option("--json", "as_json", is_flag=True, help="Print the plan JSON on stdout.")
@click.option("--plot", type=click.Path(dir_okay=False, path_type=Path), help="Write a PNG of the plan.")
@click.option("--solver", type=click.Choice(["dpso", "exact"]), default="dpso", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the DPSO solver.")
@click.option("-k", "--routes", "k", type=click.IntRange(1, 20), default=3, show_default=True,
              help="Candidate routes per (vehicle, target).")
@click.option("--exposure", type=click.Choice(["midpoint", "integrated"]), default="midpoint",
              show_default=True, help="Threat exposure per edge: Eq. 4's midpoint, or integrated along it.")
@user_errors
def plan(scenario: Path | None, as_json: bool, plot: Path | None, solver: str, seed: int, k: int,
         exposure: str) -> None:
    """Plan SCENARIO (default: the bundled paper scenario) and print the plan."""
    from .scenario import load_scenario

    sc = load_scenario(scenario)  # validate before importing the numeric stack
    if plot is not None:
        check_output_file(plot)
    from .plan import plan_mission
    from .report import plan_table

    result = plan_mission(sc, solver=solver, k=k, seed=seed, exposure=exposure)  # type: ignore[arg-type]
    if plot is not None:
        from .plots import plot_plan

        plot_plan(result, plot)
    if as_json:
        click.echo(json.dumps(result.to_dict(), indent=1))
    else:
        from rich.console import Console

        Console().print(plan_table(result))
        if plot is not None:
            click.echo(f"figure written to {plot}")


# ---------------------------------------------------------------- upload & export
# (the MAVLink commands are registered below this line)
