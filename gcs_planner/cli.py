"""The ``gcs-plan`` command line: parse, call the library, render.

Errors from the library arrive as exceptions that carry what the user needs
(``ScenarioError``, ``UnreachableError``, ``InfeasibleError``, ``LinkError``); this is the
one place they become a single line on stderr and an exit status: 2 for bad input,
1 for a failure on the link.
"""

from __future__ import annotations

import functools
import gc
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from .errors import PlanningError

EXIT_LINK = 1
EXIT_INPUT = 2

SEED_OPTION = click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
                           help="Seed of the DPSO solver (numpy's generator: a non-negative integer).")
RESERVE_OPTION = click.option(
    "--reserve", type=click.FloatRange(0.0, 0.5, max_open=True), default=0.1, show_default=True,
    help="Share of each speed window held back at both ends for in-flight correction (0: the paper's earliest TOT).")
WIND_OPTION = click.option(
    "--wind", "wind", type=str, default=None, metavar="E,N",
    callback=lambda _ctx, _param, value: None if value is None else _parse_pair(value, "--wind"),
    help="Wind to plan for, m/s east,north (where the air moves to): TOTs use the ground speeds "
         "every heading can hold, and each mission leg gets the airspeed that holds it.")
SIGNING_KEY_OPTION = click.option(
    "--signing-key", "signing_key", metavar="HEX|@FILE|env:NAME", default=None,
    help="MAVLink 2 signing key (32 bytes): 64 hex digits, @FILE holding them, or env:NAME. "
         "Everything sent is signed; only frames signed with it are accepted. Never printed.")
PX4_SITL_OPTION = click.option(
    "--px4-sitl", is_flag=True,
    help="PX4 SITL instances: instance i (system id i+1) listened for on udpin:127.0.0.1:(24550+i).")
LOG_OPTION = click.option(
    "--log", "log", type=click.Path(dir_okay=False, path_type=Path), default=None, metavar="FILE",
    help="With the flight: write its log to FILE (JSON Lines, replaced): what the dashboard shows, "
         "once a second and at each change of phase, flushed line by line.")
ALLOW_CONFLICTS_OPTION = click.option(
    "--allow-conflicts", is_flag=True,
    help="Accept a plan in which some pair of vehicles cannot be separated (the report lists "
         "the conflicts); without it such a plan is refused, naming the pair.")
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


def check_output_file(path: Path, replaced: bool = True) -> None:
    """Refuse, before any work is done, an output file that could not be written: its folder
    missing or not writable, the path a folder or a file that may not be replaced, or its name
    longer than the folder's file system allows (otherwise found only when it is opened: after
    the upload, for a flight log). A file written elsewhere and renamed over the path
    (``replaced``: the figures) must be a regular file if it exists: renamed over ``/dev/null``
    it would put a PNG in the device's place. A log is written in place, so a device or a pipe
    (``/dev/stdout``) does. ``os.path``'s tests, not ``Path``'s: those raise on a name too
    long to ``stat``."""
    parent = path.parent if str(path.parent) else Path(".")
    if not os.path.isdir(parent):
        raise click.UsageError(f"{path}: folder {parent} does not exist")
    try:
        name_max = os.pathconf(parent, "PC_NAME_MAX")
    except (AttributeError, OSError, ValueError):  # no pathconf (Windows), or no limit told
        name_max = -1
    if 0 < name_max < len(os.fsencode(path.name)):
        raise click.UsageError(f"{path}: file name longer than the {name_max} bytes its folder allows")
    if not os.path.exists(path):
        if not os.access(parent, os.W_OK | os.X_OK):
            raise click.UsageError(f"{path}: folder {parent} is not writable")
        return
    if os.path.isdir(path):
        raise click.UsageError(f"{path}: is a directory")
    if replaced and not os.path.isfile(path):
        raise click.UsageError(f"{path}: exists and is not a regular file (the figure is written "
                               "beside it and renamed over it)")
    if not os.access(path, os.W_OK):
        raise click.UsageError(f"{path}: file is not writable")


def check_figure_file(path: Path) -> None:
    """:func:`check_output_file` for a figure, and its format (the suffix) one matplotlib writes."""
    check_output_file(path)
    from .plots import figure_format

    try:
        figure_format(path)
    except ValueError as err:
        raise click.UsageError(f"{path}: {err}") from None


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


def run() -> None:
    """The ``gcs-plan`` process (``python -m gcs_planner``): :func:`main`, then the exit.

    Before the interpreter shuts down, ``gc.freeze()`` moves every object left to the
    collector's permanent generation: the shutdown's last collection would otherwise walk all
    that numpy, scipy and pydantic made, about 0.1-0.15 s of a 0.8-1 s ``plan``, for memory the
    exit frees anyway. Everything else of a normal exit stays (atexit handlers, the streams
    flushed, objects freed by their reference counts). Only the process does this: tests call
    :func:`main` in-process.

    OpenBLAS (numpy's and scipy's wheels) is held to one thread unless ``OPENBLAS_NUM_THREADS``
    says otherwise: the planner's arrays are far too small for threaded BLAS, and the threads
    it starts on import spin on the other cores, about 0.3 s of CPU in a 0.7 s ``plan``. It is
    set before anything imports numpy (the commands import it lazily).
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        main()
    finally:
        gc.freeze()


# ------------------------------------------------------------------------- plan


@main.command()
@SCENARIO_ARG
@click.option("--json", "as_json", is_flag=True, help="Print the plan JSON on stdout.")
@click.option("--plot", type=click.Path(dir_okay=False, path_type=Path), help="Write a PNG of the plan.")
@click.option("--solver", type=click.Choice(["dpso", "exact"]), default="dpso", show_default=True)
@SEED_OPTION
@click.option("-k", "--routes", "k", type=click.IntRange(1, 20), default=3, show_default=True,
              help="Candidate routes per (vehicle, target).")
@click.option("--exposure", type=click.Choice(["midpoint", "integrated"]), default="midpoint",
              show_default=True, help="Threat exposure per edge: Eq. 4's midpoint, or integrated along it.")
@RESERVE_OPTION
@WIND_OPTION
@ALLOW_CONFLICTS_OPTION
@user_errors
def plan(scenario: Path | None, as_json: bool, plot: Path | None, solver: str, seed: int, k: int,
         exposure: str, reserve: float, wind: tuple[float, float] | None, allow_conflicts: bool) -> None:
    """Plan SCENARIO (default: the bundled paper scenario) and print the plan."""
    from .scenario import load_scenario

    sc = load_scenario(scenario)  # validate before importing the numeric stack
    if plot is not None:
        check_figure_file(plot)
    from .plan import plan_mission

    result = plan_mission(sc, solver=solver, k=k, seed=seed, exposure=exposure,  # type: ignore[arg-type]
                          reserve=reserve, wind_en=wind or (0.0, 0.0), allow_conflicts=allow_conflicts)
    keepouts = None  # the geofence: drawn and listed, the table shows none
    if plot is not None or as_json:
        from .fence import geofence

        keepouts = geofence(result)
    if plot is not None:
        from .plots import plot_plan

        plot_plan(result, plot, keepouts)
    if as_json:
        from .fence import plan_json

        click.echo(json.dumps(plan_json(result, keepouts), indent=1))
    else:
        from .report import print_plan

        print_plan(result)
        if plot is not None:
            click.echo(f"figure written to {plot}")


# ---------------------------------------------------------------- upload & export
# (the MAVLink commands are registered below this line)

#: Base port of the embedded mock fleet, and how far to look for a free block of ports.
EMBEDDED_BASE_PORT = 14540
EMBEDDED_PORT_TRIES = 20


def _parse_pair(text: str, option: str) -> tuple[float, float]:
    """``E,N`` as two finite floats, or a usage error naming the option."""
    import math

    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise click.UsageError(f"{option} takes two numbers E,N, not {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise click.UsageError(f"{option} takes two finite numbers, not {text!r}")
    return a, b


def _signing_key(spec: str | None) -> Any:
    """The parsed ``--signing-key`` (or None); bad input is one line and exit 2, key-free."""
    if spec is None:
        return None
    from .link import SigningKeyError, parse_signing_key

    try:
        return parse_signing_key(spec)
    except SigningKeyError as err:
        fail(str(err), EXIT_INPUT)


def _start_embedded_fleet(sc: Any, speedup: float, wind: tuple[float, float] = (0.0, 0.0),
                          signing_key: Any = None) -> tuple[Any, list[str]]:
    """An in-process mock fleet of the scenario's vehicles, on the first free port block."""
    from sitl_mock.fleet import Fleet

    ids = [v.id for v in sc.vehicles]
    for i in range(EMBEDDED_PORT_TRIES):
        base = EMBEDDED_BASE_PORT + 100 * i
        fleet = Fleet(scenario=sc, base_port=base, speedup=speedup, wind=wind,
                      signing_key=signing_key.secret if signing_key is not None else None)
        try:
            fleet.start()
        except OSError:  # a port of this block is in use: try the next block
            continue
        return fleet, [f"udpout:127.0.0.1:{fleet.port(k)}" for k in ids]
    fail(f"no free block of UDP ports for the embedded mock fleet from {EMBEDDED_BASE_PORT}", EXIT_INPUT)
    raise AssertionError  # unreachable


@main.command()
@SCENARIO_ARG
@click.option("--vehicles", "n_vehicles", type=click.IntRange(1, 255),
              help="Number of vehicles (checked against the scenario).")
@click.option("--connect", "urls", multiple=True, metavar="URL",
              help="A vehicle's link (udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT); repeat per vehicle.")
@click.option("--sitl", is_flag=True, help="ArduPilot SITL instances: instance i on tcp:127.0.0.1:(5760+10i).")
@PX4_SITL_OPTION
@click.option("--allow-no-landing", is_flag=True,
              help="PX4: where MIS_TKO_LAND_REQ would refuse to start these missions (they end in a "
                   "loiter, without a landing), set it to 0, check it back and say so.")
@click.option("--json", "as_json", is_flag=True, help="Print the per-vehicle report JSON on stdout.")
@click.option("--solver", type=click.Choice(["dpso", "exact"]), default="dpso", show_default=True)
@SEED_OPTION
@click.option("--speedup", type=click.FloatRange(min=0.01, max=1000.0), default=1.0, show_default=True,
              help="Simulated time per wall second of the embedded mock fleet.")
@click.option("--gcs-sysid", type=click.IntRange(1, 255), default=255, show_default=True,
              help="The ground station's own MAVLink system id.")
@click.option("--fly", is_flag=True, help="Then arm, start all vehicles at once and follow them to arrival.")
@click.option("--no-correct", is_flag=True, help="With --fly: no in-flight speed correction (for comparison).")
@click.option("--plot", type=click.Path(dir_okay=False, path_type=Path),
              help="With --fly: write the distance-to-target figure (the paper's Fig. 6).")
@LOG_OPTION
@click.option("--mock-wind", type=str, default=None, metavar="E,N",
              help="Wind of the embedded mock fleet, m/s east,north (also the default --wind).")
@WIND_OPTION
@SIGNING_KEY_OPTION
@RESERVE_OPTION
@ALLOW_CONFLICTS_OPTION
@click.option("--fence/--no-fence", "with_fence", default=True, show_default=True,
              help="Also upload the geofence (the area as an inclusion polygon, each keep-out disc as an "
                   "exclusion circle), verified, and enable it on the vehicle.")
@click.option("--rally/--no-rally", "with_rally", default=True, show_default=True,
              help="With the fence: also upload a rally point at every vehicle's start.")
@click.option("--fence-action", type=click.Choice(["rtl", "guided", "report"]), default="rtl",
              show_default=True, help="What the vehicle does on a breach (ArduPlane FENCE_ACTION 1, 6, 0).")
@user_errors
def upload(scenario: Path | None, n_vehicles: int | None, urls: tuple[str, ...], sitl: bool, px4_sitl: bool,
           allow_no_landing: bool, as_json: bool,
           solver: str, seed: int, speedup: float, gcs_sysid: int, fly: bool, no_correct: bool,
           plot: Path | None, log: Path | None, mock_wind: str | None, wind: tuple[float, float] | None,
           signing_key: str | None, reserve: float, allow_conflicts: bool, with_fence: bool,
           with_rally: bool, fence_action: str) -> None:
    """Plan SCENARIO and upload verified missions to every vehicle, all at once.

    Then, unless --no-fence, the geofence and rally points, each verified, and the fence
    enabled through the vehicle's parameters. With neither --connect nor --sitl, an
    embedded mock fleet (sitl_mock) plays the vehicles.
    """
    from contextlib import ExitStack

    from .link import ConnectionSpecError, LinkError, check_url, sitl_url
    from .plan import plan_mission
    from .scenario import load_scenario
    from .upload import UploadOptions, upload_plan

    sc = load_scenario(scenario)
    n_sc = len(sc.vehicles)
    if n_vehicles is not None and n_vehicles != n_sc:
        fail(f"--vehicles {n_vehicles} but scenario {sc.name!r} has {n_sc} vehicles", EXIT_INPUT)
    _exclusive_links(sitl, px4_sitl, urls)
    if px4_sitl:
        urls = _px4_sitl_urls(n_vehicles or n_sc)
    if urls and len(urls) != (n_vehicles or len(urls)):
        fail(f"--vehicles {n_vehicles} but {len(urls)} --connect URLs", EXIT_INPUT)
    try:
        for u in urls:
            check_url(u)
    except ConnectionSpecError as err:
        fail(str(err), EXIT_INPUT)
    if plot is not None:
        check_figure_file(plot)
    if log is not None:
        check_output_file(log, replaced=False)
    if log is not None and not fly:
        raise click.UsageError("--log needs --fly: it is the flight's log")
    if log is not None and plot is not None and log.resolve() == plot.resolve():
        raise click.UsageError(f"--log and --plot are both {log}: the figure would replace the log")
    mock_wind_en = _parse_pair(mock_wind, "--mock-wind") if mock_wind else (0.0, 0.0)
    # the embedded fleet's wind is known: plan for it unless told otherwise
    wind_en = wind or (mock_wind_en if mock_wind and not (sitl or urls) else (0.0, 0.0))
    key = _signing_key(signing_key)
    result = plan_mission(sc, solver=solver, seed=seed, reserve=reserve, wind_en=wind_en,
                          allow_conflicts=allow_conflicts)
    if result.separation is not None and result.separation.conflicts:
        click.echo(f"gcs-plan: warning: {len(result.separation.conflicts)} separation conflict(s) "
                   f"accepted (--allow-conflicts): {result.separation.conflicts[0].describe()}", err=True)
    keepouts = None
    if with_fence:
        from .fence import FenceAction, geofence

        keepouts = geofence(result)
    upload_all = upload_plan if keepouts is None else _with_keepouts(
        upload_plan, keepouts, rally=with_rally, action=FenceAction(fence_action))

    embedded = not sitl and not urls
    with ExitStack() as stack:
        if sitl:
            urls = tuple(sitl_url(i) for i in range(n_vehicles or n_sc))
        elif not urls:
            fleet, fleet_urls = _start_embedded_fleet(sc, speedup, mock_wind_en, key)
            stack.callback(fleet.stop)
            urls = tuple(fleet_urls)
            click.echo(f"no --connect or --sitl: started an embedded mock fleet (sitl_mock) of {n_sc} "
                       f"vehicles on udp 127.0.0.1:{fleet.port(sc.vehicles[0].id)}..."
                       f"{fleet.port(sc.vehicles[-1].id)}", err=True)
        links = _open_links(stack, urls, system_id=gcs_sysid, signing_key=key)
        try:
            reports = _upload_with_progress(result, links, upload_all, quiet=as_json,
                                            options=UploadOptions(allow_no_landing=allow_no_landing))
        except LinkError as err:
            fail(str(err), EXIT_LINK)
        fence_reports = None
        if keepouts is not None:
            reports, fence_reports = reports
        for r in reports:
            for name, (old, new) in r.changed_params.items():
                click.echo(f"gcs-plan: vehicle {r.vehicle_id}: set {name} from {old:g} to {new:g} "
                           "(--allow-no-landing); the vehicle reports the new value", err=True)
        failed = [r for r in reports if not r.verified]
        fence_failed = [k for k in (fence_reports or {}).values() if not k.ok]
        if fly and not failed and not fence_failed:
            if not as_json:
                from .report import print_missions

                print_missions(sc.name, reports, fence_reports)
            flight = _fly(result, links, reports, correct=not no_correct, quiet=as_json, log=log)
            if plot is not None:
                from .plots import plot_arrivals

                plot_arrivals(result, flight.distance_log, flight.arrival_s, plot)
            _print_arrivals(result, flight, as_json)
            return

    if as_json:
        vehicles = [r.to_dict() for r in reports]
        if fence_reports is not None:
            for d in vehicles:
                k = fence_reports.get(d["vehicle_id"])
                d["keepouts"] = k.to_dict() if k is not None else None
        click.echo(json.dumps({
            "scenario": sc.name, "solver": result.solver,
            "embedded_mock": embedded,
            "verified": all(r.verified for r in reports) and not fence_failed,
            "separation": _separation_summary(result),
            "fence": None if keepouts is None else {**keepouts.to_dict()["fence"], "action": fence_action,
                                                    "rally": with_rally},
            "vehicles": vehicles,
        }, indent=1))
    else:
        from .report import print_missions

        print_missions(sc.name, reports, fence_reports)
        if keepouts is not None and keepouts.turn_back_short_m > 0:
            click.echo(f"note: the inclusion fence lies {keepouts.inset_m:.0f} m inside the area, "
                       f"{keepouts.turn_back_short_m:.0f} m less than a U-turn needs (the plan flies "
                       "that close to the edge)", err=True)
    failed = [r for r in reports if not r.verified]
    for r in failed:
        click.echo(f"gcs-plan: error: vehicle {r.vehicle_id}: {r.error}", err=True)
    for k in fence_failed:
        click.echo(f"gcs-plan: error: vehicle {k.vehicle_id}: {k.error} (its mission is verified)", err=True)
    if failed or fence_failed:
        sys.exit(EXIT_LINK)


def _with_keepouts(upload_plan: Callable[..., list], keepouts: Any, *, rally: bool, action: Any) -> Callable:
    """``upload_plan`` followed by the fence and rally points of every verified vehicle
    (:mod:`.keepouts`); returns (mission reports, keep-out reports by vehicle id)."""

    def upload_all(plan_result: Any, links: list, options: Any = None, progress: Any = None) -> tuple:
        from .keepouts import upload_fleet_keepouts

        reports = upload_plan(plan_result, links, options=options, progress=progress)
        by_id = {link.vehicle_id: link for link in links}
        verified = {r.vehicle_id: by_id[r.vehicle_id] for r in reports if r.verified}
        keep = upload_fleet_keepouts(plan_result, verified, keepouts, rally=rally, action=action,
                                     options=options, progress=progress)
        return reports, {k.vehicle_id: k for k in keep}

    return upload_all


def _exclusive_links(sitl: bool, px4_sitl: bool, urls: tuple[str, ...]) -> None:
    given = [name for name, on in (("--sitl", sitl), ("--px4-sitl", px4_sitl), ("--connect", urls)) if on]
    if len(given) > 1:
        fail(f"{' and '.join(given)} exclude each other", EXIT_INPUT)


def _sitl_px4(sc: Any, scenario: Path | None, ids: list[int], binary: str | None, speedup: float,
              home: str, first: int) -> None:
    """``gcs-plan sitl --autopilot px4``: one PX4 SITL (SIH airplane) per vehicle until Ctrl-C
    (or SIGTERM: PX4 does not exit with the process that started it, so both stop them)."""
    from .sitl import SitlError, start_px4

    if first != 0:
        fail("PX4 makes instance I system id I+1: vehicle k is instance k-1, --instance does not apply",
             EXIT_INPUT)
    try:
        fleet = start_px4(sc, ids, start_script=binary, home=home, speedup=speedup)
    except SitlError as err:
        fail(str(err), EXIT_INPUT)
    plain = all(v.vehicle_id == k + 1 for k, v in enumerate(fleet.vehicles))
    hint = "--px4-sitl" if plain else " ".join(f"--connect {u}" for u in fleet.urls)
    _serve_sitl(fleet, "PX4", f"home at the scenario {home}, speedup {speedup:g}",
                f"gcs-plan upload {scenario or ''} {hint} --vehicles {len(ids)} --allow-no-landing --fly")


def _serve_sitl(fleet: Any, kind: str, where: str, ready: str) -> None:
    """Wait until every SITL instance of ``fleet`` listens, print their links and ``ready``, then
    watch them until Ctrl-C or SIGTERM (exit 130), or one exits (exit 1); always stop them all."""
    import signal
    import time

    from .sitl import SitlError

    with fleet:
        try:
            fleet.wait_ready(30.0)
        except SitlError as err:
            fail(str(err), EXIT_LINK)
        for v in fleet.vehicles:
            click.echo(f"vehicle {v.vehicle_id}: {kind} SITL instance {v.instance} on {v.url} ({where})")
        signal.signal(signal.SIGINT, signal.default_int_handler)  # also when started in the background

        def _terminated(_signum: int, _frame: Any) -> None:
            raise KeyboardInterrupt

        signal.signal(signal.SIGTERM, _terminated)  # PX4 does not exit with its parent: stop it here
        click.echo(f"ready: {' '.join(ready.split())}   (Ctrl-C stops them)")
        try:
            while True:
                for v in fleet.vehicles:
                    code = v.process.poll()
                    if code is not None:
                        fail(f"vehicle {v.vehicle_id}: {kind} SITL instance {v.instance} exited with "
                             f"status {code}", EXIT_LINK)
                time.sleep(0.5)
        except KeyboardInterrupt:
            # a second Ctrl-C (or a SIGTERM after it) must not cut the stop short: PX4
            # instances left running would hold their ports and lock files
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            click.echo("stopping the SITL instances", err=True)
            sys.exit(130)


def _px4_sitl_urls(n: int) -> tuple[str, ...]:
    """``--px4-sitl``: PX4 SITL instance i sends to 127.0.0.1:(24550 + i); listen there. (PX4
    answers only the first address that talks to it: these ports, one per instance, are it.)"""
    from .sitl import px4_gcs_url

    return tuple(px4_gcs_url(i) for i in range(n))


def _separation_summary(plan_result: Any) -> dict | None:
    """The plan's separation in an upload report: the minimum, the worst pair, any conflict."""
    rep = plan_result.separation
    if rep is None:
        return None
    d = rep.to_dict()
    return {k: d[k] for k in ("minimum", "separated", "conflicts_accepted", "layers", "worst", "conflicts")}


def _open_links(stack: Any, urls: tuple[str, ...], **kw: Any) -> list:
    """Open one link per URL (closed when ``stack`` unwinds): a bad URL or a port in use is
    bad input (exit 2), a vehicle that does not answer a link failure (exit 1)."""
    from .link import ConnectionSpecError, LinkError, open_links

    try:
        links = open_links(list(urls), **kw)
    except ConnectionSpecError as err:
        fail(str(err), EXIT_INPUT)
    except LinkError as err:
        fail(str(err), EXIT_LINK)
    for link in links:
        stack.callback(link.close)
    return links


def _upload_with_progress(plan_result: Any, links: list, upload_plan: Callable[..., list], quiet: bool,
                          options: Any = None) -> list:
    """Run the concurrent upload with a rich progress bar per vehicle (on stderr)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    console = Console(stderr=True)
    progress = Progress(TextColumn("vehicle {task.fields[vid]:>3}"), TextColumn("{task.fields[phase]:<9}"),
                        BarColumn(), MofNCompleteColumn(), console=console, disable=quiet and not console.is_terminal)
    tasks: dict[int, Any] = {}

    def on_progress(vid: int, phase: str, done: int, total: int) -> None:
        if vid not in tasks:
            tasks[vid] = progress.add_task("", total=total, vid=vid, phase=phase)
        progress.update(tasks[vid], completed=done, total=total, phase=phase)

    with progress:
        return upload_plan(plan_result, links, options=options, progress=on_progress)


def _fly(plan_result: Any, links: list, reports: list, *, correct: bool, quiet: bool,
         attach: bool = False, log: Path | None = None) -> Any:
    """Fly (or, with ``attach``, follow) the verified vehicles with the live dashboard (and,
    with ``log``, the flight log)."""
    from contextlib import ExitStack

    from .dashboard import Dashboard
    from .flight import FlightError, FlightInterrupted
    from .flightlog import FlightLog
    from .mission import Autopilot, vehicle_mission
    from .runner import fly

    by_id = {link.vehicle_id: link for link in links}
    missions = {}
    for r in reports:
        m = r.mission
        if m is None:  # monitor: the vehicle already flies its mission; rebuild its layout
            m = vehicle_mission(plan_result, r.vehicle_id, Autopilot(r.autopilot),
                                on_ground=by_id[r.vehicle_id].on_ground)
        missions[r.vehicle_id] = m
    with ExitStack() as stack:
        dash = stack.enter_context(Dashboard(force_terminal=None))
        on_snapshot = dash.show
        if log is not None:
            try:
                flight_log = stack.enter_context(FlightLog.open(log))
            except OSError as err:
                fail(f"{log}: cannot write the flight log: {err.strerror or err}", EXIT_INPUT)

            def on_snapshot(snap: Any) -> None:
                dash.show(snap)
                flight_log.write(snap)
        try:
            return fly(plan_result, {vid: by_id[vid] for vid in missions}, missions, correct=correct,
                       on_snapshot=on_snapshot, attach=attach)
        except FlightInterrupted as err:
            fail(str(err), 130)
        except FlightError as err:
            fail(str(err), EXIT_LINK)
    raise AssertionError  # unreachable


def _print_arrivals(plan_result: Any, report: Any, as_json: bool) -> None:
    d = report.to_dict()
    d["scenario"] = plan_result.scenario.name
    if as_json:
        click.echo(json.dumps(d, indent=1))
        return
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"arrivals (speed correction {'on' if report.correcting else 'off'})")
    for col in ("target", "vehicles", "planned TOT s", "arrivals s", "spread s"):
        t.add_column(col, justify="right")
    for tid, ids, tot, spread in report.coalitions:
        arr = ", ".join("-" if report.arrival_s[v] is None else f"{report.arrival_s[v]:.2f}" for v in ids)
        t.add_row(str(tid), ", ".join(map(str, ids)), f"{tot:.2f}", arr,
                  "-" if spread is None else f"{spread:.2f}")
    Console().print(t)
    flown = report.separation_flown
    if flown is not None:
        a, b = flown["vehicles"]
        click.echo(f"closest pair flown: UAV{a}-UAV{b}, {flown['horizontal_m']:.0f} m apart and "
                   f"{flown['vertical_m']:.0f} m above each other (margin {flown['margin']:.2f} of the "
                   "scenario's minimum separation)")


@main.command()
@SCENARIO_ARG
@click.option("--connect", "urls", multiple=True, metavar="URL", help="A vehicle's link; repeat per vehicle.")
@click.option("--sitl", is_flag=True, help="ArduPilot SITL instances: instance i on tcp:127.0.0.1:(5760+10i).")
@PX4_SITL_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print the arrival report JSON on stdout.")
@click.option("--solver", type=click.Choice(["dpso", "exact"]), default="dpso", show_default=True)
@SEED_OPTION
@click.option("--correct", is_flag=True, help="Also correct speeds (default: watch only).")
@LOG_OPTION
@SIGNING_KEY_OPTION
@RESERVE_OPTION
@WIND_OPTION
@ALLOW_CONFLICTS_OPTION
@user_errors
def monitor(scenario: Path | None, urls: tuple[str, ...], sitl: bool, px4_sitl: bool, as_json: bool, solver: str,
            seed: int, correct: bool, log: Path | None, signing_key: str | None, reserve: float,
            wind: tuple[float, float] | None, allow_conflicts: bool) -> None:
    """Attach to vehicles already flying SCENARIO's plan and follow them to arrival."""
    from contextlib import ExitStack

    from .link import ConnectionSpecError, check_url, sitl_url
    from .plan import plan_mission
    from .scenario import load_scenario
    from .upload import VehicleReport

    sc = load_scenario(scenario)
    _exclusive_links(sitl, px4_sitl, urls)
    if px4_sitl:
        urls = _px4_sitl_urls(len(sc.vehicles))
    if not sitl and not urls:
        fail("monitor needs the vehicles' links: --connect URL ..., --sitl or --px4-sitl", EXIT_INPUT)
    try:
        for u in urls:
            check_url(u)
    except ConnectionSpecError as err:
        fail(str(err), EXIT_INPUT)
    if log is not None:
        check_output_file(log, replaced=False)
    key = _signing_key(signing_key)
    result = plan_mission(sc, solver=solver, seed=seed, reserve=reserve, wind_en=wind or (0.0, 0.0),
                          allow_conflicts=allow_conflicts)
    if sitl:
        urls = tuple(sitl_url(i) for i in range(len(sc.vehicles)))
    with ExitStack() as stack:
        links = _open_links(stack, urls, signing_key=key)
        assigned = {vp.id for vp in result.assigned}
        reports = [VehicleReport(vehicle_id=link.vehicle_id, url=link.url,
                                 autopilot=link.identity.autopilot.value)
                   for link in links if link.vehicle_id in assigned]
        flight = _fly(result, links, reports, correct=correct, quiet=as_json, attach=True, log=log)
        _print_arrivals(result, flight, as_json)


@main.command()
@SCENARIO_ARG
@click.option("--format", "fmt", type=click.Choice(["plan", "wpl"]), required=True,
              help="plan: QGroundControl .plan JSON; wpl: QGC WPL 110 (MAVProxy, Mission Planner).")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), required=True,
              help="Directory for one file per vehicle (created if missing).")
@click.option("--autopilot", type=click.Choice(["ardupilot", "px4"]), default="ardupilot", show_default=True,
              help="Whose mission conventions the items follow.")
@click.option("--solver", type=click.Choice(["dpso", "exact"]), default="dpso", show_default=True)
@SEED_OPTION
@RESERVE_OPTION
@WIND_OPTION
@ALLOW_CONFLICTS_OPTION
@click.option("--fence/--no-fence", "with_fence", default=True, show_default=True,
              help="plan format: write the geofence and rally points (geoFence, rallyPoints) too.")
@user_errors
def export(scenario: Path | None, fmt: str, out_dir: Path, autopilot: str, solver: str, seed: int,
           reserve: float, wind: tuple[float, float] | None, allow_conflicts: bool, with_fence: bool) -> None:
    """Plan SCENARIO and write each vehicle's mission as a file (written atomically)."""
    from .export import ExportError, export_missions
    from .mission import Autopilot
    from .plan import plan_mission
    from .scenario import load_scenario

    sc = load_scenario(scenario)
    result = plan_mission(sc, solver=solver, seed=seed, reserve=reserve, wind_en=wind or (0.0, 0.0),
                          allow_conflicts=allow_conflicts)
    try:
        paths = export_missions(result, out_dir, fmt, Autopilot(autopilot), with_fence)
    except ExportError as err:
        fail(str(err), EXIT_INPUT)
    for p in paths:
        click.echo(str(p))


# ------------------------------------------------------------------------- sitl


@main.command()
@SCENARIO_ARG
@click.option("--binary", metavar="PATH", default=None,
              help="The arduplane SITL binary (default: $ARDUPLANE_SITL, arduplane on PATH, "
                   "or shared/ardupilot/arduplane beside the checkout).")
@click.option("--vehicles", "n_vehicles", type=click.IntRange(min=1), default=None,
              help="Start only the first N scenario vehicles.")
@click.option("--speedup", type=click.FloatRange(0.1, 100.0), default=1.0, show_default=True,
              help="Simulation speed against the wall clock.")
@click.option("--home", type=click.Choice(["start", "origin"]), default="start", show_default=True,
              help="Where each vehicle boots: at its scenario start (along its heading) or at the "
                   "scenario origin (the mission's takeoff and first leg fly it to its start).")
@click.option("--instance", "first", type=click.IntRange(0, 500), default=0, show_default=True,
              help="Instance number of the first vehicle (instance I listens on tcp:127.0.0.1:5760+10I).")
@click.option("--sim-wind", "sim_wind", type=str, default=None, metavar="E,N",
              callback=lambda _ctx, _param, value: None if value is None else _parse_pair(value, "--sim-wind"),
              help="Simulated wind, m/s east,north (where the air moves to), as SIM_WIND_SPD / SIM_WIND_DIR.")
@click.option("--autopilot", type=click.Choice(["arduplane", "px4"]), default="arduplane", show_default=True,
              help="px4: PX4 SITL's SIH airplane (--binary: its folder, default $PX4_SITL or "
                   "shared/px4/); vehicle k is instance k-1, real time only.")
def sitl(scenario: Path | None, binary: str | None, n_vehicles: int | None, speedup: float,
         home: str, first: int, sim_wind: tuple[float, float] | None, autopilot: str) -> None:
    """Start one ArduPlane SITL per vehicle of SCENARIO until Ctrl-C.

    Vehicle k of the scenario (system id = its id) runs as instance FIRST+k-1 on 127.0.0.1,
    each in its own temporary folder with fresh parameters; the command prints the links,
    then waits. With the default --instance 0, `gcs-plan upload SCENARIO --sitl` finds them.
    """
    from .scenario import load_scenario
    from .sitl import SitlError, sim_wind_params, start_arduplane

    sc = load_scenario(scenario)
    ids = [v.id for v in sc.vehicles][: n_vehicles or len(sc.vehicles)]
    if n_vehicles is not None and n_vehicles > len(sc.vehicles):
        fail(f"--vehicles {n_vehicles} but the scenario has {len(sc.vehicles)}", EXIT_INPUT)
    if autopilot == "px4":
        if sim_wind is not None:
            fail("--sim-wind sets ArduPlane's SIM_WIND_*: not available with --autopilot px4", EXIT_INPUT)
        _sitl_px4(sc, scenario, ids, binary, speedup, home, first)
        return
    try:
        fleet = start_arduplane(sc, ids, binary=binary, speedup=speedup, home=home,
                                instances=range(first, first + len(ids)),
                                params=None if sim_wind is None else sim_wind_params(sim_wind))
    except SitlError as err:
        fail(str(err), EXIT_INPUT)
    wind = "" if sim_wind is None else f", wind {sim_wind[0]:g},{sim_wind[1]:g} m/s"
    hint = "--sitl" if first == 0 else " ".join(f"--connect {u}" for u in fleet.urls)
    _serve_sitl(fleet, "ArduPlane", f"home at the scenario {home}, speedup {speedup:g}{wind}",
                f"gcs-plan upload {scenario or ''} {hint} --vehicles {len(ids)} --fly")
